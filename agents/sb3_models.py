"""Trained Stable-Baselines3 agents as controllers (with their VecNormalize statistics).

``results/models/<algo>_s<seed>.zip`` is an SB3 model file; when it was trained with
``normalize`` (VecNormalize), its observation statistics lie next to it as
``<algo>_s<seed>_vecnormalize.pkl`` and :class:`NormalizedPolicy` applies them before
``predict``, so the wrapped model sees the observations it was trained on.
"""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ALGOS", "algo_class", "algo_from_name", "vecnormalize_path", "NormalizedPolicy", "load_sb3_controller"]

ALGOS = ("ppo", "sac", "td3")


def algo_class(algo: str):
    """The SB3 class of ``algo`` (``"ppo"``, ``"sac"`` or ``"td3"``)."""
    import stable_baselines3 as sb3

    key = algo.lower()
    if key not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {ALGOS}")
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[key]


def algo_from_name(path: str | Path) -> str:
    """The algorithm of a model file from its name prefix (``ppo_``, ``sac_``, ``td3_``)."""
    name = Path(path).name.lower()
    m = re.match(r"^(ppo|sac|td3)(_|\.|$)", name)
    if not m:
        raise ValueError(f"cannot tell the algorithm of {Path(path).name!r}: expected a prefix ppo_, sac_ or td3_")
    return m.group(1)


def vecnormalize_path(model_path: str | Path) -> Path:
    """``<model stem>_vecnormalize.pkl`` next to the model."""
    p = Path(model_path)
    stem = p.name[: -len(".zip")] if p.name.endswith(".zip") else p.name
    return p.with_name(f"{stem}_vecnormalize.pkl")


class NormalizedPolicy:
    """An SB3 model behind its VecNormalize observation normalization (the controller protocol).

    ``vecnormalize`` is a ``VecNormalize`` (live, during training, or loaded from its
    pickle); only its ``normalize_obs`` is used, which does not update the statistics.
    """

    def __init__(self, model: Any, vecnormalize: Any = None, action_mode: str = "increment", env_config: Any = None):
        from .action_modes import ACTION_MODES

        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if action_mode == "absolute" and env_config is None:
            raise ValueError("action_mode 'absolute' needs the env_config to convert the actions")
        self.model = model
        self.vecnormalize = vecnormalize
        self.action_mode = action_mode
        self.env_config = env_config

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raw = np.asarray(observation, np.float32)
        obs = raw if self.vecnormalize is None else self.vecnormalize.normalize_obs(raw)
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        if self.action_mode == "absolute":
            from .action_modes import absolute_to_increment

            single = raw.ndim == 1
            action = absolute_to_increment(np.atleast_2d(action), np.atleast_2d(raw), self.env_config)
            action = action[0] if single else action
        return action, state

    def __repr__(self) -> str:
        norm = ", normalized" if self.vecnormalize is not None else ""
        return f"NormalizedPolicy({type(self.model).__name__}{norm})"


def load_vecnormalize(path: str | Path):
    """A ``VecNormalize`` from its pickle, without an env (only for ``normalize_obs``)."""
    with open(path, "rb") as f:
        vn = pickle.load(f)
    vn.training = False
    vn.norm_reward = False
    return vn


def load_sb3_controller(path: str | Path, algo: str | None = None, device: str = "cpu") -> NormalizedPolicy:
    """Load ``path`` (SB3 zip) and its VecNormalize statistics if present."""
    path = Path(path)
    algo = algo or algo_from_name(path)
    model = algo_class(algo).load(path, device=device)
    vpath = vecnormalize_path(path)
    vn = load_vecnormalize(vpath) if vpath.exists() else None
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    mode = meta.get("action_mode", "increment")
    cfg = None
    if mode == "absolute":
        from piezohyd_gym.envs.config import EnvConfig

        cfg = EnvConfig.from_kwargs(dict(meta.get("env_kwargs") or {}))
    return NormalizedPolicy(model, vn, action_mode=mode, env_config=cfg)
