"""The references and the linear controllers: :class:`ZeroAction`, :class:`ConstantVoltage`,
:class:`LinearFeedforward` and :class:`FeedforwardPI` (the linear design of
:class:`~piezohyd_gym.agents.controllers.design.FeedforwardDesign`).

* :class:`LinearFeedforward` -- static gain inverse plus the dynamic inverse as a time
  advance: it reads the target ``T + dt`` ahead from the observation's preview (linear
  interpolation between preview samples), maps it through the inverse valve law to a
  displacement, and sets ``V = V0 + (x* - x0)/K``.  The action is the increment to that
  voltage, clipped to [-1, 1].  No feedback: it cannot see the hysteresis or the
  ambient pressure.
* :class:`FeedforwardPI` -- the same feedforward plus PI feedback on the measured
  diaphragm displacement against the displacement the current target asks for, with
  anti-windup (the integrator stops when the voltage saturates).  Gains: proportional
  ``kp_loop / K`` and integral ``2 pi f_i kp_loop / K``; the constructor's defaults are
  the old nominal-plant grid's (:func:`piezohyd_gym.agents.controllers.gains.tune_pi`),
  :meth:`FeedforwardPI.from_env_config` reads the gains tuned over the randomized ambient.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from piezohyd_gym.agents.controllers.base import ObservationReader, episode_start_mask, gains_for, working_point_m
from piezohyd_gym.agents.controllers.design import FeedforwardDesign
from piezohyd_gym.envs.config import EnvConfig, observation_names

__all__ = ["ZeroAction", "ConstantVoltage", "LinearFeedforward", "FeedforwardPI"]


# -------------------------------------------------------------------------- trivial rows
class ZeroAction:
    """Holds 0 V (the action is always 0): the valve stays fully open.  Calibrates the table:
    its error is the target's distance from 1."""

    name = "zero_action"

    def __init__(self, config: EnvConfig):
        self.config = config
        self._dim = len(observation_names(config))

    @classmethod
    def from_env_config(cls, config: EnvConfig, **kw) -> ZeroAction:
        return cls(config, **kw)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.shape[-1] != self._dim or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({self._dim},) or (n, {self._dim}), got {obs.shape}")
        return (np.zeros((1,), np.float32) if obs.ndim == 1 else np.zeros((obs.shape[0], 1), np.float32)), state


class ConstantVoltage(ObservationReader):
    """Drives to one constant voltage (as fast as the increment allows) and holds it.

    ``voltage_v``: the voltage; :meth:`from_env_config` reads the one tuned for the
    nominal ambient pressure (207 kPa) on training seeds (``constant_voltage`` in
    ``configs/classical.toml``).  A reference without any model or measurement.
    """

    name = "constant_voltage"

    def __init__(self, config: EnvConfig, voltage_v: float = 460.0):
        super().__init__(config)
        self.voltage_v = float(voltage_v)

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> ConstantVoltage:
        return cls(config, **{**gains_for("constant_voltage", gains, ("voltage_v",)), **kw})

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        return self._to_action(np.full(obs.shape[0], self.voltage_v), obs, single), state


# -------------------------------------------------------------------------- linear controllers
class LinearFeedforward(ObservationReader):
    """Static-gain plus preview (time-advance) inverse of the linear model; no feedback.

    Arguments: ``config`` (the :class:`EnvConfig` of the env it drives), ``design``
    (default: :class:`FeedforwardDesign` at the half-open point, 207 kPa), ``margin_m``
    (how far past the valve's band edges a fully open / fully closed target is driven,
    default 20 um), ``advance`` (use the preview time advance, default True),
    ``advance_steps`` (the advance in steps; default ``None``: the design's group delay).
    """

    name = "feedforward"

    def __init__(
        self,
        config: EnvConfig,
        design: FeedforwardDesign | None = None,
        margin_m: float = 20e-6,
        advance: bool = True,
        advance_steps: float | None = None,
    ):
        super().__init__(config, margin_m)
        self.design = design or FeedforwardDesign.from_params(config.params, working_point_m(config))
        self.advance = bool(advance)
        self.advance_steps = None if advance_steps is None else float(advance_steps)

    @classmethod
    def from_env_config(cls, config: EnvConfig, **kw) -> LinearFeedforward:
        return cls(config, **kw)

    def _target_ahead(self, obs: np.ndarray) -> np.ndarray:
        if not self.advance:
            return self.target_at(obs, 1.0)
        adv = self.design.delay_s / self.config.dt if self.advance_steps is None else self.advance_steps
        return self.target_at(obs, 1.0 + adv)

    def feedforward_voltage(self, obs: np.ndarray) -> np.ndarray:
        d = self.design
        return d.v0_v + (self.desired_displacement(self._target_ahead(obs)) - d.x0_m) / d.gain_m_per_v

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        return self._to_action(self.feedforward_voltage(obs), obs, single), state


class FeedforwardPI(LinearFeedforward):
    """:class:`LinearFeedforward` plus PI feedback on the diaphragm displacement.

    ``V = V_ff + (kp_loop / K) e + (2 pi f_i kp_loop / K) int e dt`` with ``e = x*(target_t) -
    x_measured``; the integral is the controller's ``state`` (one value per env), reset on
    ``episode_start``, and frozen while the voltage command saturates (anti-windup).
    """

    name = "feedforward_pi"
    _PARAMS = ("kp_loop", "f_integral_hz", "margin_m", "advance_steps")

    def __init__(
        self,
        config: EnvConfig,
        design: FeedforwardDesign | None = None,
        margin_m: float = 20e-6,
        advance: bool = True,
        kp_loop: float = 0.2,
        f_integral_hz: float = 4000.0,
        advance_steps: float | None = None,
    ):
        super().__init__(config, design, margin_m, advance, advance_steps)
        self.kp_loop = float(kp_loop)
        self.f_integral_hz = float(f_integral_hz)

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> FeedforwardPI:
        """Built with the gains tuned over the randomized ambient (``feedforward_pi`` in
        ``configs/classical.toml``); the constructor's defaults are the older nominal-plant ones."""
        return cls(config, **{**gains_for(cls.name, gains, cls._PARAMS), **kw})

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        integ = np.zeros(n) if state is None else np.array(state, dtype=np.float64).reshape(n)
        integ = np.where(episode_start_mask(episode_start, n), 0.0, integ)
        c, d = self.config, self.design
        x_meas = self.measured_displacement(obs)
        e = self.desired_displacement(obs[:, self._i_target]) - x_meas
        kp = self.kp_loop / d.gain_m_per_v
        ki = 2 * np.pi * self.f_integral_hz * kp
        v_ff = self.feedforward_voltage(obs)
        v_try = v_ff + kp * e + ki * (integ + e * c.dt)
        # conditional integration: hold the integral while the command saturates, at the
        # amplifier range or at the per-step increment limit (the approach from 0 V at reset)
        v_prev = self.applied_voltage(obs)
        step_cap = min(c.max_voltage_step_v, c.slew_limit_v)
        saturated = (v_try > c.max_voltage_v) | (v_try < c.min_voltage_v) | (np.abs(v_try - v_prev) > step_cap)
        integ = np.where(saturated, integ, integ + e * c.dt)
        v = v_ff + kp * e + ki * integ
        return self._to_action(v, obs, single), integ
