"""The membrane's damping options: the rubber's loss factor, the oil's added mass and the
quadratic nozzle loss (docs/design/damping.md).  Off by default: the paper's model."""

from __future__ import annotations

import math

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.core import advance, initial_state
from piezohyd_gym.physics.integrators import STATE_SCALE
from piezohyd_gym.physics.model import MN, P1, P2, Plant, rhs_jac
from piezohyd_gym.physics.params import save_params
from piezohyd_gym.studies.damping import case_params, membrane_mode

RUBBER = {"rubber_loss_factor": 0.3}
MASS = {"oil_added_mass_coefficient": 8.0 / 3.0}
QUAD = {"nozzle_loss_model": "quadratic"}
#: name -> (diaphragm, fluid) replacements
OPTIONS = {
    "default": ({}, {}),
    "rubber": (RUBBER, {}),
    "mass": (MASS, {}),
    "quadratic": ({}, QUAD),
    "all": ({**RUBBER, **MASS}, QUAD),
}


def _params(option, inertance="none"):
    dia, fluid = OPTIONS[option]
    return pg.load_params().replace(diaphragm=dia, fluid={**fluid, "nozzle_inertance": inertance})


# ------------------------------------------------------------------------------ defaults
def test_defaults_are_the_papers_model():
    p = pg.load_params()
    d, f = p.diaphragm, p.fluid
    assert (d.rubber_loss_factor, d.oil_added_mass_coefficient, f.nozzle_loss_model) == (0.0, 0.0, "linearized")
    plant = Plant(p)
    op = plant.operating_point(np.array([0.0, 300e3]), n=2, variation={"damping_scale": np.array([1.0, 1.7])})
    assert plant.m_r == d.mass_kg and plant.m_oil == 0.0
    assert not plant.quadratic_loss and (plant.r_lam, plant.k_q) == (0.0, 0.0)
    np.testing.assert_array_equal(plant.membrane_damping(op), plant.c_r * op.variation.damping_scale)
    np.testing.assert_array_equal(plant.rubber_damping(op), 0.0)


def test_fingerprint_of_the_shipped_sets_is_unchanged_and_the_options_enter_it():
    p = pg.load_params()
    fp = p.fingerprint_repr()
    for name in ("nozzle_loss_model", "rubber_loss", "oil_added_mass", "orifice_length_m"):
        assert name not in fp
    for dia, fluid, names in (
        (RUBBER, {}, ("rubber_loss_factor=0.3", "rubber_loss_reference_hz=3000.0")),
        (MASS, {}, ("oil_added_mass_coefficient=2.666",)),
        ({}, QUAD, ("nozzle_loss_model='quadratic'", "orifice_length_m=0.004")),  # the laminar term reads it
    ):
        fq = p.replace(diaphragm=dia, fluid=fluid).fingerprint_repr()
        assert fq != fp and all(n in fq for n in names), fq
    a = p.replace(fluid={**QUAD, "orifice_length_m": 2e-3}).fingerprint_repr()
    assert a != p.replace(fluid=QUAD).fingerprint_repr()


@pytest.mark.parametrize("key", ["nozzle_loss_model", "rubber_loss_factor", "oil_added_mass_coefficient"])
def test_a_file_without_a_new_key_is_refused_by_name(tmp_path, key):
    """Parameter files are complete (no silent fallback): the shipped files carry the new keys."""
    p = pg.load_params().replace(diaphragm={**RUBBER, **MASS}, fluid=QUAD)
    save_params(p, tmp_path / "full.toml")
    assert pg.load_params(tmp_path / "full.toml") == p
    text = (tmp_path / "full.toml").read_text()
    short = "\n".join(ln for ln in text.splitlines() if ln.split(" = ")[0] != key)
    (tmp_path / "short.toml").write_text(short + "\n")
    with pytest.raises(ValueError, match=rf"\] {key} missing in"):
        pg.load_params(tmp_path / "short.toml")


@pytest.mark.parametrize(
    "section, values, match",
    [
        ("diaphragm", {"rubber_loss_factor": -0.1}, r"^\[diaphragm\] rubber_loss_factor must be >= 0, got -0.1"),
        ("diaphragm", {"rubber_loss_factor": 3.0}, r"^\[diaphragm\] rubber_loss_factor must be <= 2"),
        ("diaphragm", {"rubber_loss_reference_hz": 0.0}, r"^\[diaphragm\] rubber_loss_reference_hz must be > 0"),
        (
            "diaphragm",
            {"oil_added_mass_coefficient": float("nan")},
            r"^\[diaphragm\] oil_added_mass_coefficient must be finite",
        ),
        ("diaphragm", {"oil_added_mass_coefficient": -1.0}, r"^\[diaphragm\] oil_added_mass_coefficient must be >= 0"),
        ("fluid", {"nozzle_loss_model": "cubic"}, r"^\[fluid\] nozzle_loss_model must be one of \('linearized', "),
        (
            "fluid",
            {"nozzle_loss_model": "quadratic", "viscosity_pa_s": 0.0},
            r'^\[fluid\] viscosity_pa_s must be > 0 with \[fluid\] nozzle_loss_model = "quadratic"',
        ),
    ],
)
def test_bad_values_are_named(section, values, match):
    with pytest.raises(ValueError, match=match):
        pg.load_params().replace(**{section: values})


# -------------------------------------------------------------------- each term's effect
def test_the_oil_added_mass_is_the_disks_and_lowers_the_membrane_mode():
    p = _params("mass")
    plant = Plant(p)
    R = p.diaphragm.radius_m
    assert plant.m_oil == pytest.approx(8.0 / 3.0 * 760.0 * R**3, rel=1e-12)
    assert plant.m_oil == pytest.approx(3.96e-6, rel=1e-3) and plant.m_r == plant.m_oil + p.diaphragm.mass_kg
    f0 = membrane_mode(case_params("as today"))["hz"]
    f1 = membrane_mode(case_params("+ oil added mass 8/3"))["hz"]
    # lower, by about the mass ratio's square root (the oil's compliances share the mode)
    assert 0.7 < f1 / f0 < 0.8 and f1 / f0 == pytest.approx(math.sqrt(p.diaphragm.mass_kg / plant.m_r), abs=0.03)


def test_the_rubber_damper_is_eta_k_over_omega_at_the_rest_point():
    p = _params("rubber")
    plant = Plant(p)
    op = plant.operating_point(np.array([0.0, 600e3]), n=2, variation={"ogden_modulus_scale": np.array([1.0, 0.8])})
    k = plant.membrane_stiffness(op)
    assert np.all(k > 1e3)  # the stable branch
    np.testing.assert_allclose(plant.rubber_damping(op), 0.3 * k / (2 * np.pi * 3000.0), rtol=1e-15)
    # the damper adds to c_r, both scaled per row
    op2 = plant.operating_point(0.0, n=1, variation={"damping_scale": 2.0})
    assert plant.membrane_damping(op2)[0] == pytest.approx(2.0 * (plant.c_r + plant.rubber_damping(op2)[0]))


@pytest.mark.parametrize("inertance", ["none", "slug"])
def test_the_damping_ratio_rises_with_the_loss_factor(inertance):
    z = [
        membrane_mode(case_params(c, inertance)) for c in ("as today", "+ rubber loss eta 0.1", "+ rubber loss eta 0.3")
    ]
    assert z[0]["damping_ratio"] < z[1]["damping_ratio"] < z[2]["damping_ratio"]
    assert z[2]["damping_ratio"] > 0.1  # from 0.05 (none) / 0.003 (slug)
    assert z[2]["hz"] == pytest.approx(z[0]["hz"], rel=0.02)  # the frequency barely moves


def test_the_membrane_damping_goes_into_the_equation_of_motion():
    plant0, plant1 = Plant(_params("default")), Plant(_params("rubber"))
    op0, op1 = plant0.operating_point(0.0, n=1), plant1.operating_point(0.0, n=1)
    x = plant0.rest_state(op0)
    x[:, 5] = 0.1  # [m/s]
    d = (rhs_jac(plant0, op0, x, np.zeros(1), False)[0] - rhs_jac(plant1, op1, x, np.zeros(1), False)[0])[0, 5]
    assert d == pytest.approx(0.1 * plant1.rubber_damping(op1)[0] / plant0.m_r, rel=1e-9)


# --------------------------------------------------------------------- the quadratic loss
def test_the_quadratic_loss_is_linearized_rf_at_q_nom_and_laminar_at_zero_flow():
    f = pg.load_params().fluid
    a_pi = pg.load_params().stack.piston_area_m2
    r_f = fl.nozzle_resistance(f, a_pi)
    r_lam, k = fl.nozzle_loss_terms(f, a_pi)
    m_nom = f.density_kg_per_m3 * f.nominal_flow_m3_per_s
    assert 2.0 * k * m_nom == pytest.approx(r_f, rel=1e-12)  # the Bernoulli part's tangent
    dp_nom = r_lam * m_nom + k * m_nom**2
    m, g = fl.nozzle_flow(np.array([dp_nom, -dp_nom, 0.0]), r_lam, k)
    np.testing.assert_allclose(m, [m_nom, -m_nom, 0.0], rtol=1e-12)
    np.testing.assert_allclose(1.0 / g, [r_lam + r_f, r_lam + r_f, r_lam], rtol=1e-12)
    # the laminar term: Poiseuille over the orifice length plus Sampson's hole, in mass flow
    a, mu, L = 0.5 * f.orifice_diameter_m, f.viscosity_pa_s, f.orifice_length_m
    assert r_lam == pytest.approx((8 * mu * L / (np.pi * a**4) + 3 * mu / a**3) / 760.0, rel=1e-12)
    assert 1e-3 < r_lam / r_f < 1e-2


def test_the_flow_inverts_the_loss_without_cancellation():
    r_lam, k = fl.nozzle_loss_terms(pg.load_params().fluid, pg.load_params().stack.piston_area_m2)
    dp = np.r_[-np.geomspace(1e-12, 1e7, 40), 0.0, np.geomspace(1e-12, 1e7, 40)]
    m, g = fl.nozzle_flow(dp, r_lam, k)
    np.testing.assert_allclose(r_lam * m + k * m * np.abs(m), dp, rtol=1e-13, atol=0.0)
    small = np.abs(dp) < 1e-6  # the laminar limit and its first correction, no 0/0
    series = dp[small] / r_lam * (1.0 - k * np.abs(dp[small]) / r_lam**2)
    np.testing.assert_allclose(m[small], series, rtol=1e-11)
    h = np.where(dp != 0.0, 1e-6 * np.abs(dp), 1e-9)  # within one side of the kink of |dP| at 0
    fd = (fl.nozzle_flow(dp + h, r_lam, k)[0] - fl.nozzle_flow(dp - h, r_lam, k)[0]) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_the_slug_with_the_quadratic_loss_settles_on_the_algebraic_flow():
    plant = Plant(_params("quadratic", "slug"))
    op = plant.operating_point(0.0, n=1)
    x = plant.rest_state(op)
    x[:, P1] += 2e4
    m, _ = fl.nozzle_flow(2e4, plant.r_lam, plant.k_q)
    x[:, MN] = m
    f, _ = rhs_jac(plant, op, x, np.zeros(1), False)
    assert abs(f[0, MN]) <= 1e-9 * plant.inv_l_n * 2e4


# -------------------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("inertance", ["none", "slug"])
@pytest.mark.parametrize("option", OPTIONS)
def test_jacobian_matches_finite_differences(option, inertance):
    plant = Plant(_params(option, inertance))
    op = plant.operating_point(np.array([0.0, 300e3]), n=2, variation={"ogden_modulus_scale": np.array([1.0, 1.1])})
    sc = np.r_[STATE_SCALE, 1e-3][: plant.nx]
    rng = np.random.default_rng(len(option) + plant.nx)
    x = plant.rest_state(op) + 0.1 * rng.normal(size=(2, plant.nx)) * sc
    x[1, P1] = x[1, P2] + 50.0  # and one row at a small pressure drop: the laminar end of the quadratic law
    F = np.array([100.0, 300.0])
    _, J = rhs_jac(plant, op, x, F)
    Jn = np.empty_like(J)
    for j in range(plant.nx):
        h = 1e-6 * sc[j]
        xp, xm = x.copy(), x.copy()
        xp[:, j] += h
        xm[:, j] -= h
        Jn[:, :, j] = (rhs_jac(plant, op, xp, F, False)[0] - rhs_jac(plant, op, xm, F, False)[0]) / (2 * h)
    # in the state scaling, against each row's largest entry
    Js, Jns = J * sc[None, None, :], Jn * sc[None, None, :]
    tol = 1e-6 * np.abs(Js).max(axis=2, keepdims=True)
    assert np.all(np.abs(Js - Jns) <= tol), np.abs(Js - Jns).max()


@pytest.mark.parametrize("option", ["quadratic", "all"])
def test_the_slug_and_the_options_run_on_numpy(option):
    """The 7-state plant with the options through the integrator (NumPy path only)."""
    plant = Plant(_params(option, "slug"))
    op = plant.operating_point(0.0, n=2)
    st = initial_state(plant, op)
    for _ in range(50):
        st = advance(plant, op, st, np.array([300.0, 800.0]), 2e-5, 2, backend="numpy")
    assert np.all(np.isfinite(st.x)) and np.all(st.x[:, MN] > 0)


# ------------------------------------------------------------------------------ the study
def test_study_reproduces_the_bandwidth_page_today():
    """The study's "as today" rows are the bandwidth page's: 3566 Hz without the slug, and
    with it the membrane mode at 4.1 kHz ringing ~13 ms (damping ratio 0.003)."""
    from piezohyd_gym.studies.damping import linear_row

    r = linear_row(case_params("as today"))
    assert r["resonance_hz"] == pytest.approx(3566.0, rel=2e-3)
    assert r["mode"]["damping_ratio"] == pytest.approx(0.049, abs=0.002)
    s = linear_row(case_params("as today", "slug"))
    assert s["mode"]["hz"] == pytest.approx(4103.0, rel=2e-3) and 11.0 < s["mode"]["ringing_ms"] < 15.0
    assert s["resonance_hz"] == pytest.approx(1530.0, rel=5e-3)  # the oil column's, below


def test_simulated_sine_matches_the_linearisation_for_the_linear_nozzle():
    from piezohyd_gym.studies.damping import linear_row, sine_response

    p = case_params("+ rubber loss eta 0.1")
    (s,) = sine_response(p, 10.0, freqs=(1000.0,), t_end=20e-3, rise=4e-3, fit=10e-3)
    r = linear_row(p)
    assert s["gain_db"] == pytest.approx(r["gain_1khz_db"], abs=0.05)
    assert s["phase_deg"] == pytest.approx(r["phase_1khz_deg"], abs=0.5)
