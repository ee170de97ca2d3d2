"""Physics of the actuator model: equilibria, constitutive laws, hysteresis, conservation."""

from __future__ import annotations

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.model import get_plant
from piezohyd_gym.physics.params import DiaphragmParams, HysteresisParams
from piezohyd_gym.physics.stack import hem_grid


def _params(kinematics: str, stack: str = "linear", beta_model: str = "entrained_air"):
    base = pg.load_params("calibrated")
    upd = {"stack": {"model": stack}, "fluid": {"bulk_modulus_model": beta_model}}
    if kinematics == "free_sphere":
        paper = pg.load_params("paper")
        upd["diaphragm"] = {"kinematics": "free_sphere", "ogden_mu_pa": paper.diaphragm.ogden_mu_pa}
    return base.replace(**upd)


@pytest.mark.parametrize("kinematics", ["free_sphere", "clamped_cavity"])
@pytest.mark.parametrize("ambient", [0.0, 690e3])
def test_static_gain_matches_analytic_small_signal(kinematics, ambient):
    """A small held voltage step settles to the analytic quasi-static gain.

    Volume balance: A_pi x1 = A_eff dx2 + V dP / beta, x1 = (c dV - A_pi dP) / k_p,
    dP = P_el'(x2_rest) dx2  =>  dx2/dV = (A_pi c / k_p) / (A_eff + P_el' (A_pi^2 / k_p + V / beta)).
    """
    p = _params(kinematics)
    plant = get_plant(p)
    op = plant.operating_point(ambient, n=1)
    x2r = op.x2_rest_m[0]
    d, s = p.diaphragm, p.stack
    vol = p.fluid.chamber1_volume_m3 + p.fluid.chamber2_volume_m3 + float(dia.volume(x2r, d))
    beta = float(fl.bulk_modulus(op.rest_pa[0], p.fluid))
    dpel = float(dia.dpressure(x2r, d))
    A = s.piston_area_m2
    gain = (A * s.force_per_volt / s.stiffness_n_per_m) / (
        float(dia.area(x2r, d)) + dpel * (A * A / s.stiffness_n_per_m + vol / beta)
    )
    dv = 0.01  # [V]: small enough to stay linear (0.5 V is already 0.4 % off near the instability)
    dt = 2e-5
    v = np.full(2500, dv)  # 50 ms hold
    r = pg.simulate(v, dt, params=p, ambient_pressure=ambient)
    assert r.displacement[-1] / dv == pytest.approx(gain, rel=3e-4)


@pytest.mark.parametrize(
    "lam, expected_kpa",
    [(1.394, 420.7), (1.870, 379.4), (2.133, 420.7), (1.277, 406.0)],
)
def test_ogden_free_sphere_pressure_matches_model_notes(lam, expected_kpa):
    """Landmarks of Fig. 9 quoted in the model notes (max, min, partner, bias stretch)."""
    p = pg.load_params("paper").diaphragm
    assert dia.ogden_sphere_pressure(np.array(lam), p) / 1e3 == pytest.approx(expected_kpa, abs=0.6)


def test_ogden_unstretched_is_stress_free_and_free_sphere_form_is_eq17():
    p = pg.load_params("paper").diaphragm
    assert dia.ogden_sphere_pressure(np.array(1.0), p) == 0.0
    lam = 1.6
    hand = (2 * p.thickness_m / p.radius_m) * sum(
        m * (lam ** (a - 3) - lam ** (-2 * a - 3)) for m, a in zip(p.ogden_mu_pa, p.ogden_alpha)
    )
    x = (lam - 1) * p.radius_m
    assert dia.pressure(np.array(x), p) == pytest.approx(hand, rel=1e-12)


@pytest.mark.parametrize("kinematics", ["free_sphere", "clamped_cavity", "clamped_cavity_energy"])
def test_diaphragm_derivatives_are_consistent(kinematics):
    d = DiaphragmParams(kinematics=kinematics)
    x = np.linspace(-0.5e-3, 3e-3, 37) + 1e-6
    h = 1e-9
    np.testing.assert_allclose(
        (dia.pressure(x + h, d) - dia.pressure(x - h, d)) / (2 * h), dia.dpressure(x, d), rtol=1e-5, atol=1e-2
    )
    np.testing.assert_allclose((dia.volume(x + h, d) - dia.volume(x - h, d)) / (2 * h), dia.area(x, d), rtol=1e-6)
    np.testing.assert_allclose(
        (dia.area(x + h, d) - dia.area(x - h, d)) / (2 * h), dia.darea(x, d), rtol=1e-5, atol=1e-12
    )


def test_clamped_cavity_law_is_monotone_and_free_sphere_snaps():
    x = np.linspace(1e-6, 3e-3, 3000)
    assert np.all(np.diff(dia.pressure(x, pg.load_params("calibrated").diaphragm)) > 0)
    assert np.any(np.diff(dia.pressure(x, pg.load_params("paper").diaphragm)) < 0)


# ----------------------------------------------------------------------------- hysteresis
def _cycle(g, fields, state):
    out = []
    for e in fields:
        state = g.relay_target(np.array([e]), state)
        out.append(g.polarization(np.array([e]), state)[0])
    return np.array(out), state


def test_hem_poled_start():
    g = hem_grid(HysteresisParams())
    s = g.poled_state(1)
    p0 = g.polarization(np.zeros(1), s)[0]
    assert p0 > 0.5 * HysteresisParams().remanent_polarization_c_per_m2  # positively poled
    # a zero field leaves the poled state unchanged
    np.testing.assert_array_equal(g.relay_target(np.zeros(1), s), s)


@pytest.mark.parametrize("emax", [4e6, 8e6])
def test_hem_major_loop_closes(emax):
    """After one full +-E_max cycle the loop is closed: every later cycle retraces it."""
    g = hem_grid(HysteresisParams())
    loop = np.r_[np.linspace(emax, -emax, 400), np.linspace(-emax, emax, 400)]
    _, s = _cycle(g, np.linspace(0, emax, 100), g.poled_state(1))
    _, s = _cycle(g, loop, s)
    p2, s = _cycle(g, loop, s)
    p3, _ = _cycle(g, loop, s)
    np.testing.assert_array_equal(p3, p2)
    assert p2[-1] == pytest.approx(p2[0], abs=1e-15)  # closed
    # the loop has area: descending branch above the ascending one at E = 0
    down0 = np.interp(0.0, loop[:400][::-1], p2[:400][::-1])
    up0 = np.interp(0.0, loop[400:], p2[400:])
    assert down0 - up0 > 0.1 * HysteresisParams().remanent_polarization_c_per_m2


def test_hem_saturated_major_loop_is_point_symmetric():
    g = hem_grid(HysteresisParams())
    emax = 200e6  # beyond every coercive node: fully saturated
    loop = np.r_[np.linspace(emax, -emax, 4001), np.linspace(-emax, emax, 4001)]
    _, s = _cycle(g, [emax], g.poled_state(1))
    p, _ = _cycle(g, loop, s)
    down = np.interp(1e6, loop[:4001][::-1], p[:4001][::-1])
    up = np.interp(-1e6, loop[4001:], p[4001:])
    assert down == pytest.approx(-up, abs=1e-9)


def test_hem_return_point_memory():
    g = hem_grid(HysteresisParams())
    s = g.poled_state(1)
    e_a, e_b = 1.8e6, 0.6e6
    pa, s = _cycle(g, np.linspace(0, e_a, 50), s)
    before = pa[-1]
    _, s = _cycle(g, np.linspace(e_a, e_b, 50), s)  # inner reversal
    pr, s = _cycle(g, np.linspace(e_b, e_a, 50), s)
    assert pr[-1] == pytest.approx(before, abs=1e-14)  # back at E_a: same polarization
    pc, _ = _cycle(g, np.linspace(e_a, 2.5e6, 20), s)  # and it continues the outer branch
    pd, _ = _cycle(g, np.linspace(0, 2.5e6, 70), g.poled_state(1))
    assert pc[-1] == pytest.approx(pd[-1], abs=1e-14)


def test_hem_minor_loop_under_unipolar_drive_has_area():
    g = hem_grid(pg.load_params("calibrated").hysteresis)
    up, s = _cycle(g, np.linspace(0, 2e6, 41), g.poled_state(1))
    down, _ = _cycle(g, np.linspace(2e6, 0, 41), s)
    assert np.max(down[::-1] - up) > 0.05 * (up[-1] - up[0])
    assert down[-1] == pytest.approx(up[0], abs=1e-14)  # back to the poled state at 0 V


# ---------------------------------------------------------------------------- conservation
def test_volume_balance_in_incompressible_limit():
    """With a near-rigid oil, the piston's swept volume reappears at the diaphragm."""
    p = pg.load_params("calibrated").replace(
        fluid={"bulk_modulus_model": "constant", "bulk_modulus_pa": 1e14, "oil_bulk_modulus_pa": 1e14},
        stack={"model": "linear"},
    )
    dt = 1e-4
    t = np.arange(400) * dt
    v = 5.0 * (1 - np.cos(2 * np.pi * 25 * t))  # small: stays on the stiff part of the law
    r = pg.simulate(v, dt, params=p)
    plant = get_plant(p)
    x2r = plant.operating_point(0.0, n=1).x2_rest_m[0]
    swept = p.stack.piston_area_m2 * r.piston_displacement
    taken = dia.volume(r.diaphragm_position, p.diaphragm) - dia.volume(x2r, p.diaphragm)
    assert np.max(np.abs(swept)) > 1e-11
    np.testing.assert_allclose(taken, swept, atol=1e-4 * np.max(np.abs(swept)))


def test_rest_state_is_an_equilibrium():
    plant = get_plant(None)
    from piezohyd_gym.physics.model import rhs

    for amb in (0.0, 207e3, 690e3):
        op = plant.operating_point(amb, n=1)
        f = rhs(plant, op, plant.rest_state(op), np.zeros(1))
        assert np.max(np.abs(f)) < 1e-6


def test_ambient_pressure_changes_the_plant_when_bias_tracks_it():
    dt = 1e-4
    t = np.arange(int(0.5 / dt)) * dt
    v = 600 * np.sin(np.pi * t / 0.5) ** 2
    lo = pg.simulate(v, dt, ambient_pressure=0.0).displacement.max()
    hi = pg.simulate(v, dt, ambient_pressure=690e3).displacement.max()
    assert hi / lo - 1 > 0.01  # stiffer oil at higher absolute pressure: more stroke (+1.8 % at 600 V, f = 0.1)
    same = pg.load_params().replace(fluid={"bulk_modulus_model": "constant"})
    lo_c = pg.simulate(v, dt, params=same, ambient_pressure=0.0).displacement.max()
    hi_c = pg.simulate(v, dt, params=same, ambient_pressure=690e3).displacement.max()
    assert hi_c == pytest.approx(lo_c, rel=1e-9)  # no air law + tracking bias: no effect


# ------------------------------------------------------------------ choices at dispatch sites
def _corrupt(section, field, value):
    """A copy of ``section`` whose ``field`` is ``value``, bypassing validation."""
    import copy

    out = copy.copy(section)
    object.__setattr__(out, field, value)
    return out


def test_numpy_dispatch_refuses_an_unknown_choice():
    """Each site that reads a choice raises for a value outside its table (no ``else:``)."""
    from piezohyd_gym.physics import choices as ch
    from piezohyd_gym.physics.model import Plant

    p = pg.load_params()
    d = _corrupt(p.diaphragm, "kinematics", "hinged")
    for fn in (dia.pressure, dia.dpressure, dia.volume, dia.area, dia.darea, dia.stretch):
        with pytest.raises(
            ValueError,
            match=r"^\[diaphragm\] kinematics must be one of \('free_sphere', 'clamped_cavity', 'clamped_cavity_energy'\), got 'hinged'$",
        ):
            fn(np.zeros(2), d)
    f = _corrupt(p.fluid, "bulk_modulus_model", "polytropic")
    with pytest.raises(
        ValueError, match=r"^\[fluid\] bulk_modulus_model must be one of \('constant', 'entrained_air'\)"
    ):
        fl.bulk_modulus(np.zeros(2), f)
    import copy

    bad = copy.copy(p)
    object.__setattr__(bad, "stack", _corrupt(p.stack, "model", "electrostrictive"))
    with pytest.raises(ValueError, match=r"^\[stack\] model must be one of \('linear', 'ferroelectric'\)"):
        Plant(bad)
    plant = Plant(p)
    plant.params = copy.copy(p)
    object.__setattr__(plant.params, "operating", _corrupt(p.operating, "bias_mode", "gauge"))
    with pytest.raises(ValueError, match=r"^\[operating\] bias_mode must be one of \('tracks_ambient', 'absolute'\)"):
        plant.operating_point(0.0, n=1)
    with pytest.raises(NotImplementedError, match="dispatch site implements"):
        ch.KINEMATICS.pick("free_sphere", free_sphere=1)  # a site that forgot a value
