"""The microjet valve: diaphragm displacement -> jet opening in [0, 1].

Model (normally open poppet over the jet orifice)
--------------------------------------------------
The diaphragm apex moves towards a seat that surrounds the jet orifice of diameter
``d_jet``.  At rest (displacement 0, i.e. ``x2 = x2_rest``) the gap between the apex and
the seat is ``seat_gap_m``; a positive displacement ``u`` (the diaphragm bulging out,
as it does when the stack is driven) closes the gap::

    g = seat_gap_m - u

The flow through the valve is limited by the smaller of two areas: the curtain area
between apex and seat, ``pi d_jet max(g, 0)``, and the orifice area ``pi d_jet^2 / 4``.
The *opening* is the ratio of the limiting area to the orifice area::

    opening = clip(4 g / d_jet, 0, 1)

so the jet is fully open while ``g >= d_jet / 4`` and shut at ``g <= 0``.  With the
defaults ``d_jet = 400 um`` and ``seat_gap_m = 1.0 mm`` the jet starts to close at a
displacement of 0.9 mm and is shut at 1.0 mm.

The seat: with ``seat_contact=True`` (the default) the seat is part of the physics
(:mod:`piezohyd_gym.physics.seat`): a stiff contact force stops the diaphragm at the seat,
so ``g`` goes below 0 only by the contact's small penetration and the opening is 0 in
contact; the supply pressure acts on the closed seat.  With ``seat_contact=False`` the
seat is non-blocking, as before round 3: the diaphragm may move past it (``g < 0``; the
opening stays 0).  Either way this map reads
the simulated displacement only (the jet's pressure on the closed seat is a force in the
physics, not part of this map; the jet flow itself does not feed back on the hydraulics).
The seat gap may differ per episode (``randomize``): the env passes each row's gap.

All functions are pure and vectorised (any array shape).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DEFAULT_JET_DIAMETER_M",
    "DEFAULT_SEAT_GAP_M",
    "valve_gap",
    "valve_opening",
    "closing_range",
]

DEFAULT_JET_DIAMETER_M = 400e-6  # [m] jet orifice diameter d_jet
DEFAULT_SEAT_GAP_M = 1.0e-3  # [m] apex-to-seat gap at rest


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
    area ``pi d_jet g`` over the orifice area ``pi d_jet^2 / 4``.  NaN propagates.
    """
    g = valve_gap(displacement_m, seat_gap_m)
    # np.minimum/np.maximum: np.clip's result (NaN too) with less call overhead (per env step)
    return np.minimum(np.maximum(g * (4.0 / jet_diameter_m), 0.0), 1.0)


def closing_range(
    jet_diameter_m: float = DEFAULT_JET_DIAMETER_M, seat_gap_m: float = DEFAULT_SEAT_GAP_M
) -> tuple[float, float]:
    """Displacements [m] at which the jet starts to close and at which it is shut."""
    return seat_gap_m - jet_diameter_m / 4.0, seat_gap_m
