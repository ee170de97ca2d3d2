"""Controllers for ``PiezoHydraulic-v0``: the protocol and the classical baselines.

**Protocol.**  A controller is any object with SB3's ``predict``::

    action, state = controller.predict(observation, state=None, episode_start=None,
                                       deterministic=True)

``observation`` has shape ``(obs_dim,)`` or ``(n_envs, obs_dim)``; ``action`` comes back
with shape ``(1,)`` or ``(n_envs, 1)``; ``state`` is the controller's own memory (``None``
for memoryless ones), handed back on the next call; ``episode_start`` (bool, per env)
tells it to forget that env's memory.  Trained SB3 models satisfy it as they are, so the
benchmark runs agents, these baselines and a user's controller alike.

**The rows of the benchmark**, weakest first (``classical_controllers`` of
:mod:`piezohyd_gym.agents.benchmark.run`; gains from ``configs/classical.toml``, tuned on
training seeds only by ``python -m piezohyd_gym.agents.controllers.gains``):

* :class:`ZeroAction` -- holds 0 V: the valve stays fully open (calibrates the reader);
* :class:`ConstantVoltage` -- the best constant voltage for the nominal ambient (207 kPa);
* :class:`LinearFeedforward`, :class:`FeedforwardPI` -- the linear design below;
* :class:`InverseFeedforwardPI` -- the field's standard: invert the calibrated nonlinear
  quasi-static map -- the HEM stack with its minor-loop memory (:class:`HysteresisModel`,
  an internal copy of the hysteron state driven by the applied voltage the observation
  reports) and the hydraulics' static displacement(force) map (:class:`StaticMap`) --
  instead of a linear gain, with a dynamic inverse over the preview
  (:class:`PreviewInverse`, or a time advance and an optional :class:`InputShaper`) and
  PI feedback on the displacement added before the inversion;
* :class:`InverseFeedforwardDOB` -- the same feedforward with a disturbance observer: an
  internal copy of the calibrated model at 207 kPa runs beside the plant, and the slowly
  varying residual is read as the ambient pressure that explains it.

**Linear design model.**  :class:`LinearFeedforward` and :class:`FeedforwardPI` are derived
from the *linear* model of the actuator:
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
  ``kp_loop / K`` and integral ``2 pi f_i kp_loop / K``; the constructor's defaults are
  the old nominal-plant grid's (:func:`piezohyd_gym.agents.controllers.gains.tune_pi`),
  :meth:`FeedforwardPI.from_env_config` reads the gains tuned over the randomized ambient.

The oracle -- model-predictive control with the true plant, state, ambient and targets,
the upper reference -- is :mod:`piezohyd_gym.agents.controllers.oracle`, not a deployable controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from piezohyd_gym.envs.config import DISPLACEMENT_SCALE_M, EnvConfig, observation_names
from piezohyd_gym.physics.params import ActuatorParams

__all__ = [
    "FeedforwardDesign",
    "LinearFeedforward",
    "FeedforwardPI",
    "ZeroAction",
    "ConstantVoltage",
    "InverseFeedforwardPI",
    "InverseFeedforwardDOB",
    "HysteresisModel",
    "StaticMap",
    "PreviewInverse",
    "InputShaper",
    "dominant_mode",
    "step_response",
    "load_gains",
    "GAINS_FILE",
    "NOMINAL_AMBIENT_PA",
]

NOMINAL_AMBIENT_PA = 207e3  # [Pa] 30 psia, the paper's typical microjet supply pressure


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
    x = _static_state(plant, op, (F - (p - op.rest_pa[0]) * lin.stack.piston_area_m2) / lin.stack.stiffness_n_per_m, p, x2)
    _, J = rhs_jac(plant, op, x, np.array([F]))
    b = np.zeros(plant.nx)
    b[V1] = lin.stack.force_per_volt / plant.m_p
    w = 2 * np.pi * 5.0  # [rad/s] well below every pole: first-order expansion holds
    H = np.linalg.solve(1j * w * np.eye(plant.nx) - J[0], b)[X2]
    delay = float(-np.angle(H) / w)
    return FeedforwardDesign(x0_m=x0, v0_v=v0, gain_m_per_v=gain, delay_s=delay, ambient_pa=ambient)


def _static_state(plant, op, x1: float, p: float, x2: float) -> np.ndarray:
    """The (1, plant.nx) state at rest in motion: piston x1, both pressures p, apex x2 (no
    velocity, no nozzle flow: also the 7-state model's with [fluid] nozzle_inertance = "slug")."""
    from piezohyd_gym.physics.model import P1, P2, X1, X2

    x = plant.rest_state(op)
    x[:, X1], x[:, P1], x[:, P2], x[:, X2] = x1, p, p, x2
    return x


def dominant_mode(params: ActuatorParams, x0_m: float, ambient_pa: float = NOMINAL_AMBIENT_PA) -> tuple[float, float]:
    """(natural frequency [Hz], damping ratio) of the least-damped oscillatory mode of the
    hydraulics linearised at the quasi-static equilibrium of displacement ``x0_m``.

    For the calibrated set: 3.94 kHz, damping 0.096 at the half-open point and 207 kPa
    (3.91-3.98 kHz, 0.095-0.097 over 0-690 kPa): the oil column on the diaphragm rings
    for ~20 control steps after a sharp change of force.
    """
    return _mode(params, float(x0_m), float(ambient_pa))


@lru_cache(maxsize=8)
def _mode(params: ActuatorParams, x0: float, ambient: float) -> tuple[float, float]:
    from piezohyd_gym.physics import diaphragm as dia
    from piezohyd_gym.physics.model import get_plant, rhs_jac
    from piezohyd_gym.physics.statics import quasi_static_peaks

    forces = np.linspace(0.0, 30e3, 1501)
    disp = quasi_static_peaks(params, forces, ambient_pa=ambient)
    F = float(np.interp(x0, disp, forces))
    plant = get_plant(params)
    op = plant.operating_point(ambient, n=1)
    x2 = op.x2_rest_m[0] + x0
    p = ambient + float(dia.pressure(np.array(x2), params.diaphragm))
    x = _static_state(plant, op, (F - (p - op.rest_pa[0]) * params.stack.piston_area_m2) / params.stack.stiffness_n_per_m, p, x2)
    _, J = rhs_jac(plant, op, x, np.array([F]))
    ev = np.linalg.eigvals(J[0])
    osc = ev[ev.imag > 1e-6 * np.abs(ev)]
    if osc.size == 0:
        raise ValueError("the linearised hydraulics have no oscillatory mode")
    e = osc[np.argmin(-osc.real / np.abs(osc))]
    return float(abs(e) / (2 * np.pi)), float(-e.real / abs(e))


@dataclass(frozen=True)
class InputShaper:
    """A zero-vibration input shaper (Singer and Seering, 1990): the command is the sum of
    delayed, scaled copies of the reference, ``u(t) = sum_i A_i r(t - t_i)``, placed so that
    the copies cancel the ringing of a mode of damping ``zeta`` and damped period ``T_d``.

    ``kind``: ``"zv"`` (two impulses, ``0`` and ``T_d/2``) or ``"zvd"`` (three, ``0, T_d/2, T_d``;
    zero derivative at the design frequency too: robust to a few per cent of frequency
    error); ``"none"``: the identity.  ``period_scale`` stretches the delays (tuning).
    Delays are in control steps (fractional: linear interpolation of the reference history).
    """

    delays_steps: tuple[float, ...]
    amplitudes: tuple[float, ...]

    @classmethod
    def design(cls, kind: str, freq_hz: float, zeta: float, dt: float, period_scale: float = 1.0) -> "InputShaper":
        if kind == "none":
            return cls((0.0,), (1.0,))
        K = float(np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2)))
        half = period_scale * 0.5 / (freq_hz * np.sqrt(1.0 - zeta**2)) / dt
        if kind == "zv":
            a = np.array([1.0, K])
        elif kind == "zvd":
            a = np.array([1.0, 2 * K, K * K])
        else:
            raise ValueError(f"shaper must be 'none', 'zv' or 'zvd', got {kind!r}")
        return cls(tuple(float(v) for v in half * np.arange(a.size)), tuple(float(v) for v in a / a.sum()))

    @property
    def history(self) -> int:
        """Length of the reference history it needs (samples, newest first)."""
        return int(np.ceil(max(self.delays_steps))) + 2

    def apply(self, hist: np.ndarray) -> np.ndarray:
        """Shaped value from ``hist`` (N, history), ``hist[:, k]`` the reference ``k`` steps ago."""
        out = np.zeros(hist.shape[0])
        for d, a in zip(self.delays_steps, self.amplitudes):
            k = int(np.floor(d))
            w = d - k
            out += a * ((1 - w) * hist[:, k] + (w * hist[:, k + 1] if w else 0.0))
        return out


# -------------------------------------------------------------------------- observation
class _ObservationReader:
    """Observation layout of one :class:`EnvConfig`: indices, preview interpolation, output map.

    The shared plumbing of every controller here: the observation check, the target at a
    fractional number of steps ahead (linear interpolation between the target and the
    preview samples), the inverse valve law and the voltage-to-action map.
    """

    def __init__(self, config: EnvConfig, margin_m: float = 20e-6):
        self.config = config
        self.margin_m = float(margin_m)
        names = observation_names(config)
        self._i_disp = names.index("displacement")
        self._i_v = names.index("voltage[t]")
        self._i_target = names.index("target")
        self._i_prev = [i for i, n in enumerate(names) if n.startswith("preview")]
        # sample times (in steps) of [target, preview...]
        self._lags = np.array([0.0] + [1.0 + config.preview_stride * j for j in range(config.n_preview)])
        self._vscale = config.voltage_scale_v
        self._expected_dim = len(names)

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

    def target_at(self, obs: np.ndarray, ahead_steps: float) -> np.ndarray:
        """Target ``ahead_steps`` (>= 0, fractional) after the current sample, from the preview."""
        seq = obs[:, [self._i_target] + self._i_prev]
        if len(self._lags) == 1:
            return seq[:, 0]
        ahead = float(np.clip(ahead_steps, 0.0, self._lags[-1]))
        j = int(np.searchsorted(self._lags, ahead, side="right") - 1)
        j = min(j, len(self._lags) - 2)
        w = (ahead - self._lags[j]) / (self._lags[j + 1] - self._lags[j])
        return (1 - w) * seq[:, j] + w * seq[:, j + 1]

    def applied_voltage(self, obs: np.ndarray) -> np.ndarray:
        """The voltage applied in the last step [V] (``voltage[t]`` of the observation)."""
        return obs[:, self._i_v] * self._vscale

    def measured_displacement(self, obs: np.ndarray) -> np.ndarray:
        return obs[:, self._i_disp] * DISPLACEMENT_SCALE_M

    def _to_action(self, v_des: np.ndarray, obs: np.ndarray, single: bool) -> np.ndarray:
        c = self.config
        v_prev = self.applied_voltage(obs)
        v_des = np.clip(np.nan_to_num(v_des, nan=0.0), c.min_voltage_v, c.max_voltage_v)
        a = np.clip((v_des - v_prev) / c.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None]
        return a[0] if single else a


def _episode_start_mask(episode_start, n: int) -> np.ndarray:
    """``episode_start`` (None, a bool, or per env) as a bool array (n,)."""
    if episode_start is None:
        return np.zeros(n, bool)
    es = np.asarray(episode_start, bool)
    if es.ndim == 0:
        return np.full(n, bool(es))
    return es.reshape(-1)[:n]


# ----------------------------------------------------------------- preview inverse (FIR)
def step_response(params: ActuatorParams, x0_m: float, ambient_pa: float, dt: float, substeps: int, method: str,
                  n_steps: int = 200) -> np.ndarray:
    """Normalised small-signal step response of the displacement to the stack force at the
    quasi-static equilibrium of ``x0_m`` (simulated with the batched core, linear stack).

    ``s[m]``: the response ``m`` samples after the sample at which the force steps (the
    env's convention: the voltage commanded at step ``k`` is reached at sample ``k + 1``,
    where the displacement is observed), divided by its final value (unit static gain).
    """
    return _step_response(params, float(x0_m), float(ambient_pa), float(dt), int(substeps), str(method), int(n_steps))


@lru_cache(maxsize=8)
def _step_response(params, x0, ambient, dt, substeps, method, n_steps) -> np.ndarray:
    from piezohyd_gym.physics.core import advance, initial_state
    from piezohyd_gym.physics.model import X2, get_plant
    from piezohyd_gym.physics.statics import quasi_static_peaks

    lin = params.replace(stack={"model": "linear"})
    plant = get_plant(lin)
    op = plant.operating_point(ambient, n=2)
    forces = np.linspace(0.0, 30e3, 1501)
    v0 = float(np.interp(x0, quasi_static_peaks(lin, forces, ambient_pa=ambient), forces)) / lin.stack.force_per_volt
    st = initial_state(plant, op)
    for v in np.r_[np.linspace(0.0, v0, 400), np.full(2000, v0)]:
        st = advance(plant, op, st, np.array([v, v]), dt, substeps, method)
    dv = 0.5  # [V] small signal
    out = np.empty(n_steps)
    for m in range(n_steps):
        st = advance(plant, op, st, np.array([v0, v0 + dv]), dt, substeps, method)
        out[m] = st.x[1, X2] - st.x[0, X2]
    return out / out[-1]


@dataclass(frozen=True)
class PreviewInverse:
    """A linear preview feedforward ``u_k = sum_j h_j r_{k+j}``: the least-squares inverse of
    the hydraulics' small-signal dynamics over the target preview.

    ``r`` is the wanted displacement sequence (inverse valve law of the targets), ``u`` the
    displacement-equivalent command (what the static map turns into a force), ``j`` runs
    over ``-n_past .. horizon`` (the past references the controller remembers and the
    preview; with one step of memory the preview is dense: the previous observation's
    preview holds the even offsets).  The taps ``h`` minimise, over pulse trains drawn
    from the target distribution, ``sum_k (x_{k+1} - r_{k+1})^2 + reg (u_k - u_{k-1})^2``
    with ``x = g * u`` the small-signal response (:func:`step_response`), and
    ``sum_j h_j = 1`` (the static inverse stays exact).  The generalisation of the linear
    feedforward's time advance (one tap) to an inverse of the mode that rings.
    """

    taps: tuple[int, ...]
    coef: tuple[float, ...]

    @classmethod
    def design(cls, config: EnvConfig, ambient_pa: float = NOMINAL_AMBIENT_PA, n_past: int = 16, reg: float = 1e-2,
               n_trains: int = 24, seed: int = 0) -> "PreviewInverse":
        return _preview_inverse(config, float(ambient_pa), int(n_past), float(reg), int(n_trains), int(seed))

    @property
    def n_past(self) -> int:
        return -min(self.taps)

    def apply(self, window: np.ndarray) -> np.ndarray:
        """``u`` from ``window`` (N, n_past + horizon + 1): ``r_{k-n_past} .. r_{k+horizon}``."""
        return window @ np.asarray(self.coef)


@lru_cache(maxsize=16)
def _preview_inverse(config: EnvConfig, ambient: float, n_past: int, reg: float, n_trains: int, seed: int) -> PreviewInverse:
    from piezohyd_gym.envs import targets as tg

    x0 = config.seat_gap_m - config.jet_diameter_m / 8
    s = step_response(config.params, x0, ambient, config.dt, config.substeps, config.method)
    g = np.diff(np.r_[0.0, s])  # x_{k+1} = sum_m g_m u_{k-m}
    H = config.preview_horizon
    taps = np.arange(-n_past, H + 1)
    reader = _ObservationReader(config)
    rng = np.random.default_rng([seed, 20250])
    T = 1200
    Z, Y, D = [], [], []
    for _ in range(n_trains):
        r = reader.desired_displacement(tg.generate_targets(rng, T, config.dt, config.target_config)[0]) - x0
        c = np.convolve(r, g)[:T]
        ks = np.arange(n_past + 1, T - H - 1)
        Z.append(c[ks[:, None] + taps[None, :]])
        Y.append(r[ks + 1])
        D.append(r[ks[:, None] + taps[None, :]] - r[ks[:, None] - 1 + taps[None, :]])
    Z, Y, D = np.concatenate(Z), np.concatenate(Y), np.concatenate(D)
    scale = np.sqrt(len(Y))
    A = np.vstack([Z, np.sqrt(reg) * D, 1e3 * scale * np.ones((1, taps.size)) / scale])
    b = np.r_[Y, np.zeros(len(D)), 1e3]
    h = np.linalg.lstsq(A, b, rcond=None)[0]
    return PreviewInverse(taps=tuple(int(t) for t in taps), coef=tuple(float(v) for v in h))


# -------------------------------------------------------------------------- tuned gains
#: the committed file of tuned gains (package data), written by ``python -m piezohyd_gym.agents.controllers.gains``
GAINS_FILE = "classical.toml"


def load_gains(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """The tuned gains ``{controller: {parameter: value}}`` (default: the shipped ``configs/classical.toml``).

    TOML (read with the standard library's ``tomllib``), so that the core install, without
    PyYAML, reads it.  A missing file gives ``{}``: every controller then uses its
    constructor defaults.
    """
    import tomllib

    if path is None:
        from importlib import resources

        res = resources.files("piezohyd_gym.configs") / GAINS_FILE
        if not res.is_file():
            return {}
        data = tomllib.loads(res.read_text(encoding="utf-8"))
    else:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    return {k: v for k, v in data.items() if isinstance(v, dict) and k not in ("meta",)}


def _gains_for(key: str, gains: Mapping[str, Any] | None, allowed: Sequence[str]) -> dict[str, Any]:
    """Constructor arguments from ``gains`` (a flat mapping), or from section ``key`` of the gains file."""
    sec = load_gains().get(key, {}) if gains is None else dict(gains)
    return {k: v for k, v in sec.items() if k in allowed}


# -------------------------------------------------------------------------- trivial rows
class ZeroAction:
    """Holds 0 V (the action is always 0): the valve stays fully open.  Calibrates the table:
    its error is the target's distance from 1."""

    name = "zero_action"

    def __init__(self, config: EnvConfig):
        self.config = config
        self._dim = len(observation_names(config))

    @classmethod
    def from_env_config(cls, config: EnvConfig, **kw) -> "ZeroAction":
        return cls(config, **kw)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.shape[-1] != self._dim or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({self._dim},) or (n, {self._dim}), got {obs.shape}")
        return (np.zeros((1,), np.float32) if obs.ndim == 1 else np.zeros((obs.shape[0], 1), np.float32)), state


class ConstantVoltage(_ObservationReader):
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
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> "ConstantVoltage":
        return cls(config, **{**_gains_for("constant_voltage", gains, ("voltage_v",)), **kw})

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        return self._to_action(np.full(obs.shape[0], self.voltage_v), obs, single), state


# ------------------------------------------------------------------- nonlinear model pieces
class HysteresisModel:
    """The stack's blocked force with its memory: an internal copy of the HEM hysteron state.

    Driven by the applied voltages that the observation reports (``voltage[t]``), the copy
    is the plant's own state (the HEM is a deterministic operator of the voltage history,
    evaluated at the samples), so :meth:`inverse` inverts the *current* minor loop: the
    voltage whose relay update from the present state gives a wanted force.  For the
    linear stack (``stack.model = "linear"``) the force is ``c V`` and the state ``None``.
    """

    def __init__(self, params: ActuatorParams):
        from piezohyd_gym.physics.model import get_plant

        plant = get_plant(params)
        self.hem = plant.hem
        self.p0 = plant.hem_p0
        self.layer_m = params.stack.layer_thickness_m
        self.force_per_volt = params.stack.force_per_volt

    def initial(self, n: int) -> np.ndarray | None:
        """The poled rest state of ``n`` stacks (0 V)."""
        return None if self.hem is None else self.hem.poled_state(n)

    def force(self, voltage_v: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(force [N], new state) after the voltage moves (monotonically) to ``voltage_v``."""
        v = np.asarray(voltage_v, float)
        if self.hem is None:
            return self.force_per_volt * v, None
        e = v / self.layer_m
        s = self.hem.relay_target(e, state)
        return self.hem.force(e, s, self.p0), s

    def inverse(self, force_n: np.ndarray, state: np.ndarray | None, v_lo: np.ndarray, v_hi: np.ndarray,
                tol_n: float = 0.05, max_iter: int = 40) -> np.ndarray:
        """Voltage in ``[v_lo, v_hi]`` whose force from ``state`` is ``force_n`` (clamped to the bracket).

        The force is continuous and non-decreasing in the voltage (a Preisach operator), so
        the Illinois variant of regula falsi on the bracket converges (a few iterations:
        the force is nearly linear where no hysteron switches).
        """
        F = np.asarray(force_n, float)
        lo = np.array(v_lo, float, copy=True)
        hi = np.array(v_hi, float, copy=True)
        if self.hem is None:
            return np.clip(F / self.force_per_volt, lo, hi)
        flo = self.force(lo, state)[0] - F
        fhi = self.force(hi, state)[0] - F
        out = np.where(flo >= 0, lo, np.where(fhi <= 0, hi, np.nan))
        act = np.isnan(out)
        if not act.any():
            return out
        idx = np.flatnonzero(act)
        s = state[idx]
        lo, hi, flo, fhi, Fi = lo[idx], hi[idx], flo[idx], fhi[idx], F[idx]
        side = np.zeros(idx.size)
        v = 0.5 * (lo + hi)
        for _ in range(max_iter):
            v = hi - fhi * (hi - lo) / np.where(fhi - flo > 0, fhi - flo, 1.0)
            v = np.clip(v, lo, hi)
            fv = self.force(v, s)[0] - Fi
            if np.all(np.abs(fv) < tol_n):
                break
            up = fv > 0  # root below v
            hi = np.where(up, v, hi)
            fhi = np.where(up, fv, fhi)
            lo = np.where(up, lo, v)
            flo = np.where(up, flo, fv)
            # Illinois: halve the stale end's residual when the same end is kept twice
            flo = np.where(up & (side > 0), 0.5 * flo, flo)
            fhi = np.where(~up & (side < 0), 0.5 * fhi, fhi)
            side = np.where(up, 1.0, -1.0)
        out[idx] = v
        return out


@dataclass(frozen=True)
class StaticMap:
    """Quasi-static diaphragm displacement ``x(F; P0)`` [m] under stack force ``F`` on a grid of
    ambient pressures ``P0`` (:func:`piezohyd_gym.physics.statics.quasi_static_peaks`, the
    hydraulics' stable branch), and its inverses in ``F`` and in ``P0``.

    ``disp[a, f]`` increases in ``f`` (force) and in ``a`` (ambient: the entrained-air
    bulk modulus stiffens the oil as the absolute pressure rises).  Lookups interpolate
    linearly and clamp to the grid.
    """

    forces_n: np.ndarray  # (F,) uniform
    ambients_pa: np.ndarray  # (A,) increasing
    disp_m: np.ndarray  # (A, F)

    @classmethod
    def from_params(cls, params: ActuatorParams, ambients_pa: Sequence[float] = (NOMINAL_AMBIENT_PA,),
                    f_max_n: float = 20e3, n_forces: int = 801) -> "StaticMap":
        return _static_map(params, tuple(float(a) for a in ambients_pa), float(f_max_n), int(n_forces))

    def _amb_rows(self, ambient: np.ndarray) -> np.ndarray:
        """``x(F; P0)`` at each row's ambient (N, F)."""
        a = self.ambients_pa
        if a.size == 1:
            return np.broadcast_to(self.disp_m[0], (np.size(ambient), self.forces_n.size))
        amb = np.clip(np.asarray(ambient, float), a[0], a[-1])
        j = np.clip(np.searchsorted(a, amb, side="right") - 1, 0, a.size - 2)
        w = ((amb - a[j]) / (a[j + 1] - a[j]))[:, None]
        return (1 - w) * self.disp_m[j] + w * self.disp_m[j + 1]

    def _force_cols(self, force: np.ndarray) -> np.ndarray:
        """``x(F; P0)`` at each row's force for every grid ambient (N, A)."""
        f = self.forces_n
        u = np.clip((np.asarray(force, float) - f[0]) / (f[1] - f[0]), 0.0, f.size - 1.000001)
        i = u.astype(int)
        w = u - i
        return ((1 - w) * self.disp_m[:, i] + w * self.disp_m[:, i + 1]).T

    def displacement(self, force: np.ndarray, ambient: np.ndarray | float) -> np.ndarray:
        """``x(F; P0)`` [m] per row."""
        force = np.asarray(force, float)
        amb = np.broadcast_to(np.asarray(ambient, float), force.shape)
        cols = self._force_cols(force)  # (N, A)
        a = self.ambients_pa
        if a.size == 1:
            return cols[:, 0]
        amb_c = np.clip(amb, a[0], a[-1])
        j = np.clip(np.searchsorted(a, amb_c, side="right") - 1, 0, a.size - 2)
        w = (amb_c - a[j]) / (a[j + 1] - a[j])
        r = np.arange(force.size)
        return (1 - w) * cols[r, j] + w * cols[r, j + 1]

    def force_for(self, disp: np.ndarray, ambient: np.ndarray | float) -> np.ndarray:
        """The force [N] whose quasi-static displacement at ``ambient`` is ``disp`` (per row)."""
        disp = np.asarray(disp, float)
        rows = self._amb_rows(np.broadcast_to(np.asarray(ambient, float), disp.shape))
        k = np.clip((rows < disp[:, None]).sum(axis=1), 1, self.forces_n.size - 1)
        r = np.arange(disp.size)
        x0, x1 = rows[r, k - 1], rows[r, k]
        w = np.clip((disp - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
        return self.forces_n[k - 1] + w * (self.forces_n[k] - self.forces_n[k - 1])

    def ambient_for(self, disp: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The ambient pressure [Pa] (clamped to the grid) whose ``x(force; P0)`` is ``disp``."""
        cols = self._force_cols(force)  # (N, A), increasing along A
        a = self.ambients_pa
        disp = np.asarray(disp, float)
        k = np.clip((cols < disp[:, None]).sum(axis=1), 1, a.size - 1)
        r = np.arange(disp.size)
        x0, x1 = cols[r, k - 1], cols[r, k]
        w = np.clip((disp - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
        return a[k - 1] + w * (a[k] - a[k - 1])


@lru_cache(maxsize=8)
def _static_map(params: ActuatorParams, ambients: tuple[float, ...], f_max: float, n_forces: int) -> StaticMap:
    from piezohyd_gym.physics.statics import quasi_static_peaks

    forces = np.linspace(0.0, f_max, n_forces)
    disp = np.array([quasi_static_peaks(params, forces, ambient_pa=a) for a in ambients])
    if not np.all(np.isfinite(disp)):
        raise ValueError("the quasi-static map has no stable branch over the force grid; lower f_max_n")
    disp = np.maximum.accumulate(disp, axis=1)  # guard the inverse against flat numerical wiggles
    return StaticMap(forces_n=forces, ambients_pa=np.array(ambients), disp_m=disp)


# ------------------------------------------------------------------ inverse feedforward
class _InverseFeedforward(_ObservationReader):
    """Shared part of the inverse-hysteresis controllers: reference, shaper, nonlinear inverse.

    The wanted displacement (target ``1 + advance_steps`` ahead through the inverse valve
    law) goes through the inverse quasi-static hydraulics ``F = x^-1(x; P0)``
    (:class:`StaticMap`); that feedforward force is passed through an :class:`InputShaper`
    for the hydraulics' lightly damped mode (designed from the linearisation at the
    half-open point, :func:`dominant_mode`), whose history starts at the rest force 0 at
    each episode start, so the approach from rest is shaped too; the feedback's correction
    is added as a force, unshaped; the total goes through the inverse of the stack's
    current minor loop ``V = F^-1(F | hysterons)`` (:class:`HysteresisModel`).
    """

    def __init__(self, config: EnvConfig, advance_steps: float, margin_m: float,
                 design_ambient_pa: float = NOMINAL_AMBIENT_PA, ambients_pa: Sequence[float] | None = None,
                 shaper: str = "none", shaper_scale: float = 1.0, feedforward: str = "advance",
                 fir_reg: float = 1e-2, fir_past: int = 16):
        super().__init__(config, margin_m)
        if feedforward not in ("advance", "fir"):
            raise ValueError(f"feedforward must be 'advance' or 'fir', got {feedforward!r}")
        self.feedforward = feedforward
        self.fir = (PreviewInverse.design(config, design_ambient_pa, n_past=int(fir_past), reg=float(fir_reg))
                    if feedforward == "fir" else None)
        if self.fir is not None:
            H = config.preview_horizon
            lags = self._lags.astype(int)
            self._w_now = _interp_matrix(list(lags), H)
            self._w_full = _interp_matrix(list(lags) + [int(q) - 1 for q in lags[1:]], H)
        self.advance_steps = float(advance_steps)
        self.design_ambient_pa = float(design_ambient_pa)
        self.hysteresis = HysteresisModel(config.params)
        self.static = StaticMap.from_params(config.params, ambients_pa or (self.design_ambient_pa,))
        self.shaper_kind = str(shaper)
        self.shaper_scale = float(shaper_scale)
        mode = dominant_mode(config.params, config.seat_gap_m - config.jet_diameter_m / 8, self.design_ambient_pa)
        self.shaper = InputShaper.design(self.shaper_kind, *mode, config.dt, self.shaper_scale)
        self._bracket_v = 1.5 * config.max_voltage_step_v

    def reference(self, obs: np.ndarray, mem: "_RefMemory | None", start: np.ndarray) -> tuple[np.ndarray, "_RefMemory | None"]:
        """(feedforward displacement [m], new memory).

        ``feedforward="advance"``: the target ``1 + advance_steps`` ahead through the inverse
        valve law.  ``"fir"``: the :class:`PreviewInverse` of the dense reference window
        (past wanted displacements from memory -- at an episode start, the rest position 0
        -- and the preview, its even offsets from the previous observation).
        """
        if self.fir is None:
            return self.desired_displacement(self.target_at(obs, 1.0 + self.advance_steps)), None
        n = obs.shape[0]
        P = self.fir.n_past
        if mem is None or mem.past.shape != (n, P):
            mem = _RefMemory(np.zeros((n, P)), np.zeros((n, len(self._i_prev))), np.zeros(n, bool))
            start = np.ones(n, bool)
        past = np.where(start[:, None], 0.0, mem.past)  # at rest before the start: displacement 0
        has_prev = mem.has_prev & ~start
        now = np.column_stack([obs[:, self._i_target], obs[:, self._i_prev]])
        fut = now @ self._w_now.T
        if has_prev.any():
            full = np.column_stack([now, mem.prev_preview]) @ self._w_full.T
            fut = np.where(has_prev[:, None], full, fut)
        r_fut = self.desired_displacement(fut)  # (n, H + 1): r_k .. r_{k+H}
        window = np.column_stack([past[:, ::-1], r_fut])  # r_{k-P} .. r_{k+H}
        u = self.fir.apply(window)
        new_past = np.column_stack([r_fut[:, :1], past[:, :-1]])  # newest first
        return u, _RefMemory(new_past, obs[:, self._i_prev].copy(), np.ones(n, bool))

    def shape(self, force_ff: np.ndarray, hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(shaped feedforward force, new history) with ``force_ff`` the newest sample."""
        hist = np.concatenate([force_ff[:, None], hist[:, :-1]], axis=1)
        return self.shaper.apply(hist), hist

    def voltage_for(self, force_n: np.ndarray, hysterons, v_prev: np.ndarray) -> np.ndarray:
        """Voltage [V] giving ``force_n`` from the present hysteron state, searched within
        1.5 increments of the last voltage (beyond that the action saturates anyway)."""
        c = self.config
        lo = np.maximum(v_prev - self._bracket_v, c.min_voltage_v)
        hi = np.minimum(v_prev + self._bracket_v, c.max_voltage_v)
        return self.hysteresis.inverse(force_n, hysterons, lo, hi)


@dataclass
class _RefMemory:
    past: np.ndarray  # (n, n_past) wanted displacements r_{k-1}, r_{k-2}, ... [m], newest first
    prev_preview: np.ndarray  # (n, n_preview) the previous observation's preview
    has_prev: np.ndarray  # (n,) bool: prev_preview belongs to this episode


def _interp_matrix(positions: list[int], horizon: int) -> np.ndarray:
    """Matrix ``W`` (horizon + 1, len(positions)): linear interpolation of samples known at
    ``positions`` onto ``0 .. horizon`` (the first occurrence of a repeated position wins;
    beyond the last known position the value is held)."""
    first: dict[int, int] = {}
    for i, q in enumerate(positions):
        first.setdefault(int(q), i)
    known = sorted(first)
    W = np.zeros((horizon + 1, len(positions)))
    for q in range(horizon + 1):
        if q >= known[-1]:
            W[q, first[known[-1]]] = 1.0
            continue
        j = int(np.searchsorted(known, q, side="right") - 1)
        a, b = known[j], known[j + 1]
        w = (q - a) / (b - a)
        W[q, first[a]] += 1 - w
        W[q, first[b]] += w
    return W


def _reset_rows(a: np.ndarray | None, rows: np.ndarray, value) -> np.ndarray | None:
    if a is None:
        return None
    a = a.copy()
    if rows.any():
        a[rows] = value
    return a


@dataclass
class _PIState:
    hysterons: np.ndarray | None  # the internal copy of the stack's HEM state
    integral: np.ndarray  # [m s]
    force_hist: np.ndarray  # [N] feedforward forces, newest first (the shaper's memory)
    ref: _RefMemory | None = None  # the preview inverse's memory


class InverseFeedforwardPI(_InverseFeedforward):
    """Inverse-hysteresis feedforward plus PI feedback on the displacement.

    Feedforward: the wanted displacements (inverse valve law of the targets) -> dynamic
    inverse (``feedforward="fir"``, default: the :class:`PreviewInverse` over the dense
    preview, regularisation ``fir_reg``; ``"advance"``: the target ``1 + advance_steps``
    ahead, optionally through an :class:`InputShaper`) -> inverse quasi-static hydraulics at
    the design ambient (207 kPa) -> inverse of the stack's HEM minor loop, tracked by an
    internal copy of the hysteron state driven by the applied voltage.  Feedback: ``e = x*(target_t) - x_measured``, ``x_fb = kp e +
    2 pi f_i kp int e dt``, added in the displacement domain *before* the static inversion
    (as the force ``F(x_ff + x_fb) - F(x_ff)``), so the loop gain is ``kp`` across the band
    whatever the local slope.  The integral holds while the command saturates (range or
    per-step increment) and while the target is fully open / shut (nothing to hold there).
    """

    name = "inverse_ff_pi"
    _PARAMS = ("advance_steps", "kp", "f_integral_hz", "margin_m", "shaper", "shaper_scale", "feedforward", "fir_reg",
               "fir_past")

    def __init__(self, config: EnvConfig, advance_steps: float = 5.0, kp: float = 0.2,
                 f_integral_hz: float = 3000.0, margin_m: float = 20e-6, shaper: str = "none",
                 shaper_scale: float = 1.0, feedforward: str = "fir", fir_reg: float = 1e-2, fir_past: int = 16,
                 design_ambient_pa: float = NOMINAL_AMBIENT_PA):
        super().__init__(config, advance_steps, margin_m, design_ambient_pa, shaper=shaper, shaper_scale=shaper_scale,
                         feedforward=feedforward, fir_reg=fir_reg, fir_past=fir_past)
        self.kp = float(kp)
        self.f_integral_hz = float(f_integral_hz)

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> "InverseFeedforwardPI":
        return cls(config, **{**_gains_for(cls.name, gains, cls._PARAMS), **kw})

    def _state(self, state, n: int, start: np.ndarray) -> _PIState:
        if not isinstance(state, _PIState) or state.integral.shape != (n,):
            return _PIState(self.hysteresis.initial(n), np.zeros(n), np.zeros((n, self.shaper.history)))
        h = _reset_rows(state.hysterons, start, None if state.hysterons is None else self.hysteresis.initial(1)[0])
        return _PIState(h, _reset_rows(state.integral, start, 0.0), _reset_rows(state.force_hist, start, 0.0), state.ref)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        c = self.config
        start = _episode_start_mask(episode_start, n)
        st = self._state(state, n, start)
        v_prev = self.applied_voltage(obs)
        _, hyst = self.hysteresis.force(v_prev, st.hysterons)  # the plant's stack saw v_prev
        target_now = self.target_at(obs, 0.0)
        e = self.desired_displacement(target_now) - self.measured_displacement(obs)
        x_ff, ref = self.reference(obs, st.ref, start)
        amb = self.design_ambient_pa
        f_ff = self.static.force_for(x_ff, amb)
        f_sh, hist = self.shape(f_ff, st.force_hist)
        kp = self.kp
        ki = 2 * np.pi * self.f_integral_hz * kp

        def force(integ):
            return f_sh + self.static.force_for(x_ff + kp * e + ki * integ, amb) - f_ff

        integ_try = st.integral + e * c.dt
        v_try = self.voltage_for(force(integ_try), hyst, v_prev)
        step_cap = min(c.max_voltage_step_v, c.slew_limit_v)
        hold = ((np.abs(v_try - v_prev) > step_cap) | (v_try >= c.max_voltage_v) | (v_try <= c.min_voltage_v)
                | (target_now <= 0.0) | (target_now >= 1.0))
        integ = np.where(hold, st.integral, integ_try)
        v = v_try
        if hold.any():
            i = np.flatnonzero(hold)
            v = v_try.copy()
            v[i] = self.voltage_for(force(integ)[i], None if hyst is None else hyst[i], v_prev[i])
        return self._to_action(v, obs, single), _PIState(hyst, integ, hist, ref)


@dataclass
class _DOBState:
    model: Any  # physics.core.CoreState of the internal nominal model, one row per env
    d_hat: np.ndarray  # [m] estimated output disturbance
    force_hist: np.ndarray  # [N] feedforward forces, newest first (the shaper's memory)
    ref: _RefMemory | None = None  # the preview inverse's memory
    integral: np.ndarray | None = None  # [m s] of the tracking error (f_integral_hz > 0)


class InverseFeedforwardDOB(_InverseFeedforward):
    """Inverse-hysteresis feedforward with a disturbance observer for the unknown ambient pressure.

    An internal copy of the calibrated model at the nominal ambient (207 kPa) -- the batched
    core :func:`piezohyd_gym.physics.core.advance`, its HEM hysterons included -- is driven
    by the applied voltages the observation reports.  The plant differs from it only by the
    ambient pressure, whose effect is a slowly varying offset of the displacement: the
    observer low-passes the residual ``x_measured - x_model`` (first order, corner
    ``f_observer_hz``) into ``d``.

    ``ambient_map=True`` (default): ``d`` is read as the ambient pressure that explains it
    at the present force (``P0_hat`` from the quasi-static map ``x(F; P0)``, grid 0-690 kPa
    widened by 80 kPa each side) and the feedforward inverts the static map *at P0_hat* --
    so one estimate serves every level of the band, where a constant offset is wrong by up
    to 20 um (a fifth of the band) between the band's ends at the extreme ambients.  Any
    part of ``d`` the grid cannot explain stays an output offset (integral action kept).
    ``ambient_map=False``: the classic output-disturbance observer, ``x_cmd = x_ff - d``
    inverted at the design ambient.  The feedforward force is input-shaped as in
    :class:`InverseFeedforwardPI`.  On top (unshaped, off by default): feedback on the
    tracking error ``e = x*(target_t) - x_measured``, ``kp e + 2 pi f_integral_hz int e dt``
    (the integral with :class:`InverseFeedforwardPI`'s anti-windup).  The observer sees
    only what the model cannot explain (the ambient); the tracking error also holds the
    feedforward's own dynamic error, which only feedback on it can correct.
    """

    name = "inverse_ff_dob"
    _PARAMS = ("advance_steps", "f_observer_hz", "kp", "f_integral_hz", "margin_m", "ambient_map", "shaper",
               "shaper_scale", "feedforward", "fir_reg", "fir_past")
    #: ambient grid of the map [Pa]: 0-690 kPa widened by 80 kPa each side, 30 kPa apart
    AMBIENT_GRID_PA = tuple(float(a) for a in np.arange(-80e3, 770e3 + 1, 30e3))

    def __init__(self, config: EnvConfig, advance_steps: float = 5.0, f_observer_hz: float = 200.0, kp: float = 0.0,
                 f_integral_hz: float = 0.0, margin_m: float = 20e-6, ambient_map: bool = True, shaper: str = "none", shaper_scale: float = 1.0,
                 feedforward: str = "fir", fir_reg: float = 1e-2, fir_past: int = 16,
                 design_ambient_pa: float = NOMINAL_AMBIENT_PA):
        from piezohyd_gym.physics.model import get_plant

        self.ambient_map = bool(ambient_map)
        grid = sorted(set(self.AMBIENT_GRID_PA) | {float(design_ambient_pa)}) if self.ambient_map else None
        super().__init__(config, advance_steps, margin_m, design_ambient_pa, ambients_pa=grid,
                         shaper=shaper, shaper_scale=shaper_scale, feedforward=feedforward, fir_reg=fir_reg,
                         fir_past=fir_past)
        self.f_observer_hz = float(f_observer_hz)
        self.kp = float(kp)
        self.f_integral_hz = float(f_integral_hz)
        self.plant = get_plant(config.params)
        self._alpha = 1.0 - np.exp(-2 * np.pi * self.f_observer_hz * config.dt)
        self._rest_cache: dict[int, Any] = {}

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> "InverseFeedforwardDOB":
        return cls(config, **{**_gains_for(cls.name, gains, cls._PARAMS), **kw})

    def _rest(self, n: int):
        """(operating point, rest state) of ``n`` internal models, cached per ``n``."""
        from piezohyd_gym.physics.core import initial_state

        if n not in self._rest_cache:
            op = self.plant.operating_point(self.design_ambient_pa, n=n)
            self._rest_cache = {n: (op, initial_state(self.plant, op))}
        return self._rest_cache[n]

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        from piezohyd_gym.physics.core import CoreState, advance
        from piezohyd_gym.physics.model import X2

        obs, single = self._obs(observation)
        n = obs.shape[0]
        c = self.config
        start = _episode_start_mask(episode_start, n)
        op, rest = self._rest(n)
        v_prev = self.applied_voltage(obs)
        if not isinstance(state, _DOBState) or state.d_hat.shape != (n,):
            st = _DOBState(rest, np.zeros(n), np.zeros((n, self.shaper.history)))
            model, start = rest, np.ones(n, bool)
        else:
            st = state
            model = advance(self.plant, op, st.model, v_prev, c.dt, c.substeps, c.method)
            if start.any():  # rows that start an episode: the model at rest, nothing estimated
                pick = start[:, None]
                model = CoreState(
                    x=np.where(pick, rest.x, model.x),
                    hysterons=None if model.hysterons is None else np.where(pick, rest.hysterons, model.hysterons),
                    voltage_v=np.where(start, 0.0, model.voltage_v),
                    force_n=np.where(start, 0.0, model.force_n),
                )
        x_model = model.x[:, X2] - op.x2_rest_m
        x_meas = self.measured_displacement(obs)
        resid = x_meas - x_model
        resid = np.where(np.isfinite(resid), resid, 0.0)
        d_hat = np.where(start, 0.0, st.d_hat + self._alpha * (resid - st.d_hat))
        x_ff, ref = self.reference(obs, st.ref, start)
        if self.ambient_map:
            F_now = model.force_n
            x_qs = self.static.displacement(F_now, self.design_ambient_pa) + d_hat  # the plant's quasi-static x at F_now
            amb = self.static.ambient_for(x_qs, F_now)
            offset = x_qs - self.static.displacement(F_now, amb)  # what the grid cannot explain
        else:
            amb, offset = self.design_ambient_pa, d_hat
        f_ff = self.static.force_for(x_ff - offset, amb)
        f_sh, hist = self.shape(f_ff, _reset_rows(st.force_hist, start, 0.0))
        integ = np.zeros(n) if st.integral is None else np.where(start, 0.0, st.integral)
        if not (self.kp or self.f_integral_hz):
            v = self.voltage_for(f_sh, model.hysterons, v_prev)
            return self._to_action(v, obs, single), _DOBState(model, d_hat, hist, ref, integ)
        target_now = self.target_at(obs, 0.0)
        e = self.desired_displacement(target_now) - x_meas
        ki = 2 * np.pi * self.f_integral_hz

        def force(ig):
            return f_sh + self.static.force_for(x_ff - offset + self.kp * e + ki * ig, amb) - f_ff

        integ_try = integ + e * c.dt
        v = self.voltage_for(force(integ_try), model.hysterons, v_prev)
        if ki:  # conditional integration, as in InverseFeedforwardPI
            step_cap = min(c.max_voltage_step_v, c.slew_limit_v)
            hold = ((np.abs(v - v_prev) > step_cap) | (v >= c.max_voltage_v) | (v <= c.min_voltage_v)
                    | (target_now <= 0.0) | (target_now >= 1.0))
            integ = np.where(hold, integ, integ_try)
            if hold.any():
                i = np.flatnonzero(hold)
                v = v.copy()
                v[i] = self.voltage_for(force(integ)[i], None if model.hysterons is None else model.hysterons[i], v_prev[i])
        return self._to_action(v, obs, single), _DOBState(model, d_hat, hist, ref, integ)

    def ambient_estimate(self, state: _DOBState) -> np.ndarray:
        """The ambient pressure [Pa] the observer's present estimate stands for (``ambient_map`` only)."""
        F_now = state.model.force_n
        x_qs = self.static.displacement(F_now, self.design_ambient_pa) + state.d_hat
        return self.static.ambient_for(x_qs, F_now)


# -------------------------------------------------------------------------- linear controllers
class LinearFeedforward(_ObservationReader):
    """Static-gain plus preview (time-advance) inverse of the linear model; no feedback.

    Arguments: ``config`` (the :class:`EnvConfig` of the env it drives), ``design``
    (default: :class:`FeedforwardDesign` at the half-open point, 207 kPa), ``margin_m``
    (how far past the valve's band edges a fully open / fully closed target is driven,
    default 20 um), ``advance`` (use the preview time advance, default True),
    ``advance_steps`` (the advance in steps; default ``None``: the design's group delay).
    """

    name = "feedforward"

    def __init__(self, config: EnvConfig, design: FeedforwardDesign | None = None, margin_m: float = 20e-6,
                 advance: bool = True, advance_steps: float | None = None):
        super().__init__(config, margin_m)
        self.design = design or FeedforwardDesign.from_params(config.params, config.seat_gap_m - config.jet_diameter_m / 8)
        self.advance = bool(advance)
        self.advance_steps = None if advance_steps is None else float(advance_steps)

    @classmethod
    def from_env_config(cls, config: EnvConfig, **kw) -> "LinearFeedforward":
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

    def __init__(self, config: EnvConfig, design: FeedforwardDesign | None = None, margin_m: float = 20e-6,
                 advance: bool = True, kp_loop: float = 0.2, f_integral_hz: float = 4000.0,
                 advance_steps: float | None = None):
        super().__init__(config, design, margin_m, advance, advance_steps)
        self.kp_loop = float(kp_loop)
        self.f_integral_hz = float(f_integral_hz)

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> "FeedforwardPI":
        """Built with the gains tuned over the randomized ambient (``feedforward_pi`` in
        ``configs/classical.toml``); the constructor's defaults are the older nominal-plant ones."""
        return cls(config, **{**_gains_for(cls.name, gains, cls._PARAMS), **kw})

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        integ = np.zeros(n) if state is None else np.array(state, dtype=np.float64).reshape(n)
        integ = np.where(_episode_start_mask(episode_start, n), 0.0, integ)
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
