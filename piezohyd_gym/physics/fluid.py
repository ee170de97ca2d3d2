"""Lumped fluid: bulk-modulus law, chamber capacitance and nozzle resistance (paper eqs. 8-15).

Pressures are in the model datum (the paper's: 0 Pa is the lab condition of Table 2);
``FluidParams.atmospheric_pressure_pa`` converts to absolute pressure where physics needs
it (the entrained-air compressibility).

Bulk modulus, ``bulk_modulus_model`` (:data:`~piezohyd_gym.physics.choices.BULK_MODULUS_MODEL`):

* ``"constant"``: ``beta = bulk_modulus_pa`` (the paper).
* ``"entrained_air"`` (default): the paper's 70 MPa (against 1150 MPa for pure oil) stands
  for entrained air and seal compliance.  A fraction ``f = air_compliance_fraction`` of the
  excess compliance ``1/beta_ref - 1/beta_oil`` is free air, compressed isothermally
  (air volume ~ 1/P_abs, so its compliance ~ 1/P_abs^2); the rest is seal compliance and
  stays constant::

      1/beta(P) = 1/beta_oil + (1/beta_ref - 1/beta_oil) * ((1 - f) + f (P_ref / P_abs)^2)

  calibrated so that ``beta(P_ref) = beta_ref``.  This is the physical route by which the
  ambient pressure changes the plant when the bias tracks ambient: a higher absolute
  pressure stiffens the oil, so less of the piston's swept volume is lost to compression.
  ``P_abs`` is floored at :data:`MIN_ABS_PRESSURE_PA` (below it the oil would cavitate; the
  environment terminates there).

Nozzle flow, ``nozzle_inertance`` (:data:`~piezohyd_gym.physics.choices.NOZZLE_INERTANCE`):

* ``"none"`` (default, the paper): the mass flow through the nozzle is algebraic,
  ``m' = (P1 - P2) / R_f``.
* ``"slug"``: the oil in the orifice is a slug of area ``A_o`` and effective length
  ``L = orifice_length_m``.  Its momentum balance, ``rho L A_o dv/dt = A_o (P1 - P2) - A_o R_v Q``
  with ``Q = A_o v`` and ``R_v = rho R_f``, is in volume flow ``I dQ/dt = P1 - P2 - R_v Q`` with
  the inertance ``I = rho L / A_o`` [kg/m^4] (:func:`nozzle_inertance`), and in the model's
  mass flow ``m' = rho Q``::

      (L / A_o) dm'/dt = (P1 - P2) - R_f m'        [L / A_o in 1/m, m' in kg/s, R_f in Pa s/kg]

  so ``m'`` becomes the 7th ODE state (:data:`~piezohyd_gym.physics.model.MN`).  The slug
  relaxes to the algebraic flow in ``I / R_v = L / (A_o R_f)`` (0.46 ms for 4 mm in the shipped
  sets) and rings with the chamber compliances at ``w^2 = (1/C1 + 1/C2') / I``.

Nozzle loss, ``nozzle_loss_model`` (:data:`~piezohyd_gym.physics.choices.NOZZLE_LOSS_MODEL`):

* ``"linearized"`` (default, the paper): ``dP = R_f m'`` with ``R_f`` the Bernoulli loss's
  tangent frozen at ``Q_nom = nominal_flow_m3_per_s`` (:func:`nozzle_resistance`).
* ``"quadratic"``: ``dP = R_lam m' + K m'|m'|`` (:func:`nozzle_loss_terms`), the Bernoulli loss
  itself, ``K = factor / (2 rho)`` in mass flow (``factor = (1 + K_L)/A_o^2 - 1/A_pi^2``), whose
  tangent ``2 K |m'|`` is ``R_f`` at ``Q_nom`` exactly, plus a laminar term that keeps the
  conductance finite at zero flow: Poiseuille over ``L = orifice_length_m`` and Sampson's
  entrance/exit loss of a hole in a wall, added as Dagan, Weinbaum & Pfeffer (J. Fluid Mech. 115,
  505, 1982) found for short pores, ``R_lam = (8 mu L / (pi a^4) + 3 mu / a^3) / rho`` (``a`` the
  orifice radius; 7.1e3 Pa s/kg in the shipped sets, 0.3 % of R_f).  The two are equal at
  ``|m'| = R_lam / (2 K)`` (4e-5 kg/s, a volume flow 0.3 % of ``Q_nom``).  With the algebraic
  flow the law is inverted in closed form, free of cancellation (:func:`nozzle_flow`)::

      m' = 2 dP / (R_lam + sqrt(R_lam^2 + 4 K |dP|)),   dm'/d dP = 1 / (R_lam + 2 K |m'|)

  and with ``"slug"`` the same loss is in the slug's momentum balance,
  ``(L / A_o) dm'/dt = dP - R_lam m' - K m'|m'|``.  ``nominal_flow_m3_per_s`` is not read.
"""

from __future__ import annotations

import math

import numpy as np

from piezohyd_gym.physics.choices import BULK_MODULUS_MODEL, NOZZLE_INERTANCE
from piezohyd_gym.physics.params import FluidParams, nozzle_loss_factor

__all__ = [
    "MIN_ABS_PRESSURE_PA",
    "bulk_modulus",
    "dbulk_modulus",
    "compression_integral",
    "nozzle_resistance",
    "orifice_area",
    "nozzle_inertance",
    "nozzle_loss_terms",
    "nozzle_flow",
]

MIN_ABS_PRESSURE_PA = 10e3  # [Pa] floor of the absolute pressure in the air law


def _coeffs(f: FluidParams, air_fraction=None):
    """``(a, b)`` of ``1/beta = a + b (P_ref/P_abs)^2`` for the chosen law (also packed by physics/compiled/pack.py).

    ``air_fraction`` (scalar or per-row array) replaces ``f.air_compliance_fraction``
    (the per-actuator variation); the constant law ignores it."""
    return BULK_MODULUS_MODEL.pick(f.bulk_modulus_model, constant=_coeffs_constant, entrained_air=_coeffs_air)(
        f, air_fraction
    )


def _coeffs_constant(f: FluidParams, air_fraction=None):
    return 1.0 / f.bulk_modulus_pa, 0.0


def _coeffs_air(f: FluidParams, air_fraction=None):
    excess = 1.0 / f.bulk_modulus_pa - 1.0 / f.oil_bulk_modulus_pa
    frac = f.air_compliance_fraction if air_fraction is None else air_fraction
    return 1.0 / f.oil_bulk_modulus_pa + (1.0 - frac) * excess, frac * excess


def bulk_modulus(pressure_pa: np.ndarray, f: FluidParams, air_fraction=None) -> np.ndarray:
    """Effective bulk modulus at model pressure ``pressure_pa`` [Pa] (``air_fraction``: see :func:`_coeffs`)."""
    a, b = _coeffs(f, air_fraction)
    p_abs = np.maximum(np.asarray(pressure_pa, float) + f.atmospheric_pressure_pa, MIN_ABS_PRESSURE_PA)
    r = f.reference_abs_pressure_pa / p_abs
    return 1.0 / (a + b * r * r)


def dbulk_modulus(pressure_pa: np.ndarray, f: FluidParams, air_fraction=None) -> np.ndarray:
    """``d beta / dP`` [-]."""
    a, b = _coeffs(f, air_fraction)
    p_raw = np.asarray(pressure_pa, float) + f.atmospheric_pressure_pa
    p_abs = np.maximum(p_raw, MIN_ABS_PRESSURE_PA)
    r = f.reference_abs_pressure_pa / p_abs
    beta = 1.0 / (a + b * r * r)
    return np.where(p_raw > MIN_ABS_PRESSURE_PA, 2.0 * b * beta**2 * r * r / p_abs, 0.0)


def compression_integral(p_from: np.ndarray, p_to: np.ndarray, f: FluidParams, air_fraction=None) -> np.ndarray:
    """``int_{p_from}^{p_to} dP / beta(P)`` [-]: relative volume lost to compression
    (``air_fraction``: see :func:`_coeffs`)."""
    a, b = _coeffs(f, air_fraction)
    atm, ref = f.atmospheric_pressure_pa, f.reference_abs_pressure_pa
    pa0 = np.maximum(np.asarray(p_from, float) + atm, MIN_ABS_PRESSURE_PA)
    pa1 = np.maximum(np.asarray(p_to, float) + atm, MIN_ABS_PRESSURE_PA)
    return a * (pa1 - pa0) + b * ref * ref * (1.0 / pa0 - 1.0 / pa1)


def nozzle_resistance(f: FluidParams, piston_area_m2: float) -> float:
    """Linearised nozzle resistance R_f [Pa s/kg] (paper eqs. 11-12).

    Bernoulli loss ``dP = (rho Q^2/2) [(1 + K_L)/A_o^2 - 1/A_pi^2]`` with ``A_o`` the
    orifice area; with mass flow ``m' = rho Q``, ``R_f = d(dP)/dm' = Q_nom [(1+K_L)/A_o^2 - 1/A_pi^2]``
    frozen at the nominal flow ``Q_nom`` (the paper found the flow dependence negligible).
    Used with ``nozzle_loss_model = "linearized"`` only: the ``"quadratic"`` loss
    (:func:`nozzle_loss_terms`) does not read ``Q_nom``.
    """
    return float(f.nominal_flow_m3_per_s * nozzle_loss_factor(f, piston_area_m2))


def orifice_area(f: FluidParams) -> float:
    """Orifice area ``A_o = pi (d_o / 2)^2`` [m^2]."""
    return math.pi * (0.5 * f.orifice_diameter_m) ** 2


def nozzle_inertance(f: FluidParams) -> float:
    """Volume-flow inertance of the nozzle oil ``I = rho L / A_o`` [kg/m^4] (``P = I dQ/dt``).

    0 with ``nozzle_inertance = "none"`` (the flow is algebraic); with ``"slug"``, ``L`` is
    ``orifice_length_m``.  The model integrates the mass flow, whose inertance is ``I / rho = L / A_o``.
    """
    return NOZZLE_INERTANCE.pick(
        f.nozzle_inertance,
        none=lambda: 0.0,
        slug=lambda: f.density_kg_per_m3 * f.orifice_length_m / orifice_area(f),
    )()


def nozzle_loss_terms(f: FluidParams, piston_area_m2: float) -> tuple[float, float]:
    """``(R_lam [Pa s/kg], K [Pa s^2/kg^2])`` of the quadratic nozzle loss ``dP = R_lam m' + K m'|m'|``.

    ``R_lam = (8 mu L / (pi a^4) + 3 mu / a^3) / rho``: Poiseuille over ``L = orifice_length_m``
    plus Sampson's hole-in-a-wall term (Dagan, Weinbaum & Pfeffer 1982), ``a`` the orifice
    radius, in mass flow; ``K = factor / (2 rho)``, the Bernoulli loss of :func:`nozzle_resistance`
    (so that ``2 K m'_nom = R_f`` at ``m'_nom = rho Q_nom``)."""
    rho, mu, a = f.density_kg_per_m3, f.viscosity_pa_s, 0.5 * f.orifice_diameter_m
    r_lam = (8.0 * mu * f.orifice_length_m / (math.pi * a**4) + 3.0 * mu / a**3) / rho
    return float(r_lam), float(nozzle_loss_factor(f, piston_area_m2) / (2.0 * rho))


def nozzle_flow(dp_pa, r_lam: float, k: float):
    """``(m' [kg/s], dm'/d dP [kg/(s Pa)])`` of the quadratic loss at the pressure drop ``dp_pa``.

    ``m' = 2 dP / (R_lam + sqrt(R_lam^2 + 4 K |dP|))``: the root of ``R_lam m' + K m'|m'| = dP``
    written without the cancellation of ``(-R_lam + sqrt(...)) / (2 K)`` at small ``dP``;
    ``dm'/d dP = 1 / (R_lam + 2 K |m'|)``."""
    dp = np.asarray(dp_pa, float)
    m = 2.0 * dp / (r_lam + np.sqrt(r_lam * r_lam + 4.0 * k * np.abs(dp)))
    return m, 1.0 / (r_lam + 2.0 * k * np.abs(m))
