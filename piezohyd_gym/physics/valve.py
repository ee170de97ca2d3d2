"""The microjet valve: the seat contact of the diaphragm apex (a force of the physics) and
the valve's output map, displacement -> jet opening.

The seat is a ring of inner diameter ``d = jet_diameter_m`` in front of the apex, at the
gap ``seat_gap_m`` from the apex at rest (per row:
:attr:`~piezohyd_gym.physics.variation.Variation.seat_gap_m`); with the displacement from
rest ``u = x2 - x2_rest`` the gap is ``g = seat_gap - u``.  The laws, on the diaphragm
towards +x2 (``F = F_s - F_c``, :func:`seat_terms`)::

    o = 4 max(g, 0) / d,   F_s = (P0 - p_exit) A_seat / (1 + o^2),   A_seat = pi d^2 / 4
    F_c = max(0, k delta + c min(delta / delta_b, 1) v2)  for delta = -g > 0, else 0

(the supply pressure on the seat area through the curtain and the orifice in series, and a
Kelvin-Voigt contact whose damping blends in over ``delta_b``, never adhesive).  Within
``jacobian_band_m`` of the seat the Jacobian carries the contact before it begins (a
look-ahead), and the core takes such substeps as ``contact_refinement`` finer steps or
one kept try (:func:`contact_regime`).  The output map (:func:`valve_opening`) is the
curtain area over the orifice area, ``opening = clip(4 g / d, 0, 1)``: the jet starts to
close at ``u = seat_gap - d / 4`` and is shut at ``u = seat_gap`` (:func:`closing_range`).
All functions are pure and vectorised (any array shape); the force routines return the
force and its exact derivatives by ``x2`` and ``v2`` (the compiled kernels follow them
operation by operation).

Derivation and measurements: docs/design/seat.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezohyd_gym._fields import Spec, check_fields, spec_field
from piezohyd_gym.physics.variation import DEFAULT_SEAT_GAP_M

__all__ = [
    "SeatParams",
    "seat_area",
    "supply_force",
    "contact_force",
    "rest_force",
    "seat_terms",
    "contact_regime",
    "FREE",
    "RAMP",
    "FULL",
    "CLIPPED",
    "NO_BAND_M",
    "DEFAULT_JET_DIAMETER_M",
    "valve_gap",
    "valve_opening",
    "closing_range",
]

#: [m] the jet orifice diameter d_jet (the seat ring's inner diameter) by default
DEFAULT_JET_DIAMETER_M = 400e-6

_POSITIVE = Spec("number", 0.0, lo_open=True)
_NONNEG = Spec("number", 0.0)
_NUMBER = Spec("number")


#: the contact regimes of :func:`contact_regime`: the pieces of the contact law between its kinks
FREE, RAMP, FULL, CLIPPED = 0, 1, 2, 3
#: [m] the look-ahead band of a receding row's one-step try: its Jacobian is the exact one
NO_BAND_M = 1e-300


@dataclass(frozen=True, kw_only=True)
class SeatParams:
    """The valve seat in front of the diaphragm apex (SI units; checked, errors name the field).

    The apex-to-seat gap at rest is not a seat constant: it is per row,
    :attr:`~piezohyd_gym.physics.variation.Variation.seat_gap_m` (nominal
    :data:`~piezohyd_gym.physics.variation.DEFAULT_SEAT_GAP_M`, the env's ``seat_gap_m``)."""

    jet_diameter_m: float = spec_field(
        DEFAULT_JET_DIAMETER_M, _POSITIVE
    )  # [m] d: inner diameter of the seat ring = jet orifice
    stiffness_n_per_m: float = spec_field(2.0e6, _POSITIVE)  # [N/m] k: contact stiffness
    damping_n_s_per_m: float = spec_field(6.5, _NONNEG)  # [N s/m] c: contact damping (near critical for m_r)
    damping_ramp_m: float = spec_field(0.5e-6, _POSITIVE)  # [m] delta_b: penetration over which c blends in
    exit_pressure_pa: float = spec_field(0.0, _NUMBER)  # [Pa] pressure beyond the jet orifice (model datum)
    jacobian_band_m: float = spec_field(
        5e-6, _POSITIVE
    )  # [m] gap below which the Jacobian carries the contact (look-ahead)
    #: integrator steps per substep for a row starting within the band
    contact_refinement: int = spec_field(16, Spec("integer", 1, 1024, int_range=True))
    #: rows in contact or receding try one step first, kept if the piece holds
    coarse_try: bool = spec_field(True, Spec("bool"))

    def __post_init__(self):
        check_fields(self, lambda name: f"SeatParams.{name}")

    @property
    def area_m2(self) -> float:
        """[m^2] seat (jet orifice) area ``pi d^2 / 4``."""
        return seat_area(self)


def seat_area(seat: SeatParams) -> float:
    """[m^2] ``A_seat = pi d^2 / 4``."""
    return 0.25 * np.pi * seat.jet_diameter_m**2


def supply_force(seat: SeatParams, ambient_pa, gap_m):
    """Supply-pressure force [N] towards the seat and its derivative by the gap [N/m]."""
    g = np.asarray(gap_m, float)
    k = 4.0 / seat.jet_diameter_m
    o = k * np.maximum(g, 0.0)
    den = 1.0 + o * o
    load = (np.asarray(ambient_pa, float) - seat.exit_pressure_pa) * seat_area(seat)
    force = load / den
    dforce_dgap = np.where(g > 0.0, -2.0 * load * o * k / (den * den), 0.0)
    return force, dforce_dgap


def rest_force(seat: SeatParams, ambient_pa, gap_m) -> np.ndarray:
    """Supply-pressure force [N] at the rest gap (held by the membrane at rest)."""
    return supply_force(seat, ambient_pa, gap_m)[0]


def contact_force(seat: SeatParams, gap_m, v2_m_per_s):
    """Contact force [N] (against +x2, >= 0) and its derivatives by penetration and by v2."""
    delta = -np.asarray(gap_m, float)
    v2 = np.asarray(v2_m_per_s, float)
    pen = delta > 0.0
    ramp = pen & (delta < seat.damping_ramp_m)
    w = np.where(pen, np.minimum(delta / seat.damping_ramp_m, 1.0), 0.0)
    k, c = seat.stiffness_n_per_m, seat.damping_n_s_per_m
    raw = k * delta + c * w * v2
    on = pen & (raw > 0.0)
    force = np.where(on, raw, 0.0)
    d_delta = np.where(on, k + np.where(ramp, c * v2 / seat.damping_ramp_m, 0.0), 0.0)
    d_v2 = np.where(on, c * w, 0.0)
    return force, d_delta, d_v2


def contact_regime(seat: SeatParams, gap_m, v2_m_per_s) -> np.ndarray:
    """The piece of the contact law a state is on (int array): :data:`FREE` (no
    penetration), :data:`RAMP` (in contact, damping blending in: ``0 < delta < delta_b``),
    :data:`FULL` (in contact, ``delta >= delta_b``) or :data:`CLIPPED` (penetrating but
    let go by the no-adhesion clip).  Within one piece the contact force is smooth (its
    Jacobian exact); the pieces meet at the law's kinks."""
    delta = -np.asarray(gap_m, float)
    v2 = np.asarray(v2_m_per_s, float)
    w = np.minimum(delta / seat.damping_ramp_m, 1.0)
    raw = seat.stiffness_n_per_m * delta + seat.damping_n_s_per_m * w * v2
    return np.where(delta > 0.0, np.where(raw > 0.0, np.where(delta < seat.damping_ramp_m, RAMP, FULL), CLIPPED), FREE)


def seat_terms(seat: SeatParams, ambient_pa, gap_rest_m, x2_rest_m, x2_m, v2_m_per_s):
    """Everything the diaphragm equation needs from the seat, arrays of the rows' shape.

    Returns ``(gap [m], contact [N], supply [N], dF/dx2 [N/m], dF/dv2 [N s/m])`` where
    ``F = supply - contact`` is the seat's net force on the diaphragm towards +x2.

    The derivatives are exact in contact; out of contact but within
    ``jacobian_band_m`` of the seat they carry the full contact stiffness and damping
    (a look-ahead Jacobian): the integrators are linearly implicit with the Jacobian of the
    step's start, and an apex that reaches the seat within a step (5 um per 5 us substep
    at 1 m/s, against ~1 um of loaded penetration) would otherwise meet the contact
    stiffness explicitly (``h sqrt(k/m_r) ~ 10``) and blow up.  Only the Jacobian is
    affected (ROS2 is a W-method: its order holds; the accuracy study measures TR-BDF2)."""
    gap = np.asarray(gap_rest_m, float) - (np.asarray(x2_m, float) - np.asarray(x2_rest_m, float))
    fs, dfs_dg = supply_force(seat, ambient_pa, gap)
    fc, dfc_dd, dfc_dv = contact_force(seat, gap, v2_m_per_s)
    near = (gap < seat.jacobian_band_m) & ~(fc > 0.0)
    dfc_dd = np.where(near, seat.stiffness_n_per_m, dfc_dd)
    dfc_dv = np.where(near, seat.damping_n_s_per_m, dfc_dv)
    # dgap/dx2 = -1, d delta/dx2 = +1
    return gap, fc, fs, -dfs_dg - dfc_dd, -dfc_dv


# ============================================================================ output map
def valve_gap(displacement_m, seat_gap_m: float = DEFAULT_SEAT_GAP_M) -> np.ndarray:
    """Gap between diaphragm apex and seat [m], ``seat_gap_m - displacement`` (may be < 0)."""
    return seat_gap_m - np.asarray(displacement_m, dtype=float)


def valve_opening(
    displacement_m,
    jet_diameter_m: float = DEFAULT_JET_DIAMETER_M,
    seat_gap_m: float = DEFAULT_SEAT_GAP_M,
) -> np.ndarray:
    """Jet opening in [0, 1] at diaphragm displacement ``displacement_m`` [m] from rest.

    ``opening = clip(4 (seat_gap_m - displacement) / jet_diameter_m, 0, 1)``: the curtain
    area ``pi d_jet g`` over the orifice area ``pi d_jet^2 / 4``.  NaN propagates.  The
    map reads the displacement only (with the seat contact, ``g`` goes below 0 by the
    contact's small penetration only; without it the apex may pass the seat)."""
    g = valve_gap(displacement_m, seat_gap_m)
    # np.minimum/np.maximum: np.clip's result (NaN too) with less call overhead (per env step)
    return np.minimum(np.maximum(g * (4.0 / jet_diameter_m), 0.0), 1.0)


def closing_range(
    jet_diameter_m: float = DEFAULT_JET_DIAMETER_M, seat_gap_m: float = DEFAULT_SEAT_GAP_M
) -> tuple[float, float]:
    """Displacements [m] at which the jet starts to close and at which it is shut."""
    return seat_gap_m - jet_diameter_m / 4.0, seat_gap_m
