"""Ogden rubber diaphragm: constitutive law and kinematics (paper eqs. 16-18).

All functions are pure and vectorised: ``x`` is the diaphragm apex displacement [m]
measured from the *unstretched* state, any shape.  Each kinematic variant supplies

* ``pressure(x)``   -- the static pressure difference that holds the membrane at ``x`` [Pa],
* ``dpressure(x)``  -- its derivative [Pa/m],
* ``volume(x)``     -- the volume swept by the membrane from the unstretched state [m^3],
* ``area(x)``       -- the effective area ``dV/dx`` [m^2], and ``darea(x)`` [m].

The equation of motion (see :mod:`piezohyd_gym.physics.model`) is then the virtual-work form

    m_r x'' + c_r x' = A_eff(x) * ((P2 - P0) - P_el(x)),

which for the paper's free sphere (``A_eff = A_r``) is exactly eq. 16 with the exact
elastic force ``F_el = A_r P_ogden(lambda)`` in place of the tangent-stiffness form.

Ogden thin spherical membrane, incompressible, equibiaxial stretch ``lambda``; with the
current thickness ``H / lambda^2`` and curvature ``kappa`` the Laplace law gives

    P = 2 H kappa g(lambda),   g(lambda) = sum_p mu_p (lambda^(alpha_p - 2) - lambda^(-2 alpha_p - 2)).

For the free sphere ``kappa = 1/(lambda R)``, which gives the paper's eq. 17,
``P = (2H/R) sum mu_p (lambda^(alpha_p-3) - lambda^(-2 alpha_p-3))``.

The two clamped kinematics share the shape (a spherical cap of apex height ``h = |x|`` on
the clamping circle of radius R up to the hemisphere, then a hemisphere on a cylindrical
skirt), its volume and area; they differ in the stretch put into the Laplace law:

* ``"clamped_cavity"`` uses the cap's *meridional* arc stretch (``(1+u^2) atan(u)/u``,
  ``u = h/R``; skirt ``pi/2 + (h-R)/R``): its ``A_eff P_el`` is not the gradient of the
  strain energy of the shape, and its ``lambda^2`` is not the shape's area ratio;
* ``"clamped_cavity_energy"`` is the one-parameter Rayleigh-Ritz law of the same shape:
  uniform equibiaxial stretch from incompressibility and the membrane's area,
  ``lambda^2 = A_membrane(h) / (pi R^2)`` (cap ``1 + u^2``, skirt ``2h/R``), strain energy
  ``U = pi R^2 H W(lambda)`` with the Ogden ``W = sum (mu_p/alpha_p)(2 lambda^a + lambda^(-2a) - 3)``,
  and ``P_el = (dU/dh) / (dV/dh)``.  Since ``dW/dlambda = 2 lambda g(lambda)`` this is
  again ``2 H kappa g(lambda)`` with the cap's curvature ``kappa = 2u / (R (1+u^2))``
  (skirt ``1/R``), at the area stretch: the work ``int A_eff P_el dx`` is ``U``
  (``tests/test_membrane_energy.py``, ``docs/design/membrane-law.md``).
"""

from __future__ import annotations

import numpy as np

from piezohyd_gym.physics.choices import KINEMATICS
from piezohyd_gym.physics.params import DiaphragmParams

__all__ = [
    "ogden_g",
    "ogden_dg",
    "ogden_sphere_pressure",
    "ogden_energy",
    "strain_energy",
    "symmetric",
    "pressure",
    "dpressure",
    "volume",
    "area",
    "darea",
    "stretch",
    "rest_branch",
    "polish_rest",
    "MIN_STRETCH",
]

MIN_STRETCH = 0.2  # [-] stretches below this are clamped in the law (the env terminates earlier)


def ogden_g(lam: np.ndarray, mu: tuple[float, ...], alpha: tuple[float, ...]) -> np.ndarray:
    """``g(lambda) = sum mu (lambda^(a-2) - lambda^(-2a-2))`` [Pa]: membrane stress times 1/lambda^2."""
    lam = np.asarray(lam, dtype=float)
    out = np.zeros_like(lam)
    for m, a in zip(mu, alpha):
        out = out + m * (lam ** (a - 2.0) - lam ** (-2.0 * a - 2.0))
    return out


def ogden_dg(lam: np.ndarray, mu: tuple[float, ...], alpha: tuple[float, ...]) -> np.ndarray:
    """Derivative of :func:`ogden_g` with respect to the stretch [Pa]."""
    lam = np.asarray(lam, dtype=float)
    out = np.zeros_like(lam)
    for m, a in zip(mu, alpha):
        out = out + m * ((a - 2.0) * lam ** (a - 3.0) + (2.0 * a + 2.0) * lam ** (-2.0 * a - 3.0))
    return out


def ogden_energy(lam: np.ndarray, mu: tuple[float, ...], alpha: tuple[float, ...]) -> np.ndarray:
    """Ogden strain energy per unit reference volume of the equibiaxial incompressible stretch
    ``lam``: ``W = sum (mu/a)(2 lam^a + lam^(-2a) - 3)`` [J/m^3]; ``dW/dlam = 2 lam g(lam)``.
    A term with ``a = 0`` stores nothing (its limit; it adds nothing to ``g`` either)."""
    lam = np.asarray(lam, dtype=float)
    out = np.zeros_like(lam)
    for m, a in zip(mu, alpha):
        if a != 0.0:
            out = out + (m / a) * (2.0 * lam**a + lam ** (-2.0 * a) - 3.0)
    return out


def ogden_sphere_pressure(lam: np.ndarray, p: DiaphragmParams) -> np.ndarray:
    """Paper eq. 17: inflation pressure of a free Ogden sphere at stretch ``lam`` [Pa]."""
    lam = np.asarray(lam, dtype=float)
    return (2.0 * p.thickness_m / p.radius_m) * ogden_g(lam, p.ogden_mu_pa, p.ogden_alpha) / lam


# --------------------------------------------------------------------------- free sphere
def _fs_lam(x, p):
    return np.maximum(1.0 + x / p.radius_m, MIN_STRETCH)


def _fs_pressure(x, p):
    return ogden_sphere_pressure(_fs_lam(x, p), p)


def _fs_dpressure(x, p):
    lam = _fs_lam(x, p)
    g = ogden_g(lam, p.ogden_mu_pa, p.ogden_alpha)
    dg = ogden_dg(lam, p.ogden_mu_pa, p.ogden_alpha)
    dlam = np.where(1.0 + x / p.radius_m > MIN_STRETCH, 1.0 / p.radius_m, 0.0)
    return (2.0 * p.thickness_m / p.radius_m) * (dg / lam - g / lam**2) * dlam


# ------------------------------------------------------------------ clamped + cylindrical cavity
def _cc_parts(x, p):
    """Stretch, curvature and their x-derivatives for the clamped-cavity kinematics (|x|)."""
    R = p.radius_m
    h = np.abs(x)
    u = np.minimum(h / R, 1.0)
    small = u < 1e-4
    us = np.where(small, 1.0, u)
    at = np.arctan(us)
    lam_cap = np.where(small, 1.0 + 2.0 * u**2 / 3.0, (1.0 + us**2) * at / us)
    dlam_cap = np.where(small, 4.0 * u / 3.0, ((us**2 - 1.0) * at + us) / us**2) / R
    skirt = h > R
    lam = np.where(skirt, 0.5 * np.pi + (h - R) / R, lam_cap)
    dlam = np.where(skirt, 1.0 / R, dlam_cap)
    kap, dkap = _curvature(u, skirt, R)
    return h, lam, dlam, kap, dkap


def _curvature(u, skirt, R):
    """Curvature of the shape and its h-derivative: the cap's ``2u / (R (1+u^2))``, the skirt's 1/R."""
    kap_cap = 2.0 * u / (R * (1.0 + u**2))
    dkap_cap = 2.0 * (1.0 - u**2) / (R**2 * (1.0 + u**2) ** 2)
    return np.where(skirt, 1.0 / R, kap_cap), np.where(skirt, 0.0, dkap_cap)


def _ce_parts(x, p):
    """Stretch, curvature and their x-derivatives (of |x|) of the energy-consistent law:
    the area stretch ``lam = sqrt(1 + u^2)`` on the cap (``dlam/dh = u / (R lam)``, no
    cancellation at h -> 0) and ``sqrt(2h/R)`` on the skirt (``1 / (R lam)``); lam and
    dlam/dh are continuous at the joint (sqrt 2, 1 / (sqrt 2 R))."""
    R = p.radius_m
    h = np.abs(x)
    u = np.minimum(h / R, 1.0)
    skirt = h > R
    lam = np.sqrt(np.where(skirt, 2.0 * h / R, 1.0 + u * u))
    dlam = np.where(skirt, 1.0, u) / (R * lam)
    kap, dkap = _curvature(u, skirt, R)
    return h, lam, dlam, kap, dkap


def _laplace_pressure(parts, x, p):
    _, lam, _, kap, _ = parts
    return np.sign(x) * 2.0 * p.thickness_m * kap * ogden_g(lam, p.ogden_mu_pa, p.ogden_alpha)


def _laplace_dpressure(parts, p):
    _, lam, dlam, kap, dkap = parts
    g = ogden_g(lam, p.ogden_mu_pa, p.ogden_alpha)
    dg = ogden_dg(lam, p.ogden_mu_pa, p.ogden_alpha)
    return 2.0 * p.thickness_m * (dkap * g + kap * dg * dlam)


def _ce_pressure(x, p):
    return _laplace_pressure(_ce_parts(x, p), x, p)


def _ce_dpressure(x, p):
    return _laplace_dpressure(_ce_parts(x, p), p)


def _ce_stretch(x, p):
    return _ce_parts(x, p)[1]


def _cc_pressure(x, p):
    return _laplace_pressure(_cc_parts(x, p), x, p)


def _cc_dpressure(x, p):
    return _laplace_dpressure(_cc_parts(x, p), p)


def _cc_volume(x, p):
    R = p.radius_m
    h = np.abs(x)
    cap = np.pi * h * (3.0 * R**2 + h**2) / 6.0
    sk = 2.0 * np.pi * R**3 / 3.0 + np.pi * R**2 * (h - R)
    return np.sign(x) * np.where(h > R, sk, cap)


def _cc_area(x, p):
    R = p.radius_m
    h = np.abs(x)
    return np.where(h > R, np.pi * R**2, 0.5 * np.pi * (R**2 + h**2))


def _cc_darea(x, p):
    h = np.abs(x)
    return np.where(h > p.radius_m, 0.0, np.pi * x)


# ------------------------------------------------------------------------------ dispatch
# one implementation per value of choices.KINEMATICS (pick refuses a missing or unknown one);
# the two clamped laws share the shape: volume, area and darea are _cc_'s for both
def _fs_stretch(x, p):
    return 1.0 + x / p.radius_m


def _cc_stretch(x, p):
    return _cc_parts(x, p)[1]


def _fs_volume(x, p):
    return p.area_m2 * x


def _fs_area(x, p):
    return np.full_like(x, p.area_m2)


def _fs_darea(x, p):
    return np.zeros_like(x)


def _law(p: DiaphragmParams, **impl):
    return KINEMATICS.pick(p.kinematics, **impl)


def symmetric(kinematics: str) -> bool:
    """Whether the law depends on ``|x|`` (the clamped kinematics: the membrane bulges either
    way, ``pressure`` and ``volume`` odd in x): a stretch bound then applies to ``|x2|``."""
    return KINEMATICS.pick(kinematics, free_sphere=False, clamped_cavity=True, clamped_cavity_energy=True)


def strain_energy(x, p: DiaphragmParams) -> np.ndarray:
    """Strain energy ``pi R^2 H W(lambda(x))`` [J] of the clamped membrane at ``x`` (with the
    stretch of ``p.kinematics``); for ``"clamped_cavity_energy"`` it is the elastic work
    ``int_0^x area * pressure dx``, for ``"clamped_cavity"`` it is not.  ``ValueError`` for
    the free sphere (its model volume ``A_r x`` is not the sphere's)."""
    if not symmetric(p.kinematics):
        raise ValueError(f"strain_energy: [diaphragm] kinematics = {p.kinematics!r} has no clamped shape")
    lam = stretch(x, p)
    return np.pi * p.radius_m**2 * p.thickness_m * ogden_energy(lam, p.ogden_mu_pa, p.ogden_alpha)


def stretch(x, p: DiaphragmParams) -> np.ndarray:
    """Membrane stretch at displacement ``x`` [-]."""
    return _law(p, free_sphere=_fs_stretch, clamped_cavity=_cc_stretch, clamped_cavity_energy=_ce_stretch)(
        np.asarray(x, dtype=float), p
    )


def pressure(x, p: DiaphragmParams) -> np.ndarray:
    """Static pressure difference holding the membrane at displacement ``x`` [Pa]."""
    return _law(p, free_sphere=_fs_pressure, clamped_cavity=_cc_pressure, clamped_cavity_energy=_ce_pressure)(
        np.asarray(x, dtype=float), p
    )


def dpressure(x, p: DiaphragmParams) -> np.ndarray:
    """``d pressure / dx`` [Pa/m]."""
    return _law(p, free_sphere=_fs_dpressure, clamped_cavity=_cc_dpressure, clamped_cavity_energy=_ce_dpressure)(
        np.asarray(x, dtype=float), p
    )


def volume(x, p: DiaphragmParams) -> np.ndarray:
    """Volume swept from the unstretched state [m^3] (paper eq. 15: ``A_r x`` for the sphere)."""
    return _law(p, free_sphere=_fs_volume, clamped_cavity=_cc_volume, clamped_cavity_energy=_cc_volume)(
        np.asarray(x, dtype=float), p
    )


def area(x, p: DiaphragmParams) -> np.ndarray:
    """Effective area ``dV/dx`` [m^2]."""
    return _law(p, free_sphere=_fs_area, clamped_cavity=_cc_area, clamped_cavity_energy=_cc_area)(
        np.asarray(x, dtype=float), p
    )


def darea(x, p: DiaphragmParams) -> np.ndarray:
    """``d area / dx`` [m]."""
    return _law(p, free_sphere=_fs_darea, clamped_cavity=_cc_darea, clamped_cavity_energy=_cc_darea)(
        np.asarray(x, dtype=float), p
    )


def rest_branch(p: DiaphragmParams) -> tuple[np.ndarray, np.ndarray, float]:
    """The monotone branch of the elastic law from 0 up to its first maximum, for rest solves.

    Returns ``(x [m], P_el(x) [Pa], instability pressure [Pa])`` on a grid of 6001 points
    over ``0 .. 6 R`` (``inf`` if the law has no maximum there).
    """
    xs = np.linspace(0.0, 6.0 * p.radius_m, 6001)
    ps = pressure(xs, p)
    dp = np.diff(ps)
    stop = int(np.argmax(dp <= 0)) if np.any(dp <= 0) else len(dp)
    instability = float(ps[stop]) if stop < len(dp) else np.inf
    return xs[: stop + 1], ps[: stop + 1], instability


def polish_rest(x: np.ndarray, net_pa: np.ndarray, p: DiaphragmParams) -> np.ndarray:
    """Newton polish of the rest displacement ``P_el(x) = net_pa`` from ``x`` on a monotone branch."""
    x = np.asarray(x, float)
    for _ in range(30):
        g = pressure(x, p) - net_pa
        dg = dpressure(x, p)
        step = np.where(np.abs(dg) > 0, g / np.where(dg == 0, 1.0, dg), 0.0)
        x = x - step
        if np.all(np.abs(step) < 1e-15):
            break
    return x
