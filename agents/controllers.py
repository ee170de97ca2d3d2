"""Controllers for ``PiezoHydraulic-v0``: the protocol and the classical baselines.

**Protocol.**  A controller is any object with SB3's ``predict``::

    action, state = controller.predict(observation, state=None, episode_start=None,
                                       deterministic=True)

``observation`` has shape ``(obs_dim,)`` or ``(n_envs, obs_dim)``; ``action`` comes back
with shape ``(1,)`` or ``(n_envs, 1)``; ``state`` is the controller's own memory (``None``
for memoryless ones), handed back on the next call; ``episode_start`` (bool, per env)
tells it to forget that env's memory.  Trained SB3 models satisfy it as they are, so the
benchmark runs agents, these baselines and a user's controller alike.

**Design model.**  Both baselines are derived from the *linear* model of the actuator:
the calibrated parameter set with the linear piezoelectric stack, linearised at the
nominal ambient pressure (207 kPa, the paper's typical microjet supply) about the
operating point in the middle of the valve's working band (displacement
``seat_gap - jet_diameter / 8``, i.e. half open).  The design
(:class:`FeedforwardDesign`) is computed, not typed in: the quasi-static voltage ``V0``
of that point, the local static gain ``K = dx/dV`` there, and the low-frequency group
delay ``T`` of the linearised voltage-to-displacement transfer function
(``G(s) ~ K (1 - T s)``, so ``G^-1(s) ~ (1 + T s)/K ~ e^{sT}/K``).

* :class:`LinearFeedforward` -- static gain inverse plus the dynamic inverse as a time
  advance: it reads the target ``T + dt`` ahead from the observation's preview (linear
  interpolation between preview samples), maps it through the inverse valve law to a
  displacement, and sets ``V = V0 + (x* - x0)/K``.  The action is the increment to that
  voltage, clipped to [-1, 1].  No feedback: it cannot see the hysteresis or the
  ambient pressure.
* :class:`FeedforwardPI` -- the same feedforward plus PI feedback on the measured
  diaphragm displacement against the displacement the current target asks for, with
  anti-windup (the integrator stops when the voltage saturates).  Gains: proportional
  ``kp_loop / K`` and integral ``2 pi f_i kp_loop / K``; defaults tuned at the nominal
  plant by :func:`piezohyd_gym.agents.tuning.tune_pi` (``python -m piezohyd_gym.agents.tuning``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol, runtime_checkable

import numpy as np

from piezohyd_gym.envs.config import DISPLACEMENT_SCALE_M, EnvConfig, observation_names
from piezohyd_gym.physics.params import ActuatorParams

__all__ = [
    "Controller",
    "FeedforwardDesign",
    "LinearFeedforward",
    "FeedforwardPI",
    "NOMINAL_AMBIENT_PA",
]

NOMINAL_AMBIENT_PA = 207e3  # [Pa] 30 psia, the paper's typical microjet supply pressure


@runtime_checkable
class Controller(Protocol):
    """What the benchmark needs: SB3's ``predict`` signature."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


# ------------------------------------------------------------------------------ design
@dataclass(frozen=True)
class FeedforwardDesign:
    """Linear design model at an operating point (see the module docstring)."""

    x0_m: float  # [m] operating displacement (from rest)
    v0_v: float  # [V] quasi-static voltage of that displacement (linear stack)
    gain_m_per_v: float  # [m/V] local static gain dx/dV
    delay_s: float  # [s] low-frequency group delay of the linearised dynamics
    ambient_pa: float  # [Pa] ambient pressure of the design

    @classmethod
    def from_params(cls, params: ActuatorParams, x0_m: float, ambient_pa: float = NOMINAL_AMBIENT_PA) -> "FeedforwardDesign":
        return _design(params.replace(stack={"model": "linear"}), float(x0_m), float(ambient_pa))


@lru_cache(maxsize=8)
def _design(lin: ActuatorParams, x0: float, ambient: float) -> FeedforwardDesign:
    from piezohyd_gym.physics.statics import quasi_static_peaks
    from piezohyd_gym.physics.model import V1, X2, rhs_jac
    from piezohyd_gym.physics.model import get_plant

    volts = np.linspace(0.0, 1000.0, 401)
    disp = quasi_static_peaks(lin, lin.stack.force_per_volt * volts, ambient_pa=ambient)
    if not (disp[0] <= x0 <= disp[-1]):
        raise ValueError(f"operating displacement {x0:g} m is outside the quasi-static range "
                         f"[{disp[0]:g}, {disp[-1]:g}] m of 0-1000 V")
    v0 = float(np.interp(x0, disp, volts))
    dv = 2.0
    gain = float((np.interp(v0 + dv, volts, disp) - np.interp(v0 - dv, volts, disp)) / (2 * dv))
    # linearise the ODE at the quasi-static equilibrium of v0
    plant = get_plant(lin)
    op = plant.operating_point(ambient, n=1)
    x2 = op.x2_rest_m[0] + x0
    from piezohyd_gym.physics import diaphragm as dia

    p = ambient + float(dia.pressure(np.array(x2), lin.diaphragm))
    F = lin.stack.force_per_volt * v0
    x = np.array([[(F - (p - op.rest_pa[0]) * lin.stack.piston_area_m2) / lin.stack.stiffness_n_per_m, 0.0, p, p, x2, 0.0]])
    _, J = rhs_jac(plant, op, x, np.array([F]))
    b = np.zeros(6)
    b[V1] = lin.stack.force_per_volt / plant.m_p
    w = 2 * np.pi * 5.0  # [rad/s] well below every pole: first-order expansion holds
    H = np.linalg.solve(1j * w * np.eye(6) - J[0], b)[X2]
    delay = float(-np.angle(H) / w)
    return FeedforwardDesign(x0_m=x0, v0_v=v0, gain_m_per_v=gain, delay_s=delay, ambient_pa=ambient)


# -------------------------------------------------------------------------- controllers
class LinearFeedforward:
    """Static-gain plus preview (time-advance) inverse of the linear model; no feedback.

    Arguments: ``config`` (the :class:`EnvConfig` of the env it drives), ``design``
    (default: :class:`FeedforwardDesign` at the half-open point, 207 kPa), ``margin_m``
    (how far past the valve's band edges a fully open / fully closed target is driven,
    default 20 um), ``advance`` (use the preview time advance, default True).
    """

    def __init__(self, config: EnvConfig, design: FeedforwardDesign | None = None, margin_m: float = 20e-6,
                 advance: bool = True):
        self.config = config
        self.design = design or FeedforwardDesign.from_params(config.params, config.seat_gap_m - config.jet_diameter_m / 8)
        self.margin_m = float(margin_m)
        self.advance = bool(advance)
        names = observation_names(config)
        self._i_disp = names.index("displacement")
        self._i_v = names.index("voltage[t]")
        self._i_target = names.index("target")
        self._i_prev = [i for i, n in enumerate(names) if n.startswith("preview")]
        # sample times (in steps) of [target, preview...]
        self._lags = np.array([0.0] + [1.0 + config.preview_stride * j for j in range(config.n_preview)])
        self._vscale = config.voltage_scale_v
        self._expected_dim = len(names)

    @classmethod
    def from_env_config(cls, config: EnvConfig, **kw) -> "LinearFeedforward":
        return cls(config, **kw)

    # -- pieces -------------------------------------------------------------------------
    def _obs(self, observation) -> tuple[np.ndarray, bool]:
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if obs.ndim != 2 or obs.shape[1] != self._expected_dim:
            raise ValueError(f"observation must have shape ({self._expected_dim},) or (n, {self._expected_dim}), "
                             f"got {np.shape(observation)}")
        return obs, single

    def desired_displacement(self, opening: np.ndarray) -> np.ndarray:
        """Inverse valve law [m]; saturated targets are driven ``margin_m`` past the band."""
        c = self.config
        o = np.clip(opening, 0.0, 1.0)
        x = c.seat_gap_m - o * c.jet_diameter_m / 4.0
        x = np.where(o >= 1.0, x - self.margin_m, x)
        return np.where(o <= 0.0, x + self.margin_m, x)

    def _target_ahead(self, obs: np.ndarray) -> np.ndarray:
        seq = obs[:, [self._i_target] + self._i_prev]
        ahead = 1.0 + (self.design.delay_s / self.config.dt if self.advance else 0.0)
        ahead = min(ahead, self._lags[-1])
        j = int(np.searchsorted(self._lags, ahead, side="right") - 1)
        j = min(j, len(self._lags) - 2)
        w = (ahead - self._lags[j]) / (self._lags[j + 1] - self._lags[j])
        return (1 - w) * seq[:, j] + w * seq[:, j + 1]

    def feedforward_voltage(self, obs: np.ndarray) -> np.ndarray:
        d = self.design
        return d.v0_v + (self.desired_displacement(self._target_ahead(obs)) - d.x0_m) / d.gain_m_per_v

    def _to_action(self, v_des: np.ndarray, obs: np.ndarray, single: bool) -> np.ndarray:
        c = self.config
        v_prev = obs[:, self._i_v] * self._vscale
        v_des = np.clip(v_des, c.min_voltage_v, c.max_voltage_v)
        a = np.clip((v_des - v_prev) / c.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None]
        return a[0] if single else a

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        return self._to_action(self.feedforward_voltage(obs), obs, single), state


class FeedforwardPI(LinearFeedforward):
    """:class:`LinearFeedforward` plus PI feedback on the diaphragm displacement.

    ``V = V_ff + (kp_loop / K) e + (2 pi f_i kp_loop / K) int e dt`` with ``e = x*(target_t) -
    x_measured``; the integral is the controller's ``state`` (one value per env), reset on
    ``episode_start``, and frozen while the voltage command saturates (anti-windup).
    """

    def __init__(self, config: EnvConfig, design: FeedforwardDesign | None = None, margin_m: float = 20e-6,
                 advance: bool = True, kp_loop: float = 0.2, f_integral_hz: float = 4000.0):
        super().__init__(config, design, margin_m, advance)
        self.kp_loop = float(kp_loop)
        self.f_integral_hz = float(f_integral_hz)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        integ = np.zeros(n) if state is None else np.array(state, dtype=np.float64).reshape(n)
        if episode_start is not None:
            integ = np.where(np.asarray(episode_start, bool).reshape(-1)[:n] if np.ndim(episode_start) else bool(episode_start), 0.0, integ)
        c, d = self.config, self.design
        x_meas = obs[:, self._i_disp] * DISPLACEMENT_SCALE_M
        e = self.desired_displacement(obs[:, self._i_target]) - x_meas
        kp = self.kp_loop / d.gain_m_per_v
        ki = 2 * np.pi * self.f_integral_hz * kp
        v_ff = self.feedforward_voltage(obs)
        v_try = v_ff + kp * e + ki * (integ + e * c.dt)
        # conditional integration: hold the integral while the command saturates, at the
        # amplifier range or at the per-step increment limit (the approach from 0 V at reset)
        v_prev = obs[:, self._i_v] * self._vscale
        step_cap = min(c.max_voltage_step_v, c.slew_limit_v)
        saturated = (v_try > c.max_voltage_v) | (v_try < c.min_voltage_v) | (np.abs(v_try - v_prev) > step_cap)
        integ = np.where(saturated, integ, integ + e * c.dt)
        v = v_ff + kp * e + ki * integ
        return self._to_action(v, obs, single), integ
