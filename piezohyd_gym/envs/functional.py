"""The batched environment logic shared by the scalar and the vector environment.

Everything the environments compute lives here, batched over ``N`` actuators; the
scalar :class:`~piezohyd_gym.envs.piezo_env.PiezoHydraulicEnv` is this with ``N = 1``
and the vector :class:`~piezohyd_gym.envs.vector_env.PiezoHydraulicVectorEnv` is this with
``N = num_envs``, so the two cannot drift apart.

* :class:`EnvConfig` -- the frozen, validated configuration (every keyword argument of
  the environments except ``render_mode``); :meth:`EnvConfig.from_kwargs` refuses an
  unknown keyword by name (``TypeError``), a bad value raises ``ValueError``.
* pure functions over batches: :func:`validate_actions`, :func:`action_to_voltage`,
  :func:`tracking_reward`, :func:`check_limits`, :func:`build_observation`;
* :class:`PiezoBatch` -- the mutable episode state of ``N`` actuators (core state,
  operating points, targets, voltage history, step counters) with ``reset`` (of any
  subset, each row drawing from its own generator) and ``step``.  The physics is always
  :func:`piezohyd_gym.physics.core.advance`, one call for all rows.

Time convention: the target sequence of an episode is sampled at ``t_k = k dt``; sample
``k`` is the target at step ``k`` (sample 0 at reset).  ``step`` applies the action at
``t_k`` and advances to ``t_{k+1}``; the reward compares the opening at ``t_{k+1}`` with
target sample ``k + 1``, which the previous observation showed as its first preview
sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..checks import require_finite
from ..physics import diaphragm as dia
from ..physics.core import CoreState, advance, initial_state
from ..physics.choices import KINEMATICS, METHOD
from ..physics.model import P1, P2, X2, get_plant
from ..physics.params import ActuatorParams, load_params
from . import targets as tg
from .valve import DEFAULT_JET_DIAMETER_M, DEFAULT_SEAT_GAP_M, valve_opening

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_SUBSTEPS",
    "DEFAULT_MAX_EPISODE_STEPS",
    "DEFAULT_METHOD",
    "DISPLACEMENT_SCALE_M",
    "PRESSURE_SCALE_PA",
    "AMBIENT_SCALE_PA",
    "PHYSICAL_OBS_BOUND",
    "VIOLATIONS",
    "INFO_KEYS",
    "EnvConfig",
    "observation_names",
    "observation_bounds",
    "validate_actions",
    "action_to_voltage",
    "tracking_reward",
    "check_limits",
    "stretch_limit_displacement",
    "build_observation",
    "PiezoBatch",
]

DEFAULT_DT = 2e-5  # [s] control step (50 kHz)
DEFAULT_SUBSTEPS = 2  # integrator steps per control step
DEFAULT_MAX_EPISODE_STEPS = 1000  # steps (20 ms at the default dt)
DEFAULT_METHOD = "trbdf2"  # integrator (L-stable, 0.5 % rel. RMS error at this step: results/accuracy.md)

DISPLACEMENT_SCALE_M = 1e-3  # [m] observation scale of the diaphragm displacement
PRESSURE_SCALE_PA = 1e6  # [Pa] observation scale of the chamber pressures (from rest)
AMBIENT_SCALE_PA = 690e3  # [Pa] observation scale of the ambient pressure
PHYSICAL_OBS_BOUND = 10.0  # bound of the scaled physical observation entries

#: names of the physical-limit violations, in the order they are checked
VIOLATIONS = ("over_stretch", "cavitation", "over_pressure", "non_finite")

#: keys of the ``info`` dict of ``reset`` and ``step`` (the same in both)
INFO_KEYS = (
    "tracking_error",
    "voltage",
    "opening",
    "target",
    "displacement",
    "ambient_pressure",
    "action_clipped",
    "voltage_clipped",
    "slew_limited",
    "obs_clipped",
    "violations",
)
_FLOAT_INFO = ("tracking_error", "voltage", "opening", "target", "displacement", "ambient_pressure")
_BOOL_INFO = ("action_clipped", "voltage_clipped", "slew_limited", "obs_clipped")

_RESET_OPTIONS = ("ambient_pressure", "target")


# ----------------------------------------------------------------------------- config
def _num(name: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if positive and not v > 0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    if nonneg and not v >= 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return v


def _int(name: str, v: Any, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v!r}")
    return int(v)


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the piezohydraulic environments (all SI units).

    Every field is a keyword argument of ``gymnasium.make("PiezoHydraulic-v0", ...)``
    and ``gymnasium.make_vec(...)``; see :class:`~piezohyd_gym.envs.piezo_env.PiezoHydraulicEnv`
    for their meaning.  ``params`` may be given as ``None`` (the calibrated set), a name,
    a TOML path or an :class:`ActuatorParams`; it is stored resolved.
    """

    params: ActuatorParams | str | Path | None = None
    dt: float = DEFAULT_DT
    substeps: int = DEFAULT_SUBSTEPS
    method: str = DEFAULT_METHOD
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    # action -> voltage
    max_voltage_step_v: float = 100.0
    min_voltage_v: float = 0.0
    max_voltage_v: float = 1000.0
    supply_current_a: float = 7.0
    stack_capacitance_f: float = 1.0e-6
    # reward
    effort_weight: float = 0.01
    # ambient
    ambient_pressure: float | Callable[[np.random.Generator], float] | None = None
    ambient_range: tuple[float, float] = (0.0, 690e3)
    observe_ambient: bool = False
    # observation
    n_past_voltages: int = 4
    n_preview: int = 8
    preview_stride: int = 2
    # valve
    jet_diameter_m: float = DEFAULT_JET_DIAMETER_M
    seat_gap_m: float = DEFAULT_SEAT_GAP_M
    # targets
    target_frequency_range: tuple[float, float] = (100.0, 1000.0)
    target_duty_range: tuple[float, float] = (0.2, 0.8)
    target_low_range: tuple[float, float] = (0.0, 0.4)
    target_high_range: tuple[float, float] = (0.6, 1.0)
    target_edge_range: tuple[float, float] = (0.02, 0.2)
    # termination
    max_stretch: float = 3.0
    min_abs_pressure_pa: float = 20e3
    max_pressure_pa: float = 5e6

    def __post_init__(self) -> None:
        s = object.__setattr__
        try:
            params = load_params(self.params)
        except TypeError:
            raise ValueError(
                f"params must be None, a parameter-set name, a .toml path or an ActuatorParams, "
                f"got {self.params!r}"
            ) from None
        s(self, "params", params)
        s(self, "dt", _num("dt", self.dt, positive=True))
        s(self, "substeps", _int("substeps", self.substeps, 1))
        METHOD.check(self.method)
        s(self, "max_episode_steps", _int("max_episode_steps", self.max_episode_steps, 1))
        s(self, "max_voltage_step_v", _num("max_voltage_step_v", self.max_voltage_step_v, positive=True))
        s(self, "min_voltage_v", _num("min_voltage_v", self.min_voltage_v))
        s(self, "max_voltage_v", _num("max_voltage_v", self.max_voltage_v))
        if not self.min_voltage_v <= 0.0 < self.max_voltage_v:
            raise ValueError(
                "the voltage range must contain the rest voltage 0 V: need min_voltage_v <= 0 < "
                f"max_voltage_v, got [{self.min_voltage_v!r}, {self.max_voltage_v!r}]"
            )
        s(self, "supply_current_a", _num("supply_current_a", self.supply_current_a, positive=True))
        s(self, "stack_capacitance_f", _num("stack_capacitance_f", self.stack_capacitance_f, positive=True))
        s(self, "effort_weight", _num("effort_weight", self.effort_weight, nonneg=True))
        p_vac = -params.fluid.atmospheric_pressure_pa  # model datum of vacuum
        amb = self.ambient_pressure
        if amb is not None and not callable(amb):
            amb = _num("ambient_pressure", amb)
            if amb < p_vac:
                raise ValueError(f"ambient_pressure must be >= {p_vac} Pa (vacuum), got {amb!r}")
            s(self, "ambient_pressure", amb)
        try:
            lo, hi = (float(v) for v in self.ambient_range)
        except (TypeError, ValueError):
            raise ValueError(f"ambient_range must be a pair (low, high), got {self.ambient_range!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and p_vac <= lo <= hi):
            raise ValueError(
                f"ambient_range must be finite with {p_vac} <= low <= high, got {self.ambient_range!r}"
            )
        s(self, "ambient_range", (lo, hi))
        if not isinstance(self.observe_ambient, (bool, np.bool_)):
            raise ValueError(f"observe_ambient must be a bool, got {self.observe_ambient!r}")
        s(self, "observe_ambient", bool(self.observe_ambient))
        s(self, "n_past_voltages", _int("n_past_voltages", self.n_past_voltages, 1))
        s(self, "n_preview", _int("n_preview", self.n_preview, 0))
        s(self, "preview_stride", _int("preview_stride", self.preview_stride, 1))
        s(self, "jet_diameter_m", _num("jet_diameter_m", self.jet_diameter_m, positive=True))
        s(self, "seat_gap_m", _num("seat_gap_m", self.seat_gap_m, positive=True))
        tc = self.target_config  # validates the ranges
        for name in ("frequency_range_hz", "duty_range", "low_range", "high_range", "edge_range"):
            key = "target_" + name.removesuffix("_hz")
            s(self, key, getattr(tc, name))
        if self.target_frequency_range[1] > 0.5 / self.dt:
            raise ValueError(
                f"target_frequency_range {self.target_frequency_range!r} exceeds the Nyquist "
                f"frequency {0.5 / self.dt:.6g} Hz of dt = {self.dt!r} s"
            )
        s(self, "max_stretch", _num("max_stretch", self.max_stretch))
        if not self.max_stretch > 1.0:
            raise ValueError(f"max_stretch must be > 1, got {self.max_stretch!r}")
        s(self, "min_abs_pressure_pa", _num("min_abs_pressure_pa", self.min_abs_pressure_pa, nonneg=True))
        s(self, "max_pressure_pa", _num("max_pressure_pa", self.max_pressure_pa, positive=True))

    # ---------------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any], owner: str = "PiezoHydraulic-v0") -> "EnvConfig":
        """Build from keyword arguments; an unknown keyword raises ``TypeError`` naming it."""
        known = cls.field_names()
        unknown = [k for k in kwargs if k not in known]
        if unknown:
            names = ", ".join(repr(k) for k in unknown)
            plural = "s" if len(unknown) > 1 else ""
            raise TypeError(
                f"{owner} got unknown keyword argument{plural} {names}; valid keyword arguments "
                f"are: render_mode, {', '.join(known)}"
            )
        return cls(**kwargs)

    @property
    def target_config(self) -> tg.TargetConfig:
        return tg.TargetConfig(
            frequency_range_hz=self.target_frequency_range,
            duty_range=self.target_duty_range,
            low_range=self.target_low_range,
            high_range=self.target_high_range,
            edge_range=self.target_edge_range,
        )

    @property
    def slew_limit_v(self) -> float:
        """Largest voltage change per step [V]: ``supply_current_a * dt / stack_capacitance_f``."""
        return self.supply_current_a * self.dt / self.stack_capacitance_f

    @property
    def voltage_scale_v(self) -> float:
        """Observation scale of the voltages [V] (``max_voltage_v`` unless |min| is larger)."""
        return max(abs(self.min_voltage_v), abs(self.max_voltage_v))

    @property
    def preview_horizon(self) -> int:
        """Steps ahead of the last preview sample (0 without preview)."""
        return 0 if self.n_preview == 0 else 1 + self.preview_stride * (self.n_preview - 1)

    @property
    def n_target_samples(self) -> int:
        """Length of an episode's target sequence: every step plus the preview horizon."""
        return self.max_episode_steps + 1 + max(self.preview_horizon, 1)


def observation_names(cfg: EnvConfig) -> list[str]:
    """Names of the observation entries, in order."""
    n = cfg.n_past_voltages
    names = ["displacement", "opening", "pressure1", "pressure2"]
    names += [f"voltage[t-{n - 1 - j}]" if j < n - 1 else "voltage[t]" for j in range(n)]
    names += ["target"]
    names += [f"preview[t+{1 + cfg.preview_stride * j}]" for j in range(cfg.n_preview)]
    if cfg.observe_ambient:
        names += ["ambient_pressure"]
    return names


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 bounds of the observation vector."""
    b = PHYSICAL_OBS_BOUND
    vs = cfg.voltage_scale_v
    low = [-b, 0.0, -b, -b] + [cfg.min_voltage_v / vs] * cfg.n_past_voltages + [0.0] * (1 + cfg.n_preview)
    high = [b, 1.0, b, b] + [cfg.max_voltage_v / vs] * cfg.n_past_voltages + [1.0] * (1 + cfg.n_preview)
    if cfg.observe_ambient:
        low.append(-b)
        high.append(b)
    return np.asarray(low, np.float32), np.asarray(high, np.float32)


# ------------------------------------------------------------------------ pure pieces
def validate_actions(actions: Any, n: int) -> np.ndarray:
    """Actions as a float64 array (n,); accepts shape (n, 1) or (n,) (and () for n = 1).

    Raises ``ValueError`` for a wrong shape, a non-numeric dtype, NaN or infinity.
    """
    try:
        a = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numeric, got {actions!r}") from None
    if a.shape == (n, 1):
        a = a[:, 0]
    elif a.shape == (n,) or (n == 1 and a.shape in ((), (1, 1))):
        a = a.reshape(n)
    else:
        expect = "(1,)" if n == 1 else f"({n}, 1)"
        raise ValueError(f"action must have shape {expect}, got shape {a.shape}")
    require_finite(a, "action")
    return a


def action_to_voltage(
    cfg: EnvConfig, v_prev: np.ndarray, action: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Map actions (n,) to the applied voltages.

    ``a -> clip(a, -1, 1)`` (flag ``action_clipped``) ``-> dV = a max_voltage_step_v ->``
    ``clip(dV, -slew, slew)`` with ``slew = supply_current_a dt / stack_capacitance_f``
    (flag ``slew_limited``) ``-> V = clip(V_prev + dV, min_voltage_v, max_voltage_v)``
    (flag ``voltage_clipped``).  Returns ``(V, V - V_prev, action_clipped,
    voltage_clipped, slew_limited)``.
    """
    # np.minimum/np.maximum: same result as np.clip, less call overhead on small arrays
    a = np.minimum(np.maximum(action, -1.0), 1.0)
    action_clipped = a != action
    dv_cmd = a * cfg.max_voltage_step_v
    slew = cfg.slew_limit_v
    dv = np.minimum(np.maximum(dv_cmd, -slew), slew)
    slew_limited = dv != dv_cmd
    v_want = v_prev + dv
    v = np.minimum(np.maximum(v_want, cfg.min_voltage_v), cfg.max_voltage_v)
    voltage_clipped = v != v_want
    return v, v - v_prev, action_clipped, voltage_clipped, slew_limited


def tracking_reward(
    cfg: EnvConfig, opening: np.ndarray, target: np.ndarray, dv_applied: np.ndarray
) -> np.ndarray:
    """``r = -(opening - target)^2 - effort_weight (dV_applied / max_voltage_step_v)^2``.

    In ``[-(1 + effort_weight), 0]``; a row whose opening is not finite (non-finite
    state) gets the lower bound.
    """
    err = opening - target
    eff = dv_applied / cfg.max_voltage_step_v
    r = -(err * err) - cfg.effort_weight * (eff * eff)
    lo = -(1.0 + cfg.effort_weight)
    return np.where(r >= lo, np.minimum(r, 0.0), lo)  # NaN compares False: the lower bound


def stretch_limit_displacement(max_stretch: float, diaphragm) -> float:
    """Displacement [m] from the unstretched membrane at which the stretch reaches ``max_stretch``.

    The stretch grows monotonically with the displacement (with ``|x2|`` for the
    clamped-cavity kinematics), so the over-stretch check is a comparison with this value
    (found once by bisection) instead of evaluating the kinematics every step.
    """
    lo, hi = 0.0, diaphragm.radius_m
    while float(dia.stretch(np.array(hi), diaphragm)) < max_stretch:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(dia.stretch(np.array(mid), diaphragm)) < max_stretch:
            lo = mid
        else:
            hi = mid
    return hi


def check_limits(cfg: EnvConfig, plant, x: np.ndarray, x2_limit_m: float | None = None) -> dict[str, np.ndarray]:
    """Physical-limit violations of states ``x`` (n, 6), one bool array (n,) per name.

    * ``over_stretch``  -- membrane stretch > ``max_stretch`` (``x2_limit_m``: the
      displacement of that stretch, from :func:`stretch_limit_displacement`; computed if
      not given);
    * ``cavitation``    -- absolute pressure (``P + atmospheric_pressure_pa``) of either
      chamber < ``min_abs_pressure_pa``;
    * ``over_pressure`` -- model pressure of either chamber > ``max_pressure_pa``;
    * ``non_finite``    -- any state entry NaN or infinite.
    """
    pr = plant.params
    if x2_limit_m is None:
        x2_limit_m = stretch_limit_displacement(cfg.max_stretch, pr.diaphragm)
    x2 = x[:, X2]
    p1, p2 = x[:, P1], x[:, P2]
    kin = pr.diaphragm.kinematics
    if kin == "clamped_cavity":
        reach = np.abs(x2)  # the cavity law is even in x2
    elif kin == "free_sphere":
        reach = x2
    else:
        raise KINEMATICS.error(kin)
    with np.errstate(invalid="ignore"):
        p_lo = np.minimum(p1, p2)
        p_hi = np.maximum(p1, p2)
        return {
            "over_stretch": reach > x2_limit_m,
            "cavitation": p_lo + pr.fluid.atmospheric_pressure_pa < cfg.min_abs_pressure_pa,
            "over_pressure": p_hi > cfg.max_pressure_pa,
            "non_finite": ~np.isfinite(x).all(axis=1),
        }


def build_observation(
    cfg: EnvConfig,
    displacement: np.ndarray,
    opening: np.ndarray,
    p1_rel: np.ndarray,
    p2_rel: np.ndarray,
    vhist: np.ndarray,
    target_now: np.ndarray,
    preview: np.ndarray,
    ambient: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """Assemble the observations into ``out`` (n, d) float32; return the clipping flags (n,).

    Layout and scales (see :func:`observation_names`): displacement / 1e-3 m, opening,
    (P1 - P_rest) / 1e6 Pa, (P2 - P_rest) / 1e6 Pa, the last ``n_past_voltages`` applied
    voltages / ``voltage_scale_v`` (oldest first), the current target, ``n_preview``
    target samples at steps ``t + 1 + preview_stride j``, then ambient / 690e3 Pa if
    ``observe_ambient``.  Values outside ``[low, high]`` are clipped, NaN becomes 0
    (both flagged).
    """
    nv = cfg.n_past_voltages
    out[:, 0] = displacement * (1.0 / DISPLACEMENT_SCALE_M)
    out[:, 1] = opening
    out[:, 2] = p1_rel * (1.0 / PRESSURE_SCALE_PA)
    out[:, 3] = p2_rel * (1.0 / PRESSURE_SCALE_PA)
    out[:, 4 : 4 + nv] = vhist * (1.0 / cfg.voltage_scale_v)
    out[:, 4 + nv] = target_now
    j = 5 + nv
    out[:, j : j + cfg.n_preview] = preview
    if cfg.observe_ambient:
        out[:, j + cfg.n_preview] = ambient * (1.0 / AMBIENT_SCALE_PA)
    inside = (out >= low) & (out <= high)  # False for NaN too
    if inside.all():  # the common case: one pass, no clipping
        return np.zeros(out.shape[0], bool)
    bad = ~np.isfinite(out)
    out[bad] = 0.0
    clipped = ~inside.all(axis=1)
    np.clip(out, low, high, out=out)
    return clipped


# ------------------------------------------------------------------------ batch state
class PiezoBatch:
    """Episode state and dynamics of ``n`` actuators (the shared core of both envs).

    Not itself a Gymnasium object: the shells own the random generators (one per row)
    and pass them in.  Observations are written into one reused buffer ``obs``; callers
    copy what they hand out.

    ``history > 0`` keeps the last ``history`` samples of opening, target and voltage
    per row (for rendering).
    """

    def __init__(self, cfg: EnvConfig, n: int, history: int = 0):
        if n < 1:
            raise ValueError(f"the number of actuators must be >= 1, got {n}")
        self.cfg = cfg
        self.n = n
        self.plant = get_plant(cfg.params)
        self.x2_limit_m = stretch_limit_displacement(cfg.max_stretch, cfg.params.diaphragm)
        self.low, self.high = observation_bounds(cfg)
        self.obs = np.zeros((n, self.low.size), np.float32)
        self._rows = np.arange(n)
        self._preview_offsets = 1 + cfg.preview_stride * np.arange(cfg.n_preview)
        # flat indices into self.targets (n, T): row starts, and the preview offsets
        self._row_start = self._rows * cfg.n_target_samples
        self._preview_flat = self._row_start[:, None] + self._preview_offsets
        self.targets = np.zeros((n, cfg.n_target_samples))
        self.trains: list[tg.PulseTrain | None] = [None] * n
        self.steps = np.zeros(n, np.int64)
        self.vhist = np.zeros((n, cfg.n_past_voltages))
        self.ambient = np.zeros(n)
        self.op = self.plant.operating_point(self.ambient, n=n)
        self.core = initial_state(self.plant, self.op)
        self.started = np.zeros(n, bool)  # reset at least once
        self.ended = np.zeros(n, bool)  # terminated or truncated, not reset since
        self.history = int(history)
        if self.history:
            self.hist_opening = np.full((n, self.history), np.nan)
            self.hist_target = np.full((n, self.history), np.nan)
            self.hist_voltage = np.full((n, self.history), np.nan)

    # ---------------------------------------------------------------------- helpers
    def _draw_ambient(self, rng: np.random.Generator) -> float:
        amb = self.cfg.ambient_pressure
        if amb is None:
            return float(rng.uniform(*self.cfg.ambient_range))
        if callable(amb):
            v = amb(rng)
            try:
                return _num("ambient_pressure (drawn by the callable)", v)
            except ValueError as exc:
                raise ValueError(str(exc)) from None
        return float(amb)

    def _option_rows(self, value: Any, name: str, idx: np.ndarray) -> list[Any]:
        """Per-row values of a reset option: a scalar/1-D value for all, or one per row."""
        if name == "ambient_pressure":
            try:
                a = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                a = None
            if a is None or a.ndim > 1 or (a.ndim == 1 and a.shape[0] != self.n):
                raise ValueError(
                    "options['ambient_pressure'] must be a number"
                    + (f" or an array of shape ({self.n},)" if self.n > 1 else "")
                    + f", got {value!r}"
                )
            a = np.broadcast_to(a, (self.n,))
            out = []
            for i in idx:
                v = _num("options['ambient_pressure']", float(a[i]))
                p_vac = -self.cfg.params.fluid.atmospheric_pressure_pa
                if v < p_vac:
                    raise ValueError(f"options['ambient_pressure'] must be >= {p_vac} Pa (vacuum), got {v!r}")
                out.append(v)
            return out
        # target
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None:
            raise ValueError(f"options['target'] must be an array of openings, got {value!r}")
        if arr.ndim == 2 and self.n > 1:
            if arr.shape[0] != self.n:
                raise ValueError(
                    f"options['target'] of shape {arr.shape} must have one row per env ({self.n})"
                )
            return [tg.prepare_user_target(arr[i], self.cfg.n_target_samples) for i in idx]
        try:
            t = tg.prepare_user_target(arr, self.cfg.n_target_samples)
        except ValueError as exc:
            raise ValueError(f"options['target']: {exc}") from None
        return [t] * len(idx)

    # ------------------------------------------------------------------------ reset
    def reset(
        self,
        rngs: Sequence[np.random.Generator],
        mask: np.ndarray | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start new episodes in the rows ``mask`` (all if ``None``).

        Row ``i`` draws from ``rngs[i]``: first the ambient pressure (unless fixed by the
        config or ``options["ambient_pressure"]``), then the pulse train (unless
        ``options["target"]`` is given).  Returns the observation buffer and the info
        arrays of all rows (meaningful for the reset rows).
        """
        cfg = self.cfg
        options = dict(options or {})
        for k in options:
            if k not in _RESET_OPTIONS:
                raise ValueError(f"unknown reset option {k!r}; valid options are {_RESET_OPTIONS}")
        mask = np.ones(self.n, bool) if mask is None else np.asarray(mask, bool)
        idx = np.flatnonzero(mask)
        amb_opt = (
            self._option_rows(options["ambient_pressure"], "ambient_pressure", idx)
            if options.get("ambient_pressure") is not None
            else None
        )
        tgt_opt = (
            self._option_rows(options["target"], "target", idx)
            if options.get("target") is not None
            else None
        )
        ambient = self.ambient.copy()
        new_targets = []
        for j, i in enumerate(idx):
            rng = rngs[i]
            ambient[i] = amb_opt[j] if amb_opt is not None else self._draw_ambient(rng)
            if tgt_opt is not None:
                new_targets.append((tgt_opt[j], None))
            else:
                new_targets.append(tg.generate_targets(rng, cfg.n_target_samples, cfg.dt, cfg.target_config))
        op = self.plant.operating_point(ambient, n=self.n)  # may raise for an impossible P0
        rest = initial_state(self.plant, op)
        x = self.core.x.copy()
        x[idx] = rest.x[idx]
        hyst = self.core.hysterons
        if hyst is not None:
            hyst = hyst.copy()
            hyst[idx] = rest.hysterons[idx]
        volt = self.core.voltage_v.copy()
        volt[idx] = 0.0
        force = self.core.force_n.copy()
        force[idx] = 0.0
        self.core = CoreState(x=x, hysterons=hyst, voltage_v=volt, force_n=force)
        self.op = op
        self.ambient = ambient
        for j, i in enumerate(idx):
            self.targets[i] = new_targets[j][0]
            self.trains[i] = new_targets[j][1]
        self.steps[idx] = 0
        self.vhist[idx] = 0.0
        self.started[idx] = True
        self.ended[idx] = False
        if self.history:
            for h in (self.hist_opening, self.hist_target, self.hist_voltage):
                h[idx] = np.nan
        zeros = np.zeros(self.n, bool)
        info = self._observe(np.zeros(self.n), zeros, zeros, zeros, {})
        return self.obs, info

    # ------------------------------------------------------------------------- step
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply actions (n, 1) to all rows: ``(obs, reward, terminated, truncated, info)``."""
        if not self.started.all():
            raise RuntimeError("reset() must be called before step()")
        if self.ended.any():
            raise RuntimeError(
                "step() called after the episode ended (terminated or truncated); call reset() first"
            )
        cfg = self.cfg
        a = validate_actions(actions, self.n)
        v_new, dv, a_clip, v_clip, slew = action_to_voltage(cfg, self.core.voltage_v, a)
        self.core = advance(self.plant, self.op, self.core, v_new, cfg.dt, cfg.substeps, cfg.method)
        self.steps += 1
        vh = self.vhist
        vh[:, :-1] = vh[:, 1:]
        vh[:, -1] = v_new
        flags = check_limits(cfg, self.plant, self.core.x, self.x2_limit_m)
        info = self._observe(dv, a_clip, v_clip, slew, flags)
        terminated = np.zeros(self.n, bool)
        for f in flags.values():
            terminated |= f
        truncated = (self.steps >= cfg.max_episode_steps) & ~terminated
        reward = tracking_reward(cfg, info["opening"], info["target"], dv)
        self.ended = terminated | truncated
        if self.history:
            for h, v in ((self.hist_opening, info["opening"]), (self.hist_target, info["target"]), (self.hist_voltage, v_new)):
                h[:, :-1] = h[:, 1:]
                h[:, -1] = v
        return self.obs, reward, terminated, truncated, info

    # -------------------------------------------------------------------- observe
    def _observe(self, dv, a_clip, v_clip, slew, flags: dict[str, np.ndarray]) -> dict[str, Any]:
        cfg = self.cfg
        x = self.core.x
        disp = x[:, X2] - self.op.x2_rest_m
        opening = valve_opening(disp, cfg.jet_diameter_m, cfg.seat_gap_m)
        steps = self.steps
        flat = self.targets.reshape(-1)  # a view: targets is C-contiguous (n, T)
        target_now = flat[self._row_start + steps]
        preview = flat[self._preview_flat + steps[:, None]]
        obs_clipped = build_observation(
            cfg,
            disp,
            opening,
            x[:, P1] - self.op.rest_pa,
            x[:, P2] - self.op.rest_pa,
            self.vhist,
            target_now,
            preview,
            self.ambient,
            self.low,
            self.high,
            self.obs,
        )
        violations = np.empty(self.n, dtype=object)
        violations.fill(())  # one shared immutable empty tuple: no per-row Python work
        if flags:
            any_flag = np.logical_or.reduce([flags[name] for name in VIOLATIONS])
            for i in np.flatnonzero(any_flag):
                violations[i] = tuple(name for name in VIOLATIONS if flags[name][i])
        return {
            "tracking_error": opening - target_now,
            "voltage": self.core.voltage_v.copy(),
            "opening": opening,
            "target": target_now,
            "displacement": disp,
            "ambient_pressure": self.ambient.copy(),
            "action_clipped": np.asarray(a_clip, bool),
            "voltage_clipped": np.asarray(v_clip, bool),
            "slew_limited": np.asarray(slew, bool),
            "obs_clipped": obs_clipped,
            "violations": violations,
        }

    # --------------------------------------------------------------------- render
    def snapshot(self, i: int) -> dict[str, Any]:
        """State of row ``i`` for the renderer."""
        x = self.core.x[i]
        disp = float(x[X2] - self.op.x2_rest_m[i])
        out = {
            "step": int(self.steps[i]),
            "dt": self.cfg.dt,
            "displacement": disp,
            "opening": float(valve_opening(disp, self.cfg.jet_diameter_m, self.cfg.seat_gap_m)),
            "target": float(self.targets[i, self.steps[i]]),
            "voltage": float(self.core.voltage_v[i]),
            "max_voltage": self.cfg.max_voltage_v,
            "pressure1": float(x[P1] - self.op.rest_pa[i]),
            "pressure2": float(x[P2] - self.op.rest_pa[i]),
            "ambient_pressure": float(self.ambient[i]),
            "seat_gap_m": self.cfg.seat_gap_m,
            "diaphragm_radius_m": self.cfg.params.diaphragm.radius_m,
            "jet_diameter_m": self.cfg.jet_diameter_m,
        }
        if self.history:
            out["hist_opening"] = self.hist_opening[i].copy()
            out["hist_target"] = self.hist_target[i].copy()
            out["hist_voltage"] = self.hist_voltage[i].copy()
        return out
