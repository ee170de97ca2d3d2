"""The energy-consistent membrane law ``[diaphragm] kinematics = "clamped_cavity_energy"``.

Held against hand formulas of the assumed shape (a spherical cap of apex height h on the
clamping circle of radius R up to the hemisphere, then a hemisphere on a cylindrical
skirt), not against the code's own internals: the work of the law's force is the strain
energy of the shape (and is not for the older ``"clamped_cavity"`` law, whose defect the
ratios below document), the stretch is the shape's area stretch, the derivative is the
finite difference, and the law runs in every combination of the other choices.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import quad

import piezohyd_gym as pg
from piezohyd_gym.physics import choices as ch
from piezohyd_gym.physics import core
from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics.model import Plant
from piezohyd_gym.physics.params import DiaphragmParams

BASE = pg.load_params("calibrated").diaphragm
R = BASE.radius_m
H = BASE.thickness_m


def _d(kinematics: str) -> DiaphragmParams:
    return pg.load_params("calibrated").replace(diaphragm={"kinematics": kinematics}).diaphragm


NEW, OLD = _d("clamped_cavity_energy"), _d("clamped_cavity")


def _w(lam, d):
    """Ogden strain energy per reference volume, by hand: sum (mu/a)(2 lam^a + lam^-2a - 3)."""
    return sum((m / a) * (2.0 * lam**a + lam ** (-2.0 * a) - 3.0) for m, a in zip(d.ogden_mu_pa, d.ogden_alpha))


def _dw(lam, d):
    """dW/dlam by hand: sum 2 mu (lam^(a-1) - lam^(-2a-1))."""
    return sum(2.0 * m * (lam ** (a - 1.0) - lam ** (-2.0 * a - 1.0)) for m, a in zip(d.ogden_mu_pa, d.ogden_alpha))


def _area_ratio(h):
    """The membrane's area over pi R^2: cap pi (R^2 + h^2), hemisphere + skirt 2 pi R h."""
    h = np.abs(h)
    return np.where(h > R, 2.0 * np.pi * R * h, np.pi * (R**2 + h**2)) / (np.pi * R**2)


def _old_stretch_and_slope(h):
    """The old law's meridional stretch and d lam / dh (cap: (1+u^2) atan(u)/u; skirt pi/2 + (h-R)/R)."""
    u = h / R
    if u > 1.0:
        return 0.5 * np.pi + u - 1.0, 1.0 / R
    return (1.0 + u * u) * np.arctan(u) / u, ((u * u - 1.0) * np.arctan(u) + u) / (u * u * R)


def _work(d, x):
    """int_0^x A_eff P_el dx (adaptive quadrature; the cap/skirt joint as a break point)."""
    pts = [s * R for s in (-1.0, 1.0) if min(0.0, x) < s * R < max(0.0, x)]
    return quad(lambda s: float(dia.area(s, d) * dia.pressure(s, d)), 0.0, x, points=pts or None, limit=200)[0]


# ---------------------------------------------------------------------------- (a) energy
@pytest.mark.parametrize("u", [0.05, 0.3, 0.7, 1.0, 1.2, 1.8, 2.5, -0.4, -1.0, -2.0])
def test_the_work_of_the_force_is_the_strain_energy_of_the_shape(u):
    x = u * R
    energy = np.pi * R**2 * H * _w(np.sqrt(_area_ratio(x)), NEW)
    assert _work(NEW, x) == pytest.approx(energy, rel=1e-8)
    assert float(dia.strain_energy(x, NEW)) == pytest.approx(energy, rel=1e-12)


@pytest.mark.parametrize("u", [1e-3, 0.3, 1.0, 1.5, 2.4, -1.0])
def test_the_force_is_the_gradient_of_the_energy(u):
    """dU/dx / (A_eff P_el) = 1 with dU/dx = pi R^2 H W'(lam) dlam/dh by hand, lam^2 = area ratio."""
    h = abs(u) * R
    lam = np.sqrt(_area_ratio(h))
    dlam = (h / R**2 if h <= R else 1.0 / R) / lam  # d(lam^2)/dh / (2 lam)
    du = np.pi * R**2 * H * _dw(lam, NEW) * dlam
    force = float(dia.area(u * R, NEW) * dia.pressure(u * R, NEW))
    assert np.sign(force) == np.sign(u)
    assert du / abs(force) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize(
    "u, ratio",
    [
        (1e-3, 4.0 / 3.0),  # small deflection: the arc stretch's strain 2u^2/3 against the area's u^2/2
        (1.0, np.pi / 2),  # the hemisphere: the ratio is the old stretch pi/2 itself
        (1.0 + (2.0 - np.pi / 2), 2.0),  # on the skirt the ratio is the old stretch, 2.0 ...
        (1.0 + (2.9 - np.pi / 2), 2.9),  # ... to 2.9 (the review's figures)
    ],
)
def test_the_old_clamped_cavity_law_is_not_the_gradient_of_its_energy(u, ratio):
    """The defect the new law removes: for "clamped_cavity" dU/dx of the energy of its own
    stretch, divided by its force A_eff P_el, is 1.33 at small deflection, pi/2 = 1.57 at the
    hemisphere and 2.0-2.9 on the skirt (issue 24, item 5)."""
    lam, dlam = _old_stretch_and_slope(u * R)
    du = np.pi * R**2 * H * _dw(lam, OLD) * dlam
    force = float(dia.area(u * R, OLD) * dia.pressure(u * R, OLD))
    assert du / force == pytest.approx(ratio, rel=2e-6)


@pytest.mark.parametrize("u, work_over_energy", [(0.3, 0.739), (1.0, 0.671), (2.0, 0.487), (-1.0, 0.671)])
def test_the_old_law_fails_the_energy_check(u, work_over_energy):
    """The check that the new law passes fails for the old one: its work is a third less
    than the strain energy of its stretch at the hemisphere, half on the skirt."""
    x = u * R
    energy = float(dia.strain_energy(x, OLD))  # pi R^2 H W(lam) with the old (meridional) stretch
    assert energy == pytest.approx(np.pi * R**2 * H * _w(_old_stretch_and_slope(abs(x))[0], OLD), rel=1e-12)
    assert _work(OLD, x) / energy == pytest.approx(work_over_energy, abs=1e-3)


def test_strain_energy_refuses_the_free_sphere():
    with pytest.raises(ValueError, match=r"^strain_energy: \[diaphragm\] kinematics = 'free_sphere' has no clamped"):
        dia.strain_energy(1e-4, _d("free_sphere"))


# ----------------------------------------------------------- (b) incompressibility / area
def test_stretch_squared_is_the_area_ratio_of_the_shape():
    x = np.r_[np.linspace(-3.0, 3.0, 601), 1.0, -1.0, 1.0 + 1e-12, 1.0 - 1e-12] * R
    lam = dia.stretch(x, NEW)
    np.testing.assert_allclose(lam**2, _area_ratio(x), rtol=1e-14)
    # incompressible: the membrane's current volume (area x thickness H / lam^2) is the reference pi R^2 H
    np.testing.assert_allclose(np.pi * R**2 * _area_ratio(x) * H / lam**2, np.pi * R**2 * H, rtol=1e-14)
    assert dia.stretch(np.array(R), NEW) == pytest.approx(np.sqrt(2.0), rel=1e-15)  # hemisphere: area 2 pi R^2
    # the old law's stretch is not the area's: 2.47 against 2.0 at the hemisphere
    assert float(dia.stretch(np.array(R), OLD)) ** 2 == pytest.approx(np.pi**2 / 4, rel=1e-12)


def test_the_shape_volume_and_area_are_the_old_laws():
    """Only the stretch changed: volume, A_eff and dA/dx are the clamped cavity's."""
    x = np.linspace(-3.0, 3.0, 121) * R
    for fn in (dia.volume, dia.area, dia.darea):
        np.testing.assert_array_equal(fn(x, NEW), fn(x, OLD))


def test_small_deflection_law_is_the_ritz_cubic():
    """P ~ 12 mu0 H u^3 / R (mu0 = sum mu a / 2 the shear modulus) at small u; the old law 16."""
    mu0 = 0.5 * sum(m * a for m, a in zip(NEW.ogden_mu_pa, NEW.ogden_alpha))
    u = 1e-3
    assert float(dia.pressure(u * R, NEW)) == pytest.approx(12.0 * mu0 * H * u**3 / R, rel=1e-4)
    assert float(dia.pressure(u * R, OLD)) == pytest.approx(16.0 * mu0 * H * u**3 / R, rel=1e-4)
    assert float(dia.pressure(0.0, NEW)) == 0.0 and float(dia.dpressure(0.0, NEW)) == 0.0


# ----------------------------------------------------------------------- (c) derivative
@pytest.mark.parametrize(
    "d", [NEW, DiaphragmParams(kinematics="clamped_cavity_energy")], ids=["calibrated", "paper moduli"]
)
def test_dpressure_matches_finite_differences(d):
    x = np.r_[np.linspace(-3.0, 3.0, 241) + 1.3e-3, 1e-5, -1e-5, 1e-3, 0.999, 1.001, -0.999, -1.001] * R
    e = 1e-7 * R
    fd = (dia.pressure(x + e, d) - dia.pressure(x - e, d)) / (2 * e)
    np.testing.assert_allclose(dia.dpressure(x, d), fd, rtol=2e-6, atol=1e-6 * float(np.max(np.abs(fd))))
    assert np.all(dia.dpressure(x, d) > 0)  # the calibrated moduli: monotone over 3 R either way


def test_law_and_slope_are_continuous_at_the_cap_skirt_joint():
    lo, hi = R * (1.0 - 1e-12), R * (1.0 + 1e-12)
    for fn in (dia.stretch, dia.pressure, dia.dpressure):
        a, b = float(fn(np.array(lo), NEW)), float(fn(np.array(hi), NEW))
        assert b == pytest.approx(a, rel=1e-9), fn.__name__
    assert float(dia.dpressure(np.array(R), NEW)) == pytest.approx(float(dia.dpressure(np.array(-R), NEW)), rel=1e-15)


def test_symmetric_names_the_clamped_kinematics():
    assert [dia.symmetric(k) for k in ch.KINEMATICS.values] == [False, True, True]
    with pytest.raises(ValueError, match=r"^\[diaphragm\] kinematics must be one of .*, got 'hinged'$"):
        dia.symmetric("hinged")


# ------------------------------------------------------------- (d) every combination
OTHER = list(
    itertools.product(
        ch.STACK_MODEL.values, ch.BULK_MODULUS_MODEL.values, ch.NOZZLE_INERTANCE.values, ch.BIAS_MODE.values
    )
)


@pytest.mark.parametrize("stack, bulk, nozzle, bias_mode", OTHER)
def test_the_new_law_runs_with_every_other_choice(monkeypatch, stack, bulk, nozzle, bias_mode):
    """A rest state and a finite 1 kHz burst on the NumPy reference, with each combination of
    the other switches (the compiled kernels: tests/test_compiled_*_vs_*.py, which run every
    kinematics)."""
    p = pg.load_params("calibrated").replace(
        stack={"model": stack},
        diaphragm={"kinematics": "clamped_cavity_energy"},
        fluid={"bulk_modulus_model": bulk, "nozzle_inertance": nozzle},
        operating={"bias_mode": bias_mode},
    )
    monkeypatch.setattr(core, "BACKEND", "numpy")
    dt = 2e-5
    t = np.arange(60) * dt
    v = 400.0 * (1.0 - np.cos(2.0 * np.pi * 1e3 * t))
    r = pg.simulate(v, dt, params=p)
    assert np.all(np.isfinite(r.displacement)) and np.ptp(r.displacement) > 1e-5
    plant = Plant(p)
    op = plant.operating_point(0.0, n=1)
    x2 = float(op.x2_rest_m[0])
    assert 0.0 < x2 and float(dia.pressure(np.array(x2), p.diaphragm)) == pytest.approx(
        p.operating.bias_pressure_pa, rel=1e-9
    )


def test_ogden_energy_of_a_zero_exponent_term_is_its_limit():
    lam = np.array([1.0, 1.3, 2.0])
    np.testing.assert_array_equal(dia.ogden_energy(lam, (1e5,), (0.0,)), 0.0)
    # the a -> 0 limit of (mu/a)(2 lam^a + lam^-2a - 3) = 3 mu a ln(lam)^2 + ... is 0
    assert np.all(np.abs(dia.ogden_energy(lam, (1e5,), (1e-6,))) < 1.0)  # 3 mu a ln(lam)^2
    assert np.all(dia.ogden_g(lam, (1e5,), (0.0,)) == 0.0)


@pytest.mark.parametrize("kinematics", ["clamped_cavity", "clamped_cavity_energy"])
def test_the_env_bounds_the_stretch_of_an_inward_bulge_too(kinematics):
    """Both clamped laws bulge either way: the env's over_stretch check reads |x2|."""
    from piezohyd_gym.envs import functional as F
    from piezohyd_gym.envs.config import EnvConfig
    from piezohyd_gym.physics.model import load_params as _load

    cfg = EnvConfig(params=_load("calibrated").replace(diaphragm={"kinematics": kinematics}))
    p = F.make_params(cfg, 2)
    x = np.zeros((2, 6))
    x[:, 2] = x[:, 3] = 406e3
    x[:, 4] = [-1.01 * p.x2_limit_m, -0.99 * p.x2_limit_m]
    flags = F.check_limits(cfg, p.plant, x, p.x2_limit_m, None)
    assert list(flags["over_stretch"]) == [True, False]
