"""Trained Stable-Baselines3 agents as controllers (with their VecNormalize statistics).

``results/models/<algo>_s<seed>.zip`` is an SB3 model file; when it was trained with
``normalize`` (VecNormalize), its observation statistics lie next to it as
``<algo>_s<seed>_vecnormalize.pkl`` and :class:`NormalizedPolicy` applies them before
``predict``, so the wrapped model sees the observations it was trained on.

A model trained on a wrapped env (``env_wrapper`` in its config, e.g. the absolute-voltage
commands of :class:`piezohyd_gym.wrappers.AbsoluteVoltage`) acts on that wrapped env: its
metadata (``<model>.json``) names the wrapper, and :class:`NormalizedPolicy` carries it
as :meth:`~NormalizedPolicy.wrap_vector_env`, which :func:`~piezohyd_gym.agents.evaluation.rollout.rollout`
(so the evaluation and the benchmark) applies to the native vector env.
"""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym.agents.rl.action_modes import env_wrapper_from_metadata
from piezohyd_gym.agents.rl.zoo_config import ALGOS, algo_class, env_wrapper_spec, vector_env_wrapper

__all__ = ["algo_from_name", "vecnormalize_path", "NormalizedPolicy", "load_sb3_controller"]


def algo_from_name(path: str | Path) -> str:
    """The algorithm of a model file from its name prefix (``ppo_``, ``sac_``, ``td3_``: :data:`ALGOS`)."""
    name = Path(path).name.lower()
    m = re.match(rf"^({'|'.join(ALGOS)})(_|\.|$)", name)
    if not m:
        prefixes = ", ".join(f"{a}_" for a in ALGOS[:-1]) + f" or {ALGOS[-1]}_"
        raise ValueError(f"cannot tell the algorithm of {Path(path).name!r}: expected a prefix {prefixes}")
    return m.group(1)


def vecnormalize_path(model_path: str | Path) -> Path:
    """``<model stem>_vecnormalize.pkl`` next to the model."""
    p = Path(model_path)
    stem = p.name[: -len(".zip")] if p.name.endswith(".zip") else p.name
    return p.with_name(f"{stem}_vecnormalize.pkl")


class NormalizedPolicy:
    """An SB3 model behind its VecNormalize observation normalization and its env wrapper.

    ``vecnormalize`` is a ``VecNormalize`` (live, during training, or loaded from its
    pickle); only its ``normalize_obs`` is used, which does not update the statistics.
    ``env_wrapper`` is the zoo-style ``env_wrapper`` value the model was trained with
    (``None``: the bare env).  ``predict`` returns the model's actions, which are actions
    of the *wrapped* env: step ``wrap_vector_env(env)``, not ``env`` (the rollout does).
    """

    def __init__(self, model: Any, vecnormalize: Any = None, env_wrapper: Any = None):
        self.model = model
        self.vecnormalize = vecnormalize
        self.env_wrapper = env_wrapper_spec(env_wrapper)
        self._wrap = vector_env_wrapper(self.env_wrapper)
        self.metadata: dict[str, Any] = {}  # the model's .json (load_sb3_controller fills it)
        self.path: Path | None = None

    def wrap_vector_env(self, env: Any) -> Any:
        """The native vector env as this model acts on it (wrapped by its ``env_wrapper``)."""
        return env if self._wrap is None else self._wrap(env)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raw = np.asarray(observation, np.float32)
        obs = raw if self.vecnormalize is None else self.vecnormalize.normalize_obs(raw)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)

    def __repr__(self) -> str:
        norm = ", normalized" if self.vecnormalize is not None else ""
        wrap = f", {self.env_wrapper}" if self.env_wrapper is not None else ""
        return f"NormalizedPolicy({type(self.model).__name__}{norm}{wrap})"


def load_vecnormalize(path: str | Path):
    """A ``VecNormalize`` from its pickle, without an env (only for ``normalize_obs``)."""
    with open(path, "rb") as f:
        vn = pickle.load(f)
    vn.training = False
    vn.norm_reward = False
    return vn


def load_sb3_controller(path: str | Path, algo: str | None = None, device: str = "cpu") -> NormalizedPolicy:
    """Load ``path`` (SB3 zip), its VecNormalize statistics if present and the env wrapper
    its metadata names (``env_wrapper``, or an old ``action_mode``; none without a json)."""
    path = Path(path)
    algo = algo or algo_from_name(path)
    model = algo_class(algo).load(path, device=device)
    vpath = vecnormalize_path(path)
    vn = load_vecnormalize(vpath) if vpath.exists() else None
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    ctrl = NormalizedPolicy(model, vn, env_wrapper=env_wrapper_from_metadata(meta, str(meta_path)))
    ctrl.metadata, ctrl.path = meta, path
    return ctrl
