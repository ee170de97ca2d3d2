"""Small-signal bandwidth study and the ambient / free-air study of ``piezohyd reproduce``."""

from __future__ import annotations

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.studies.reproduce import (
    PROBE_PIN_KG,
    ambient_study,
    bandwidth_study,
    free_air_fraction,
    nozzle_inertance_estimate,
    nozzle_inertance_study,
    response_metrics,
)

FREQS = np.geomspace(10.0, 2e4, 600)


def _second_order(f, f0, zeta):
    r = f / f0
    return 1.0 / (1.0 - r**2 + 2j * zeta * r)


def test_metrics_of_a_second_order_resonance():
    zeta = 0.1
    m = response_metrics(FREQS, _second_order(FREQS, 1000.0, zeta), 1.0)
    assert m["resonance_hz"] == pytest.approx(1000.0 * np.sqrt(1 - 2 * zeta**2), rel=5e-3)
    assert m["peak_db"] == pytest.approx(20 * np.log10(1 / (2 * zeta * np.sqrt(1 - zeta**2))), abs=0.1)
    assert m["minus3db_below_resonance_hz"] is None  # the gain never drops 3 dB before the peak
    assert m["minus3db_above_resonance_hz"] > 1000.0


def test_metrics_find_the_drop_below_a_resonance():
    """A pole at 300 Hz under a resonance at 3 kHz: the -3 dB point is the pole's, below the peak."""
    H = _second_order(FREQS, 3000.0, 0.05) / (1 + 1j * FREQS / 300.0)
    m = response_metrics(FREQS, H, 1.0)
    assert m["minus3db_below_resonance_hz"] == pytest.approx(300.0, rel=0.05)  # the peak lifts it a little
    assert m["minus3db_below_resonance_hz"] < m["resonance_hz"]


@pytest.fixture(scope="module")
def rows():
    return bandwidth_study(FREQS, operating_v=(0.0,))


def _row(rows, name, mass_g):
    return next(r for r in rows if r["set"] == name and r["added_mass_g"] == pytest.approx(mass_g))


def test_calibrated_set_resonance_and_no_drop_before_it(rows):
    r = _row(rows, "calibrated", 0.0)
    assert 3000.0 < r["resonance_hz"] < 4000.0 and r["peak_db"] > 3.0
    assert r["minus3db_below_resonance_hz"] is None and r["min_gain_below_resonance_db"] > -3.0
    assert r["stack_pole_hz"] == pytest.approx(1591.5, rel=1e-3)


def test_paper_set_resonance_near_its_membrane_estimate(rows):
    assert 2400.0 < _row(rows, "paper", 0.0)["resonance_hz"] < 2900.0


def test_probe_pin_puts_the_resonance_near_250_hz(rows):
    for name in ("calibrated", "paper"):
        r0, r1 = _row(rows, name, 0.0), _row(rows, name, PROBE_PIN_KG * 1e3)
        assert 150.0 < r1["resonance_hz"] < 300.0
        assert r1["dc_gain_um_per_v"] == pytest.approx(r0["dc_gain_um_per_v"], rel=1e-6)  # mass has no static effect


def test_nozzle_estimate_reproduces_the_plant_and_adds_a_lower_mode(rows):
    est = nozzle_inertance_estimate(
        pg.load_params("calibrated").replace(stack={"model": "linear"}), lengths_m=(4e-3,), freqs=FREQS
    )
    by = {(r["added_mass_g"], r["orifice_length_mm"]): r for r in est["rows"]}
    # no inertance: the lumped estimate is the plant's linearisation
    assert by[(0.0, 0.0)]["resonance_hz"] == pytest.approx(_row(rows, "calibrated", 0.0)["resonance_hz"], rel=0.02)
    # 4 mm of orifice oil: a new mode below 2 kHz, with the plant's own inertance rho L / A_o
    assert 1000.0 < by[(0.0, 4.0)]["resonances"][0]["hz"] < 2000.0
    assert by[(0.0, 4.0)]["inertance_kg_per_m4"] == pytest.approx(760.0 * 4e-3 / (np.pi * 1.05e-3**2), rel=1e-9)
    # with the 1 g pin the oil's inertance hardly matters
    assert by[(1.0, 4.0)]["resonance_hz"] == pytest.approx(by[(1.0, 0.0)]["resonance_hz"], rel=0.02)


# ------------------------------------------------- the plant with the nozzle inertance (7 states)
@pytest.fixture(scope="module")
def slug_study():
    """nozzle_inertance_study of both sets; the simulated sines for the calibrated set at 4 mm."""
    return {
        name: nozzle_inertance_study(
            pg.load_params(name), freqs=FREQS, check_lengths_m=(4e-3,) if name == "calibrated" else ()
        )
        for name in ("calibrated", "paper")
    }


def _slug_row(study, name, mass_g, length_mm):
    return next(
        r
        for r in study[name]["rows"]
        if r["added_mass_g"] == pytest.approx(mass_g) and r["orifice_length_mm"] == pytest.approx(length_mm)
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["calibrated", "paper"])
@pytest.mark.parametrize("mass_g", [0.0, 1.0])
@pytest.mark.parametrize("length_mm", [0.0, 2.0, 4.0, 7.0])
def test_plant_resonance_matches_the_lumped_estimate(slug_study, name, mass_g, length_mm):
    """The 7-state plant's first resonance against the lumped estimate with the same inertance.

    The issue asked for 15 %; measured 0.2-0.8 % (the estimate neglects the oil's load on the
    stack and linearises the compliances at rest, as the plant's linearisation does), so 2 %."""
    r = _slug_row(slug_study, name, mass_g, length_mm)
    assert r["first_resonance_plant_over_estimate"] == pytest.approx(1.0, abs=0.02)
    assert r["plant"]["resonance_hz"] == pytest.approx(r["estimate"]["resonance_hz"], rel=0.15)
    if length_mm and not mass_g:  # both modes: the oil column's and the membrane's
        assert len(r["plant"]["resonances"]) == 2
        assert r["plant"]["resonances"][1]["hz"] == pytest.approx(r["estimate"]["resonances"][1]["hz"], rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("name, band_hz", [("calibrated", (1000.0, 2200.0)), ("paper", (450.0, 1000.0))])
def test_nozzle_oil_puts_a_mode_below_the_membranes(slug_study, name, band_hz):
    no = _slug_row(slug_study, name, 0.0, 0.0)["plant"]
    f1 = [_slug_row(slug_study, name, 0.0, L)["plant"]["resonances"][0]["hz"] for L in (2.0, 4.0, 7.0)]
    assert f1[0] > f1[1] > f1[2]  # a heavier slug rings lower
    assert all(band_hz[0] < f < band_hz[1] for f in f1), f1
    # ~ 1 / sqrt(L): 2 -> 7 mm lowers it by ~sqrt(3.5) = 1.87
    assert f1[0] / f1[2] == pytest.approx(np.sqrt(3.5), rel=0.1)
    for L in (2.0, 4.0, 7.0):
        r = _slug_row(slug_study, name, 0.0, L)["plant"]
        assert r["resonances"][1]["hz"] > no["resonance_hz"]  # the membrane mode moves up
        assert r["minus3db_below_resonance_hz"] is None  # no drop before the first resonance
        # with the 1 g pin the oil's inertance hardly matters (it moves the pin's resonance by < 1.5 %)
        pin = _slug_row(slug_study, name, 1.0, L)["plant"]
        assert pin["resonance_hz"] == pytest.approx(
            _slug_row(slug_study, name, 1.0, 0.0)["plant"]["resonance_hz"], rel=0.015
        )
    # the slug's inertia keeps the membrane's flow out of the nozzle resistance: the membrane
    # mode loses its damping (calibrated: 0.049 -> 0.0125 / 0.0029 / 0.0011 at 2 / 4 / 7 mm)
    zeta0 = _slug_row(slug_study, name, 0.0, 0.0)["modes"][0]["damping_ratio"]
    zetas = [_slug_row(slug_study, name, 0.0, L)["modes"][1]["damping_ratio"] for L in (2.0, 4.0, 7.0)]
    assert zeta0 > 0.04 and zeta0 > 3 * zetas[0] > 3 * zetas[1] > 3 * zetas[2] > 0.0, (zeta0, zetas)
    cal4 = _slug_row(slug_study, "calibrated", 0.0, 4.0)["plant"]
    assert cal4["gain_1khz_db"] > 2.0  # the pulse band's top end is lifted (-0.7 dB without the slug)


@pytest.mark.slow
def test_simulated_sines_confirm_the_slug_resonance(slug_study):
    """The nonlinear 7-state plant, driven from rest by 10 V sines at 0.9 / 1 / 1.1 times the
    linearised first resonance (4 mm): its gains are the linearisation's (measured within
    0.15 %) and peak at the resonance."""
    checks = _slug_row(slug_study, "calibrated", 0.0, 4.0)["sine_check"]
    assert [round(c["hz"] / checks[1]["hz"], 3) for c in checks] == [0.9, 1.0, 1.1]
    for c in checks:
        assert c["simulated_um_per_v"] == pytest.approx(c["linearised_um_per_v"], rel=0.01)
    g = [c["simulated_um_per_v"] for c in checks]
    assert g[1] > g[0] and g[1] > g[2]


def test_free_air_fraction_of_the_shipped_share():
    f = pg.load_params("calibrated").fluid
    assert f.air_compliance_fraction == 0.1  # the argued default (README: "Ambient pressure")
    # phi = f (1/70 MPa - 1/1150 MPa) * 507 kPa = 0.1 * 1.3416e-8 * 5.07e5: 0.068 % at 507 kPa absolute
    assert free_air_fraction(f) == pytest.approx(6.80e-4, rel=0.01)
    assert free_air_fraction(f, f.reference_abs_pressure_pa / 2) == pytest.approx(2 * free_air_fraction(f))
    assert free_air_fraction(f.__class__(bulk_modulus_model="constant")) == 0.0


def test_ambient_effect_is_the_free_air():
    cal = pg.load_params("calibrated")
    st = ambient_study(cal, [1000.0], dt=2e-3, fractions=(0.0, 0.5), ambients=(0.0, 690e3))
    none, half = st["fractions"]["0"]["ambient"]["690kPa"], st["fractions"]["0.5"]["ambient"]["690kPa"]
    assert abs(none["peak_change_pct"][0]) < 0.01  # constant bulk modulus: no ambient effect at all
    assert half["peak_change_pct"][0] > 3.0
