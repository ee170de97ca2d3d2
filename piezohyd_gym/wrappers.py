"""Gymnasium wrappers of ``PiezoHydraulic-v0``: the agent commands an absolute voltage.

The environment's action is a voltage *increment* (``dV = a * max_voltage_step_v``).
:class:`AbsoluteVoltage` (scalar env) and :class:`AbsoluteVoltageVector` (the native
vector env) let the agent command an *absolute* voltage instead: an action ``a`` in
[-1, 1] commands ::

    V = min_voltage_v + (a + 1)/2 (max_voltage_v - min_voltage_v)

and the wrapper sends the env the increment ``clip((V - V_prev) / max_voltage_step_v,
-1, 1)`` (float32, the env's action dtype), where ``V_prev`` is the voltage applied now,
read from the wrapped env's own state (``env.unwrapped``), so the conversion does not
depend on the observation (its layout, normalization or any observation wrapper).  The
env, its action space, its limits (slew rate, voltage range) and its observations are
unchanged: an action outside [-1, 1] is clipped, a command the slew limit cannot reach in
one step is approached at the limit.

``V_prev`` is taken at the precision the agent observes it (float32 at the observation
scale ``voltage_scale_v``, a few 1e-5 V from the float64 state): that is the conversion
the shipped models were trained and benchmarked with, and it keeps their trajectories
bit for bit (``tests/test_wrappers.py``).

With rl-baselines3-zoo (``env_wrapper`` in ``configs/<algo>.yml``)::

    env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage

``piezohyd train`` reads the same key and applies the vector form,
``AbsoluteVoltage.vector_wrapper`` (:class:`AbsoluteVoltageVector`), to the native
batched env, which the training keeps.

Why: with increments, Gaussian exploration noise integrates into a random walk of the
voltage, and holding the valve's ~70 V wide working band is hard to discover; PPO and
SAC settle on bang-bang tracking (fully open / shut in phase with the target, RMSE
~0.27).  With absolute commands the noise does not accumulate and the mean action
starts mid-range.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorActionWrapper, VectorEnv

from .envs.functional import EnvConfig, validate_actions

__all__ = ["AbsoluteVoltage", "AbsoluteVoltageVector", "absolute_voltage_to_increment"]


def _observed_voltage(v: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """``v`` [V] at the precision of the observation (float32 of ``v / voltage_scale_v``)."""
    scale = cfg.voltage_scale_v
    return np.asarray(np.asarray(v, np.float64) * (1.0 / scale), np.float32).astype(np.float64) * scale


def absolute_voltage_to_increment(actions: Any, voltage_v: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """Env actions (n, 1) float32 that move the applied voltages ``voltage_v`` (n,) towards
    the absolute voltages commanded by ``actions`` ((n, 1) or (n,), in [-1, 1])."""
    v_prev = _observed_voltage(np.atleast_1d(voltage_v), cfg)
    a = np.clip(validate_actions(actions, len(v_prev)), -1.0, 1.0)
    v_cmd = cfg.min_voltage_v + 0.5 * (a + 1.0) * (cfg.max_voltage_v - cfg.min_voltage_v)
    return np.clip((v_cmd - v_prev) / cfg.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None]


def _applied_voltage(base: Any) -> np.ndarray:
    """(N,) [V] the env's applied voltage: its own state (``EnvState.voltage``), 0 V before a reset."""
    state = base.state
    if state is None:
        return np.zeros(getattr(base, "num_envs", 1))
    return state.voltage


def _piezo_core(env: Any, wrapper: str):
    """The unwrapped ``PiezoHydraulic-v0`` (scalar or vector) under ``env``."""
    base = env.unwrapped
    if not hasattr(base, "state") or not hasattr(base, "config"):
        raise TypeError(f"{wrapper} wraps PiezoHydraulic-v0 (scalar or native vector env), got {type(base).__name__}")
    return base


class AbsoluteVoltage(gym.ActionWrapper):
    """Scalar ``PiezoHydraulic-v0``: the action commands an absolute voltage (module docstring).

    ``gymnasium.make("PiezoHydraulic-v0")`` wrapped as ``AbsoluteVoltage(env)``; the action
    space stays ``Box(-1, 1, (1,), float32)``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._base = _piezo_core(env, "AbsoluteVoltage")

    def action(self, action: Any) -> np.ndarray:
        base = self._base
        return absolute_voltage_to_increment(action, _applied_voltage(base), base.config)[0]


class AbsoluteVoltageVector(VectorActionWrapper):
    """The native vector env (``gymnasium.make_vec("PiezoHydraulic-v0", num_envs=N)``): the
    actions (N, 1) command absolute voltages, each row from that sub-env's applied voltage.

    Row ``i`` gets exactly what :class:`AbsoluteVoltage` gives a scalar env in the same
    state.  After an autoreset (``SAME_STEP``) a row's voltage is the new episode's 0 V.
    """

    def __init__(self, env: VectorEnv):
        super().__init__(env)
        self._base = _piezo_core(env, "AbsoluteVoltageVector")

    def actions(self, actions: Any) -> np.ndarray:
        base = self._base
        return absolute_voltage_to_increment(actions, _applied_voltage(base), base.config)


#: the form of the wrapper for the native vector env (read by ``piezohyd train``)
AbsoluteVoltage.vector_wrapper = AbsoluteVoltageVector
