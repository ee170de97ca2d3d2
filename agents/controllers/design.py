"""Design of the feedforward from the model: the linear design point, the dominant mode, the
small-signal step response, input shaping and the preview inverse (FIR).

Computed, not typed in, and cached per parameter set (``lru_cache``): the controllers of
:mod:`~piezohyd_gym.agents.controllers.linear` and :mod:`~piezohyd_gym.agents.controllers.inverse`
build on them.

**Linear design model** (:class:`FeedforwardDesign`): the calibrated parameter set with the
linear piezoelectric stack, linearised at the nominal ambient pressure (207 kPa, the
paper's typical microjet supply) about the operating point in the middle of the valve's
working band (displacement ``seat_gap - jet_diameter / 8``, i.e. half open): the
quasi-static voltage ``V0`` of that point, the local static gain ``K = dx/dV`` there, and
the low-frequency group delay ``T`` of the linearised voltage-to-displacement transfer
function (``G(s) ~ K (1 - T s)``, so ``G^-1(s) ~ (1 + T s)/K ~ e^{sT}/K``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from piezohyd_gym.agents.controllers.base import NOMINAL_AMBIENT_PA, ObservationReader, working_point_m
from piezohyd_gym.envs import targets as tg
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics.core import advance, initial_state
from piezohyd_gym.physics.model import P1, P2, V1, X1, X2, get_plant, rhs_jac
from piezohyd_gym.physics.params import ActuatorParams
from piezohyd_gym.physics.statics import quasi_static_peaks

__all__ = ["FeedforwardDesign", "dominant_mode", "InputShaper", "step_response", "PreviewInverse"]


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
    def from_params(
        cls, params: ActuatorParams, x0_m: float, ambient_pa: float = NOMINAL_AMBIENT_PA
    ) -> FeedforwardDesign:
        return _design(params.replace(stack={"model": "linear"}), float(x0_m), float(ambient_pa))


@lru_cache(maxsize=8)
def _design(lin: ActuatorParams, x0: float, ambient: float) -> FeedforwardDesign:
    volts = np.linspace(0.0, 1000.0, 401)
    disp = quasi_static_peaks(lin, lin.stack.force_per_volt * volts, ambient_pa=ambient)
    if not (disp[0] <= x0 <= disp[-1]):
        raise ValueError(
            f"operating displacement {x0:g} m is outside the quasi-static range "
            f"[{disp[0]:g}, {disp[-1]:g}] m of 0-1000 V"
        )
    v0 = float(np.interp(x0, disp, volts))
    dv = 2.0
    gain = float((np.interp(v0 + dv, volts, disp) - np.interp(v0 - dv, volts, disp)) / (2 * dv))
    # linearise the ODE at the quasi-static equilibrium of v0
    plant = get_plant(lin)
    op = plant.operating_point(ambient, n=1)
    x2 = op.x2_rest_m[0] + x0

    p = ambient + float(dia.pressure(np.array(x2), lin.diaphragm))
    F = lin.stack.force_per_volt * v0
    x = _static_state(
        plant, op, (F - (p - op.rest_pa[0]) * lin.stack.piston_area_m2) / lin.stack.stiffness_n_per_m, p, x2
    )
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
    forces = np.linspace(0.0, 30e3, 1501)
    disp = quasi_static_peaks(params, forces, ambient_pa=ambient)
    F = float(np.interp(x0, disp, forces))
    plant = get_plant(params)
    op = plant.operating_point(ambient, n=1)
    x2 = op.x2_rest_m[0] + x0
    p = ambient + float(dia.pressure(np.array(x2), params.diaphragm))
    x = _static_state(
        plant, op, (F - (p - op.rest_pa[0]) * params.stack.piston_area_m2) / params.stack.stiffness_n_per_m, p, x2
    )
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
    def design(cls, kind: str, freq_hz: float, zeta: float, dt: float, period_scale: float = 1.0) -> InputShaper:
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


# ----------------------------------------------------------------- preview inverse (FIR)
def step_response(
    params: ActuatorParams, x0_m: float, ambient_pa: float, dt: float, substeps: int, method: str, n_steps: int = 200
) -> np.ndarray:
    """Normalised small-signal step response of the displacement to the stack force at the
    quasi-static equilibrium of ``x0_m`` (simulated with the batched core, linear stack).

    ``s[m]``: the response ``m`` samples after the sample at which the force steps (the
    env's convention: the voltage commanded at step ``k`` is reached at sample ``k + 1``,
    where the displacement is observed), divided by its final value (unit static gain).
    """
    return _step_response(params, float(x0_m), float(ambient_pa), float(dt), int(substeps), str(method), int(n_steps))


@lru_cache(maxsize=8)
def _step_response(params, x0, ambient, dt, substeps, method, n_steps) -> np.ndarray:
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
    def design(
        cls,
        config: EnvConfig,
        ambient_pa: float = NOMINAL_AMBIENT_PA,
        n_past: int = 16,
        reg: float = 1e-2,
        n_trains: int = 24,
        seed: int = 0,
    ) -> PreviewInverse:
        return _preview_inverse(config, float(ambient_pa), int(n_past), float(reg), int(n_trains), int(seed))

    @property
    def n_past(self) -> int:
        return -min(self.taps)

    def apply(self, window: np.ndarray) -> np.ndarray:
        """``u`` from ``window`` (N, n_past + horizon + 1): ``r_{k-n_past} .. r_{k+horizon}``."""
        return window @ np.asarray(self.coef)


@lru_cache(maxsize=16)
def _preview_inverse(
    config: EnvConfig, ambient: float, n_past: int, reg: float, n_trains: int, seed: int
) -> PreviewInverse:
    x0 = working_point_m(config, ambient)
    s = step_response(config.params, x0, ambient, config.dt, config.substeps, config.method)
    g = np.diff(np.r_[0.0, s])  # x_{k+1} = sum_m g_m u_{k-m}
    H = config.preview_horizon
    taps = np.arange(-n_past, H + 1)
    reader = ObservationReader(config)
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
