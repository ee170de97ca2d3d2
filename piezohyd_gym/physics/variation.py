"""Per-actuator variation of the plant: the parameters that domain randomization may change.

A parameter set (:class:`~piezohyd_gym.physics.params.ActuatorParams`) fixes one device; a
batch of N actuators may differ from it, row by row, in the parameters of
:data:`VARIED`.  A :class:`Variation` holds their values, one array of shape (N,) each; the
batched core (:mod:`~piezohyd_gym.physics.core`, NumPy and numba alike) reads them through
the :class:`~piezohyd_gym.physics.model.OperatingPoint`, so one :class:`Plant` (derived
constants, HEM grid, rest tables) serves a batch of different devices.

==========================  ======  ====================================================
name                        unit    meaning (nominal value)
==========================  ======  ====================================================
``air_compliance_fraction`` \\-      share of the excess oil compliance that is free air
                                    (the set's ``[fluid] air_compliance_fraction``)
``oil_volume_scale``        \\-      multiplies both chamber volumes V1 and V20 (1)
``ogden_modulus_scale``     \\-      multiplies every Ogden modulus mu_k of the membrane (1)
``coercive_field_scale``    \\-      multiplies the HEM coercive fields E_c (1; no effect on
                                    the linear stack)
``damping_scale``           \\-      multiplies the piston and the diaphragm damping (1)
``seat_gap_m``              m       apex-to-seat gap of the valve at rest (the seat's gap;
                                    no effect without a seat)
==========================  ======  ====================================================

The allowed ranges (:attr:`VariedParameter.low` / ``high``) are those of a physical device
(a scale must be positive, a fraction in [0, 1]); a value outside raises ``ValueError``
naming the parameter.  Whether a rest state exists for the varied device (a softer membrane
may not hold the bias pressure) is checked where the rest state is solved,
:meth:`~piezohyd_gym.physics.model.Plant.operating_point`.

Nothing here imports the physics: this module is read by the parameter checks, the core and
the environments alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["VariedParameter", "VARIED", "Variation", "make_variation", "check_value", "DEFAULT_SEAT_GAP_M"]

#: [m] the valve's apex-to-seat gap at rest when no seat says otherwise
DEFAULT_SEAT_GAP_M = 1.0e-3


@dataclass(frozen=True)
class VariedParameter:
    """One parameter that may vary per actuator."""

    name: str
    unit: str
    doc: str
    low: float  # allowed range, inclusive unless low_open/high_open
    high: float
    low_open: bool = False
    high_open: bool = False

    def describe_range(self) -> str:
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"{lo}{self.low:g}, {self.high:g}{hi}"

    def contains(self, v: np.ndarray) -> np.ndarray:
        lo_ok = (v > self.low) if self.low_open else (v >= self.low)
        hi_ok = (v < self.high) if self.high_open else (v <= self.high)
        return lo_ok & hi_ok


#: the parameters a :class:`Variation` holds, in field order
VARIED: dict[str, VariedParameter] = {
    p.name: p
    for p in (
        VariedParameter(
            "air_compliance_fraction", "-", "share of the excess oil compliance that is free air", 0.0, 1.0
        ),
        VariedParameter("oil_volume_scale", "-", "factor on both chamber volumes V1 and V20", 0.0, 10.0, low_open=True),
        VariedParameter(
            "ogden_modulus_scale", "-", "factor on every Ogden modulus of the membrane", 0.0, 10.0, low_open=True
        ),
        VariedParameter("coercive_field_scale", "-", "factor on the HEM coercive fields", 0.0, 10.0, low_open=True),
        VariedParameter("damping_scale", "-", "factor on the piston and the diaphragm damping", 0.0, 100.0),
        VariedParameter("seat_gap_m", "m", "apex-to-seat gap of the valve at rest", 0.0, 5e-3, low_open=True),
    )
}


def check_value(name: str, value: Any, where: str = "") -> np.ndarray:
    """``value`` as a float array, checked against the allowed range of parameter ``name``.

    Raises ``ValueError`` naming the parameter for an unknown name, a NaN / infinity, or a
    value outside the physical range."""
    if name not in VARIED:
        raise ValueError(f"unknown randomizable parameter {name!r}{where}; known: {', '.join(VARIED)}")
    p = VARIED[name]
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}{where} must be a number, got {value!r}") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}{where} must be finite, got {value!r}")
    if not np.all(p.contains(a)):
        bad = a[~p.contains(a)] if a.ndim else a
        raise ValueError(
            f"{name}{where} = {float(np.ravel(bad)[0]):g} is outside its physical range {p.describe_range()} [{p.unit}]"
        )
    return a


@dataclass(frozen=True)
class Variation:
    """Values of the varied parameters for N actuators, each an array of shape (N,)."""

    air_compliance_fraction: np.ndarray  # [-]
    oil_volume_scale: np.ndarray  # [-]
    ogden_modulus_scale: np.ndarray  # [-]
    coercive_field_scale: np.ndarray  # [-]
    damping_scale: np.ndarray  # [-]
    seat_gap_m: np.ndarray  # [m]

    @property
    def n(self) -> int:
        return int(self.oil_volume_scale.shape[0])

    def as_dict(self, i: int | None = None) -> dict[str, Any]:
        """The values by name: arrays (N,), or the floats of row ``i``."""
        if i is None:
            return {f.name: getattr(self, f.name) for f in fields(self)}
        return {f.name: float(getattr(self, f.name)[i]) for f in fields(self)}

    def take(self, rows: Any) -> Variation:
        """The variation of the rows ``rows`` (an index array, a slice or a mask)."""
        return Variation(**{f.name: np.atleast_1d(getattr(self, f.name)[rows]) for f in fields(self)})

    def replace_rows(self, mask: np.ndarray, other: Variation) -> Variation:
        """A copy with the rows where ``mask`` is true taken from ``other`` (same N)."""
        m = np.asarray(mask, bool)
        return Variation(**{f.name: np.where(m, getattr(other, f.name), getattr(self, f.name)) for f in fields(self)})

    def is_nominal_for(self, nominal: Variation) -> bool:
        """Whether every row equals ``nominal`` (the batched core then takes its fast path)."""
        return all(np.array_equal(getattr(self, f.name), getattr(nominal, f.name)) for f in fields(self))


def make_variation(
    n: int,
    nominal: Mapping[str, float],
    values: Mapping[str, Any] | None = None,
    where: str = "",
) -> Variation:
    """A :class:`Variation` of ``n`` rows: ``values`` (a scalar or an (n,) array per name) over
    ``nominal`` (a float for every name of :data:`VARIED`).

    Unknown names, NaN, a wrong shape and values outside the physical range raise
    ``ValueError`` naming the parameter (``where`` is appended to the name in messages,
    e.g. ``" in randomize"``)."""
    missing = [k for k in VARIED if k not in nominal]
    if missing:
        raise ValueError(f"nominal variation lacks {missing}")
    vals: dict[str, np.ndarray] = {}
    for k in VARIED:
        vals[k] = np.full(n, float(nominal[k]))
    for k, v in (values or {}).items():
        a = check_value(k, v, where)
        if a.ndim == 0:
            vals[k] = np.full(n, float(a))
        elif a.shape == (n,):
            vals[k] = a.astype(float, copy=True)
        else:
            raise ValueError(f"{k}{where} must be a scalar or shape ({n},), got shape {a.shape}")
    return Variation(**vals)
