"""The inverse-hysteresis controllers: :class:`InverseFeedforwardPI` (the field's standard:
invert the calibrated nonlinear quasi-static map, PI feedback) and
:class:`InverseFeedforwardDOB` (the same feedforward with a disturbance observer for the
unknown ambient pressure)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from piezohyd_gym.agents.controllers.base import (
    NOMINAL_AMBIENT_PA,
    ObservationReader,
    episode_start_mask,
    gains_for,
    working_point_m,
)
from piezohyd_gym.agents.controllers.design import InputShaper, PreviewInverse, dominant_mode
from piezohyd_gym.agents.controllers.models import HysteresisModel, StaticMap
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.physics.core import CoreState, advance, initial_state
from piezohyd_gym.physics.model import X2, get_plant

__all__ = ["InverseFeedforwardPI", "InverseFeedforwardDOB"]


# ------------------------------------------------------------------ inverse feedforward
class _InverseFeedforward(ObservationReader):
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

    def __init__(
        self,
        config: EnvConfig,
        advance_steps: float,
        margin_m: float,
        design_ambient_pa: float = NOMINAL_AMBIENT_PA,
        ambients_pa: Sequence[float] | None = None,
        shaper: str = "none",
        shaper_scale: float = 1.0,
        feedforward: str = "advance",
        fir_reg: float = 1e-2,
        fir_past: int = 16,
    ):
        super().__init__(config, margin_m)
        if feedforward not in ("advance", "fir"):
            raise ValueError(f"feedforward must be 'advance' or 'fir', got {feedforward!r}")
        self.feedforward = feedforward
        self.fir = (
            PreviewInverse.design(config, design_ambient_pa, n_past=int(fir_past), reg=float(fir_reg))
            if feedforward == "fir"
            else None
        )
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
        mode = dominant_mode(config.params, working_point_m(config, self.design_ambient_pa), self.design_ambient_pa)
        self.shaper = InputShaper.design(self.shaper_kind, *mode, config.dt, self.shaper_scale)
        self._bracket_v = 1.5 * config.max_voltage_step_v

    def reference(
        self, obs: np.ndarray, mem: _RefMemory | None, start: np.ndarray
    ) -> tuple[np.ndarray, _RefMemory | None]:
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
    _PARAMS = (
        "advance_steps",
        "kp",
        "f_integral_hz",
        "margin_m",
        "shaper",
        "shaper_scale",
        "feedforward",
        "fir_reg",
        "fir_past",
    )

    def __init__(
        self,
        config: EnvConfig,
        advance_steps: float = 5.0,
        kp: float = 0.2,
        f_integral_hz: float = 3000.0,
        margin_m: float = 20e-6,
        shaper: str = "none",
        shaper_scale: float = 1.0,
        feedforward: str = "fir",
        fir_reg: float = 1e-2,
        fir_past: int = 16,
        design_ambient_pa: float = NOMINAL_AMBIENT_PA,
    ):
        super().__init__(
            config,
            advance_steps,
            margin_m,
            design_ambient_pa,
            shaper=shaper,
            shaper_scale=shaper_scale,
            feedforward=feedforward,
            fir_reg=fir_reg,
            fir_past=fir_past,
        )
        self.kp = float(kp)
        self.f_integral_hz = float(f_integral_hz)

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> InverseFeedforwardPI:
        return cls(config, **{**gains_for(cls.name, gains, cls._PARAMS), **kw})

    def _state(self, state, n: int, start: np.ndarray) -> _PIState:
        if not isinstance(state, _PIState) or state.integral.shape != (n,):
            return _PIState(self.hysteresis.initial(n), np.zeros(n), np.zeros((n, self.shaper.history)))
        h = _reset_rows(state.hysterons, start, None if state.hysterons is None else self.hysteresis.initial(1)[0])
        return _PIState(
            h, _reset_rows(state.integral, start, 0.0), _reset_rows(state.force_hist, start, 0.0), state.ref
        )

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        c = self.config
        start = episode_start_mask(episode_start, n)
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
        hold = (
            (np.abs(v_try - v_prev) > step_cap)
            | (v_try >= c.max_voltage_v)
            | (v_try <= c.min_voltage_v)
            | (target_now <= 0.0)
            | (target_now >= 1.0)
        )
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
    _PARAMS = (
        "advance_steps",
        "f_observer_hz",
        "kp",
        "f_integral_hz",
        "margin_m",
        "ambient_map",
        "shaper",
        "shaper_scale",
        "feedforward",
        "fir_reg",
        "fir_past",
    )
    #: ambient grid of the map [Pa]: 0-690 kPa widened by 80 kPa each side, 30 kPa apart
    AMBIENT_GRID_PA = tuple(float(a) for a in np.arange(-80e3, 770e3 + 1, 30e3))

    def __init__(
        self,
        config: EnvConfig,
        advance_steps: float = 5.0,
        f_observer_hz: float = 200.0,
        kp: float = 0.0,
        f_integral_hz: float = 0.0,
        margin_m: float = 20e-6,
        ambient_map: bool = True,
        shaper: str = "none",
        shaper_scale: float = 1.0,
        feedforward: str = "fir",
        fir_reg: float = 1e-2,
        fir_past: int = 16,
        design_ambient_pa: float = NOMINAL_AMBIENT_PA,
    ):
        self.ambient_map = bool(ambient_map)
        grid = sorted(set(self.AMBIENT_GRID_PA) | {float(design_ambient_pa)}) if self.ambient_map else None
        super().__init__(
            config,
            advance_steps,
            margin_m,
            design_ambient_pa,
            ambients_pa=grid,
            shaper=shaper,
            shaper_scale=shaper_scale,
            feedforward=feedforward,
            fir_reg=fir_reg,
            fir_past=fir_past,
        )
        self.f_observer_hz = float(f_observer_hz)
        self.kp = float(kp)
        self.f_integral_hz = float(f_integral_hz)
        self.plant = get_plant(config.params)
        self._alpha = 1.0 - np.exp(-2 * np.pi * self.f_observer_hz * config.dt)
        self._rest_cache: dict[int, Any] = {}

    @classmethod
    def from_env_config(cls, config: EnvConfig, gains: Mapping[str, Any] | None = None, **kw) -> InverseFeedforwardDOB:
        return cls(config, **{**gains_for(cls.name, gains, cls._PARAMS), **kw})

    def _rest(self, n: int):
        """(operating point, rest state) of ``n`` internal models, cached per ``n``."""
        if n not in self._rest_cache:
            op = self.plant.operating_point(self.design_ambient_pa, n=n)
            self._rest_cache = {n: (op, initial_state(self.plant, op))}
        return self._rest_cache[n]

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = self._obs(observation)
        n = obs.shape[0]
        c = self.config
        start = episode_start_mask(episode_start, n)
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
            x_qs = (
                self.static.displacement(F_now, self.design_ambient_pa) + d_hat
            )  # the plant's quasi-static x at F_now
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
            hold = (
                (np.abs(v - v_prev) > step_cap)
                | (v >= c.max_voltage_v)
                | (v <= c.min_voltage_v)
                | (target_now <= 0.0)
                | (target_now >= 1.0)
            )
            integ = np.where(hold, integ, integ_try)
            if hold.any():
                i = np.flatnonzero(hold)
                v = v.copy()
                v[i] = self.voltage_for(
                    force(integ)[i], None if model.hysterons is None else model.hysterons[i], v_prev[i]
                )
        return self._to_action(v, obs, single), _DOBState(model, d_hat, hist, ref, integ)

    def ambient_estimate(self, state: _DOBState) -> np.ndarray:
        """The ambient pressure [Pa] the observer's present estimate stands for (``ambient_map`` only)."""
        F_now = state.model.force_n
        x_qs = self.static.displacement(F_now, self.design_ambient_pa) + state.d_hat
        return self.static.ambient_for(x_qs, F_now)
