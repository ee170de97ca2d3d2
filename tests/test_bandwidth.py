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
    est = nozzle_inertance_estimate(pg.load_params("calibrated").replace(stack={"model": "linear"}),
                                    lengths_m=(4e-3,), freqs=FREQS)
    by = {(r["added_mass_g"], r["orifice_length_mm"]): r for r in est["rows"]}
    # no inertance: the lumped estimate is the plant's linearisation
    assert by[(0.0, 0.0)]["resonance_hz"] == pytest.approx(_row(rows, "calibrated", 0.0)["resonance_hz"], rel=0.02)
    # 4 mm of orifice oil: a new mode below 2 kHz
    assert 1000.0 < by[(0.0, 4.0)]["resonances"][0]["hz"] < 2000.0
    # with the 1 g pin the oil's inertance hardly matters
    assert by[(1.0, 4.0)]["resonance_hz"] == pytest.approx(by[(1.0, 0.0)]["resonance_hz"], rel=0.02)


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
