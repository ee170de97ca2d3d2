"""How an agent's action maps to the environment's voltage-increment action.

The environment's action is a voltage *increment* (``PiezoHydraulic-v0``: ``dV = a *
max_voltage_step_v``).  An agent may act on it directly (``action_mode: increment``) or
command an *absolute* voltage (``action_mode: absolute``): ``a`` in [-1, 1] maps to
``V_cmd = min_voltage_v + (a + 1)/2 (max_voltage_v - min_voltage_v)``, and the increment
sent to the env is ``clip((V_cmd - V_prev) / max_voltage_step_v, -1, 1)`` with ``V_prev``
the applied voltage the observation reports.  The env and its limits are unchanged: the
conversion is part of the agent, done by :class:`AbsoluteVoltageVecEnv` during training
and by :class:`~agents.sb3_models.NormalizedPolicy` at evaluation.

Why: with increments, Gaussian exploration noise integrates into a random walk of the
voltage, and holding the valve's ~70 V wide band is hard to discover; PPO and SAC then
settle on bang-bang (fully open / shut in phase with the target, RMSE ~0.27).  With
absolute commands the noise does not accumulate and the mean action starts mid-range.
"""

from __future__ import annotations

import numpy as np

from piezohyd_gym.envs.config import EnvConfig, observation_names

__all__ = ["ACTION_MODES", "absolute_to_increment", "AbsoluteVoltageVecEnv"]

ACTION_MODES = ("increment", "absolute")


def absolute_to_increment(action: np.ndarray, raw_obs: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """Env actions (n, 1) that move the voltage towards the commanded absolute voltages."""
    a = np.clip(np.asarray(action, np.float64).reshape(len(raw_obs), -1)[:, 0], -1.0, 1.0)
    v_cmd = cfg.min_voltage_v + 0.5 * (a + 1.0) * (cfg.max_voltage_v - cfg.min_voltage_v)
    i_v = observation_names(cfg).index("voltage[t]")
    v_prev = np.asarray(raw_obs, np.float64)[:, i_v] * cfg.voltage_scale_v
    return np.clip((v_cmd - v_prev) / cfg.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None]


def _vec_env_wrapper_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class AbsoluteVoltageVecEnv(_vec_env_wrapper_base()):
    """SB3 VecEnv wrapper: the agent commands absolute voltages (must see raw observations,
    so it goes directly on the adapter, below VecNormalize)."""

    def __init__(self, venv, cfg: EnvConfig):
        super().__init__(venv)
        self.cfg = cfg
        self._last_obs = None

    def reset(self):
        obs = self.venv.reset()
        self._last_obs = obs
        return obs

    def step_async(self, actions):
        self.venv.step_async(absolute_to_increment(actions, self._last_obs, self.cfg))

    def step_wait(self):
        obs, rew, done, infos = self.venv.step_wait()
        self._last_obs = obs  # after an autoreset: the new episode's first observation
        return obs, rew, done, infos
