"""Physical bounds of the model: which inputs it accepts, which states are valid.

Two kinds of bound, both documented here and nowhere else:

* **Input range** (:func:`input_range_violation`): the stack's rated drive and the
  ambient pressures the model was built for.  :func:`~piezohyd_gym.simulate` refuses an
  input outside them unless ``allow_out_of_range=True``, and so do the environments
  (:class:`~piezohyd_gym.envs.config.EnvConfig`: its voltage limits ``min_voltage_v`` /
  ``max_voltage_v`` and every ambient pressure -- the keyword, ``ambient_range``, a value
  drawn by an ``ambient_pressure`` callable, ``reset(options={"ambient_pressure": ...})``
  -- unless its ``allow_out_of_range=True``), through the same functions
  (:func:`voltage_violation`, :func:`ambient_violation`).

  - stack field ``E = V / (L / n_layers)`` within ``[MIN_FIELD_V_PER_M, MAX_FIELD_V_PER_M]``
    = [-0.4, 2.4] MV/m: the paper's stack is driven 0-1000 V, 2 MV/m on its 0.5 mm layers;
    makers of such stacks rate them to about -20 % ... +120 % of that (a larger negative
    field depoles PZT, the HEM's coercive field is ~1 MV/m).  For the shipped sets that is
    -200 V ... 1200 V.
  - ambient pressure (model datum: 0 = the laboratory condition of Table 2) within
    ``[0, MAX_AMBIENT_PA]`` = [0, 2 MPa]: the paper's range is 0-690 kPa; above 2 MPa the
    internal rest pressure (ambient + 406 kPa bias) leaves the oil model's range.
    Below vacuum (``-atmospheric_pressure_pa``) is refused always.

* **State validity** (:func:`state_violations`): a state outside these is not a physical
  state of the device but a failed integration (the paper's printed constants at a coarse
  step reach 1e92 m while staying finite).  Checked after every sample by ``simulate``
  (it raises :class:`SimulationDiverged`) and by the environments (they terminate, naming
  the bound in ``info["violations"]``):

  ================  ==========================================================  =========
  name              bound                                                        default
  ================  ==========================================================  =========
  ``stretch``       membrane stretch ``lambda(x2) <= max_stretch``               8 (rubber
                                                                                 tears at 5-8)
  ``piston``        ``|x1| <= max_piston_strain * stack length``                 1 % (PZT:
                                                                                 0.1 % at full field)
  ``vacuum``        absolute chamber pressure ``>= min_abs_pressure_pa``         0 Pa
  ``pressure``      absolute chamber pressure ``<= max_abs_pressure_pa``         100 MPa
  ``non_finite``    every state entry and hysteron threshold finite              --
  ================  ==========================================================  =========

  The stack's polarization is bounded by construction (each hysteron fraction is an
  ``erfc`` of a finite threshold: ``|P~ - E/eta| <= P_R``), so finite thresholds are its
  whole check.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics.model import P1, P2, X1, X2, OperatingPoint, Plant
from piezohyd_gym.physics.params import ActuatorParams

__all__ = [
    "MIN_FIELD_V_PER_M",
    "MAX_FIELD_V_PER_M",
    "MAX_AMBIENT_PA",
    "STATE_BOUNDS",
    "StateBounds",
    "SimulationDiverged",
    "OUT_OF_RANGE_HINT",
    "OutOfRangeWarning",
    "refuse_or_warn",
    "voltage_range_v",
    "voltage_violation",
    "ambient_violation",
    "input_range_violation",
    "state_violations",
    "describe_violation",
    "displacement_at_stretch",
    "STATE_BOUND_NAMES",
]

MIN_FIELD_V_PER_M = -0.4e6  # [V/m] most negative rated layer field (-20 % of 2 MV/m)
MAX_FIELD_V_PER_M = 2.4e6  # [V/m] largest rated layer field (120 % of 2 MV/m)
MAX_AMBIENT_PA = 2.0e6  # [Pa] largest ambient pressure the model is built for (model datum)


class SimulationDiverged(FloatingPointError):
    """The integration left the physical bounds (:data:`STATE_BOUNDS`): the result is not valid."""


@dataclass(frozen=True)
class StateBounds:
    """Bounds of a valid state (see the module docstring)."""

    max_stretch: float = 8.0  # [-] membrane stretch
    max_piston_strain: float = 0.01  # [-] |x1| / stack length
    min_abs_pressure_pa: float = 0.0  # [Pa] absolute
    max_abs_pressure_pa: float = 100e6  # [Pa] absolute


STATE_BOUNDS = StateBounds()
STATE_BOUND_NAMES = ("stretch", "piston", "vacuum", "pressure", "non_finite")


def voltage_range_v(params: ActuatorParams) -> tuple[float, float]:
    """The stack's rated voltage range [V] of a parameter set."""
    t = params.stack.layer_thickness_m
    return MIN_FIELD_V_PER_M * t, MAX_FIELD_V_PER_M * t


#: how a refusal of an out-of-range input ends (the same escape in ``simulate`` and the env config)
OUT_OF_RANGE_HINT = "pass allow_out_of_range=True to simulate it anyway"


class OutOfRangeWarning(UserWarning):
    """An input outside the documented range is simulated because ``allow_out_of_range=True``."""


def refuse_or_warn(message: str | None, allow_out_of_range: bool) -> None:
    """Act on a violation ``message`` (of :func:`voltage_violation` / :func:`ambient_violation`;
    ``None``: nothing to do): ``ValueError`` ending in :data:`OUT_OF_RANGE_HINT`, or, when
    ``allow_out_of_range``, an :class:`OutOfRangeWarning` saying it is simulated anyway."""
    if message is None:
        return
    if not allow_out_of_range:
        raise ValueError(f"{message}; {OUT_OF_RANGE_HINT}")
    warnings.warn(f"{message}; simulated anyway (allow_out_of_range=True)", OutOfRangeWarning, stacklevel=3)


def voltage_violation(params: ActuatorParams, voltage_v, name: str = "voltage") -> str | None:
    """A message naming ``name`` and its value if any voltage [V] is outside the stack's rated
    range (:func:`voltage_range_v`), else ``None``.

    ``name`` is the argument the value came from (``"voltage"`` in ``simulate``, the keyword
    ``"max_voltage_v"`` in the env config, ...); the message ends without the escape, which
    the caller adds (:data:`OUT_OF_RANGE_HINT`).
    """
    lo, hi = voltage_range_v(params)
    v = np.asarray(voltage_v, float)
    if v.size and (v.min() < lo or v.max() > hi):
        bad = v.min() if v.min() < lo else v.max()
        return (
            f"{name} {bad:.6g} V is outside the stack's rated range [{lo:.6g}, {hi:.6g}] V "
            f"(layer field {MIN_FIELD_V_PER_M / 1e6:g} to {MAX_FIELD_V_PER_M / 1e6:g} MV/m, "
            "piezohyd_gym.physics.bounds)"
        )
    return None


def ambient_violation(ambient_pa, name: str = "ambient_pressure") -> str | None:
    """A message naming ``name`` and its value if any ambient pressure [Pa, model datum] is
    outside ``[0, MAX_AMBIENT_PA]``, else ``None`` (vacuum is the caller's check: it is
    refused always)."""
    a = np.asarray(ambient_pa, float)
    if a.size and (a.min() < 0.0 or a.max() > MAX_AMBIENT_PA):
        bad = a.min() if a.min() < 0.0 else a.max()
        return (
            f"{name} {bad:.6g} Pa is outside the model's range [0, {MAX_AMBIENT_PA:.6g}] Pa "
            "(model datum: 0 = the laboratory condition of Table 2; piezohyd_gym.physics.bounds)"
        )
    return None


def input_range_violation(params: ActuatorParams, voltage_v: np.ndarray, ambient_pa: np.ndarray) -> str | None:
    """A message naming the first input outside the documented range, or ``None``
    (:func:`voltage_violation`, then :func:`ambient_violation`)."""
    return voltage_violation(params, voltage_v) or ambient_violation(ambient_pa)


def displacement_at_stretch(max_stretch: float, diaphragm) -> float:
    """Displacement [m] from the unstretched membrane at which the stretch reaches ``max_stretch``.

    The stretch grows monotonically with the displacement (with ``|x2|`` for the
    clamped kinematics, :func:`~piezohyd_gym.physics.diaphragm.symmetric`), so a stretch bound is a comparison with this value (found
    once by bisection, cached) instead of evaluating the kinematics every step.
    """
    key = (diaphragm, float(max_stretch))
    if key not in _LIMIT_CACHE:
        lo, hi = 0.0, diaphragm.radius_m
        while float(dia.stretch(np.array(hi), diaphragm)) < max_stretch:
            hi *= 2.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if float(dia.stretch(np.array(mid), diaphragm)) < max_stretch:
                lo = mid
            else:
                hi = mid
        _LIMIT_CACHE[key] = hi
    return _LIMIT_CACHE[key]


_LIMIT_CACHE: dict[tuple, float] = {}


def state_violations(
    plant: Plant,
    op: OperatingPoint,
    x: np.ndarray,
    hysterons: np.ndarray | None = None,
    bounds: StateBounds = STATE_BOUNDS,
    x2_limit_m: float | None = None,
) -> dict[str, np.ndarray]:
    """Per-row violations of the state bounds: ``{name: bool array (N,)}`` (:data:`STATE_BOUND_NAMES`).

    ``x2_limit_m``: :func:`displacement_at_stretch` of ``bounds.max_stretch``, if the caller
    has it (a loop over samples computes it once).
    """
    p = plant.params
    atm = p.fluid.atmospheric_pressure_pa
    x2_lim = displacement_at_stretch(bounds.max_stretch, p.diaphragm) if x2_limit_m is None else x2_limit_m
    with np.errstate(invalid="ignore"):
        reach = np.abs(x[:, X2]) if dia.symmetric(p.diaphragm.kinematics) else x[:, X2]
        p_abs_lo = np.minimum(x[:, P1], x[:, P2]) + atm
        p_abs_hi = np.maximum(x[:, P1], x[:, P2]) + atm
        non_finite = ~np.isfinite(x).all(axis=1)
        if hysterons is not None:
            non_finite |= ~np.isfinite(hysterons).all(axis=1)
        return {
            "stretch": reach > x2_lim,
            "piston": np.abs(x[:, X1]) > bounds.max_piston_strain * p.stack.length_m,
            "vacuum": p_abs_lo < bounds.min_abs_pressure_pa,
            "pressure": p_abs_hi > bounds.max_abs_pressure_pa,
            "non_finite": non_finite,
        }


def describe_violation(name: str, bounds: StateBounds = STATE_BOUNDS) -> str:
    """One line naming a violated bound."""
    return {
        "stretch": f"membrane stretch above {bounds.max_stretch:g} (StateBounds.max_stretch)",
        "piston": f"piston travel above {100 * bounds.max_piston_strain:g} % of the stack length "
        "(StateBounds.max_piston_strain)",
        "vacuum": f"absolute pressure below {bounds.min_abs_pressure_pa:g} Pa (StateBounds.min_abs_pressure_pa)",
        "pressure": f"absolute pressure above {bounds.max_abs_pressure_pa:g} Pa (StateBounds.max_abs_pressure_pa)",
        "non_finite": "a NaN or infinite state",
    }[name]
