"""Adapter: the native Gymnasium vector env as a Stable-Baselines3 ``VecEnv``.

Stable-Baselines3 (and so torch) is imported only when this module is imported; nothing
else in the package imports it, so the environments work without SB3/torch installed.

``SB3VecEnvAdapter(vector_env)`` needs a Gymnasium ``VectorEnv`` with
``AutoresetMode.SAME_STEP`` (like :class:`~piezohyd_gym.envs.vector_env.PiezoHydraulicVectorEnv`),
which is SB3's own convention: when an episode ends, ``step_wait`` returns the first
observation of the next episode, and that env's info dict gets
``info["terminal_observation"]`` (the last observation of the ended episode) and
``info["TimeLimit.truncated"]`` (``truncated and not terminated``); its info is the step
info of the ended episode (Gymnasium's ``final_info``), and the reset info goes to
``reset_infos``.  Works with ``VecMonitor`` and ``VecNormalize``.

The native vector env is one object: ``get_attr``/``set_attr``/``env_method`` act on it
(attributes are shared by all sub-envs), except for ``np_random``, which is per env.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        "piezohyd_gym.envs.sb3_adapter needs stable-baselines3 (pip install 'piezohyd-gym[rl]'); "
        "the environments themselves do not"
    ) from exc

__all__ = ["SB3VecEnvAdapter"]

_PER_ENV_ATTRS = ("np_random", "np_random_seed")


def _split_info(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's batched info dict -> one dict per env (masked entries only).

    Column-wise: each array is turned into Python values once (``tolist``), then the
    per-env dicts are zipped together; only partially masked keys are filled row by row.
    """
    keys: list[str] = []
    cols: list[list[Any]] = []
    partial: list[tuple[str, list[Any], np.ndarray]] = []
    for k, v in info.items():
        if k.startswith("_") or k in ("final_obs", "final_info"):
            continue
        col = _split_info(v, n) if isinstance(v, dict) else (v.tolist() if isinstance(v, np.ndarray) else list(v))
        mask = info.get("_" + k)
        if mask is None or np.all(mask):
            keys.append(k)
            cols.append(col)
        else:
            partial.append((k, col, np.asarray(mask)))
    out = [dict(zip(keys, row)) for row in zip(*cols)] if keys else [{} for _ in range(n)]
    for k, col, mask in partial:
        for i in np.flatnonzero(mask):
            out[i][k] = col[i]
    return out


class SB3VecEnvAdapter(VecEnv):
    """A Gymnasium ``VectorEnv`` (autoreset ``SAME_STEP``) seen as an SB3 ``VecEnv``."""

    def __init__(self, vector_env: VectorEnv):
        mode = vector_env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnvAdapter needs a vector env with autoreset_mode SAME_STEP, got {mode!r}")
        self.venv = vector_env
        self._actions: np.ndarray | None = None
        super().__init__(vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space)
        self.metadata = dict(vector_env.metadata)

    # --------------------------------------------------------------------------- core
    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        opts = self._options
        options = None
        if any(opts):
            if any(o != opts[0] for o in opts):
                raise ValueError("SB3VecEnvAdapter: per-env reset options must be equal for the native vector env")
            options = dict(opts[0])
        obs, info = self.venv.reset(seed=seeds, options=options)
        self.reset_infos = _split_info(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, -1)

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        infos = _split_info(info, self.num_envs)
        if done.any():
            final = _split_info(info["final_info"], self.num_envs)
            for i in np.flatnonzero(done):
                self.reset_infos[i] = infos[i]
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    # --------------------------------------------------------------------- attributes
    def _idx(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        idx = self._idx(indices)
        value = getattr(self.venv, attr_name)
        if attr_name in _PER_ENV_ATTRS:
            return [value[i] for i in idx]
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = self._idx(indices)
        if len(idx) != self.num_envs:
            raise ValueError(
                "SB3VecEnvAdapter.set_attr: the native vector env shares its attributes; "
                "set them for all envs (indices=None)"
            )
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        idx = self._idx(indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._idx(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        frames = self.venv.render()
        return list(frames)
