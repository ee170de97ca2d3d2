"""Valve seat: contact of the diaphragm apex with the seat ring, and the supply pressure on
the seat area (the physics of the microjet valve; model-notes section 7).

Geometry.  The diaphragm's outer face sits in the supply plenum at the ambient pressure
``P0``; the seat is a ring of inner diameter ``d = jet_diameter_m`` in front of the apex,
at the gap ``seat_gap_m`` from the apex *at rest* (per row:
:attr:`~piezohyd_gym.physics.variation.Variation.seat_gap_m`).  With the apex
displacement from rest ``u = x2 - x2_rest`` the gap is ``g = seat_gap - u``; the jet
orifice inside the ring leads to the exit at ``exit_pressure_pa`` (the lab datum, 0 Pa).

Supply pressure on the seat area.  Inside the ring the pressure ``p_in`` is set by two
orifices in series, the curtain between apex and seat (area ``pi d g``) and the jet
orifice (``pi d^2 / 4``), incompressible and with equal discharge coefficients, so that
the flows match when ``(P0 - p_in) (pi d g)^2 = (p_in - p_exit) (pi d^2/4)^2``::

    o = 4 max(g, 0) / d,   p_in = p_exit + (P0 - p_exit) o^2 / (1 + o^2)

The outer-face term of the diaphragm equation already holds ``P0`` everywhere; the seat
area sees ``p_in`` instead, so the extra force on the diaphragm towards the seat (+x2) is::

    F_s = (P0 - p_exit) A_seat / (1 + o^2),   A_seat = pi d^2 / 4

the full supply pressure on the seat area when closed (``g <= 0``), continuous and C1 in
``g`` (``dF_s/dg = 0`` at ``g = 0``), and ``~ 1/o^2`` when wide open.

Contact.  Penetration ``delta = -g = u - seat_gap``.  A Kelvin-Voigt law whose damping
blends in linearly over the first ``damping_ramp_m`` of penetration, clipped at zero::

    F_c = max(0, k delta + c min(delta / delta_b, 1) v2)   for delta > 0, else 0

on the diaphragm against +x2.  The force is continuous in the state (zero at first touch
whatever the velocity: no force jump, unlike a plain Kelvin-Voigt law) and never adhesive
(the clip: a fast-separating apex is let go, not pulled back) -- the properties of the
Hunt-Crossley law, with a damping that reaches its full value after a small penetration
instead of growing with it.

Constants (defaults of :class:`SeatParams`) and why:

* ``stiffness_n_per_m = 2e6``: the largest quasi-static seat load the environment
  reaches (1000 V ramps, P0 = 0 .. 690 kPa, both stack models; P2 up to ~2 MPa with the
  seat closed) is about 3 N (``tests/test_seat.py`` measures it); 2e6 N/m holds it with
  at most ~1.5 um of penetration (within the 2 um budget, small against the 1 mm gap),
  while the contact mode ``sqrt(k / m_r)`` (6.1e5 rad/s with ``m_r = 5.3e-6 kg``) stays
  one that the refined steps below resolve.  An impact is different: a 1000 V *step*
  throws the apex at ~15 m/s, and its kinetic energy overshoots by up to ~10 um before
  the damping takes it out (keeping that under 2 um would need k ~ 3e8 N/m).
* ``damping_n_s_per_m = 6.5``: critical, ``2 sqrt(k m_r) = 6.5 N s/m``, so an impact does
  not bounce back off the seat far and a held closed seat settles within ~10 us.
* ``damping_ramp_m = 0.5e-6``: a third of the loaded penetration, so the contact is
  near-critically damped where it carries load, yet the blend's Jacobian ``c v2 / delta_b``
  stays of the order of ``k`` at ~1 m/s.

Numerics: the integrators are linearly implicit with the Jacobian of the step's start;
an apex that reaches the seat within one env substep (10 us) would meet the contact
stiffness explicitly and blow up.  Two measures, in both backends: a row whose apex is
within ``jacobian_band_m`` (5 um) of the seat, or could get there at its present speed
within two substeps, takes its substep as ``contact_refinement`` (16) finer steps
(:func:`piezohyd_gym.physics.core.near_seat`); and within the band the Jacobian carries
the contact stiffness and damping before the contact begins (see :func:`seat_terms`).
A row already *in contact* (``F_c > 0``) has the contact in its Jacobian exactly, and
the law is smooth on each of its pieces (:func:`contact_regime`: ramp, full damping);
a free row *receding* from the seat (``v2 <= 0``, and at its speed and acceleration off
the seat for two substeps: :func:`~piezohyd_gym.physics.core.receding`, the band's
kinematic look-ahead with the acceleration) is not about to touch, and its exact
Jacobian (without the look-ahead) is the accurate one.  So with ``coarse_try`` (default) both first take the substep as one step
(a receding row with the exact Jacobian, :data:`NO_BAND_M`) and keep it if the step ends
on the same piece of the law; a row that touches down, lifts off or crosses the end of
the damping ramp within the substep, and every approaching row in the band, is refined
as before.  Held closed, that is one step instead of 16, and in the env's random and
absolute-voltage rollouts ~45 % of the row-steps are seated (the seat's main cost
before).  Contact study (``piezohyd accuracy --cases contact``, P0 = 0 / 690 kPa, env
step): opening RMS error 0.0006 / 0.0009 -> 0.0004 / 0.0007 (the receding rows' exact
Jacobian is more accurate than the look-ahead one), displacement rel. RMS
2.3e-4 / 2.2e-4 -> 2.2e-4 / 2.1e-4, ~3 instead of ~14 us per sample (64 rows).
The band was 50 um at first; 5 um is as accurate against 64 finer steps (opening RMS
difference <= 0.006 on ramps, pulses and sines at 0 and 690 kPa, the same as with 50 um)
and leaves the tracking region (gaps of 5-100 um, openings 0.05-1) at the normal cost: the
env step cost ~1.5x the seatless one while the jet is open and ~8x while the seat is
closed (N = 64, measured with the vector env at 207 kPa), before the one-step try.

What the try does not see (an independent review, round 4): the regime is checked at the
step's ends only, so a receding row that touches the seat and rebounds *within* the kept
step is not caught; its acceleration is taken at the step's start, and the pressure behind
the diaphragm can build up within one substep.  Measured: in random-action vector-env
rollouts (128 rows x 400 steps) 394 of 23,529 kept tries were more than 3x the error of
the refined steps (against 256 finer steps), by at most 0.33 um; with P2 perturbed off the
consistent states (100 kPa) up to 4.3 um.  The finer steps themselves are not exact at
impacts either (16 against 256 finer steps: up to 7.4 um locally), and in long RL-like
rollouts contact_refinement 16 against 64 differs by opening RMS ~0.009 (AbsoluteVoltage
random walk; 0.004 with random increments): a floor below which no controller's settled
RMSE (the oracle's 0.0095) should be read as the *physical* plant's.  A try that ends
non-finite is refused (refined) in both backends.

All force routines return the force and its exact derivatives by ``x2`` and ``v2`` (for
the Jacobian of :func:`~piezohyd_gym.physics.model.rhs_jac`; the numba twin in
:mod:`~piezohyd_gym.physics.compiled.driver` follows them operation by operation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from piezohyd_gym.physics.variation import DEFAULT_SEAT_GAP_M

__all__ = ["SeatParams", "seat_area", "supply_force", "contact_force", "rest_force", "seat_terms",
           "contact_regime", "FREE", "RAMP", "FULL", "CLIPPED"]

#: the contact regimes of :func:`contact_regime`: the pieces of the contact law between its kinks
FREE, RAMP, FULL, CLIPPED = 0, 1, 2, 3
#: [m] the look-ahead band of a receding row's one-step try: its Jacobian is the exact one
NO_BAND_M = 1e-300


@dataclass(frozen=True)
class SeatParams:
    """The valve seat in front of the diaphragm apex (SI units; checked, errors name the field)."""

    gap_m: float = DEFAULT_SEAT_GAP_M  # [m] apex-to-seat gap at rest (nominal; per row in Variation)
    jet_diameter_m: float = 400e-6  # [m] d: inner diameter of the seat ring = jet orifice
    stiffness_n_per_m: float = 2.0e6  # [N/m] k: contact stiffness
    damping_n_s_per_m: float = 6.5  # [N s/m] c: contact damping (near critical for m_r)
    damping_ramp_m: float = 0.5e-6  # [m] delta_b: penetration over which c blends in
    exit_pressure_pa: float = 0.0  # [Pa] pressure beyond the jet orifice (model datum)
    jacobian_band_m: float = 5e-6  # [m] gap below which the Jacobian carries the contact (look-ahead)
    contact_refinement: int = 16  # integrator steps per substep for a row starting within the band
    coarse_try: bool = True  # rows in contact or receding try one step first, kept if the piece holds

    def __post_init__(self):
        positive = {"gap_m", "jet_diameter_m", "stiffness_n_per_m", "damping_ramp_m", "jacobian_band_m"}
        r = self.contact_refinement
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 1 <= r <= 1024:
            raise ValueError(f"SeatParams.contact_refinement must be an integer in [1, 1024], got {r!r}")
        object.__setattr__(self, "contact_refinement", int(r))
        b = self.coarse_try
        if not isinstance(b, (bool, np.bool_)):
            raise ValueError(f"SeatParams.coarse_try must be a bool, got {b!r}")
        object.__setattr__(self, "coarse_try", bool(b))
        for f in fields(self):
            if f.name in ("contact_refinement", "coarse_try"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"SeatParams.{f.name} must be a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise ValueError(f"SeatParams.{f.name} must be finite, got {v!r}")
            if f.name in positive and not v > 0.0:
                raise ValueError(f"SeatParams.{f.name} must be > 0, got {v!r}")
            if f.name == "damping_n_s_per_m" and v < 0.0:
                raise ValueError(f"SeatParams.{f.name} must be >= 0, got {v!r}")
            object.__setattr__(self, f.name, v)
        if self.gap_m > 5e-3:
            raise ValueError(f"SeatParams.gap_m must be <= 0.005 m (the range of seat_gap_m), got {self.gap_m!r}")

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
    return np.where(delta > 0.0, np.where(raw > 0.0, np.where(delta < seat.damping_ramp_m, RAMP, FULL), CLIPPED),
                    FREE)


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
