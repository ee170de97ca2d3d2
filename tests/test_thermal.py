"""The temperature model (physics/thermal.py), its parameter section and the study's tables."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezohyd_gym.physics import thermal as th
from piezohyd_gym.physics.model import load_params
from piezohyd_gym.physics.params import ActuatorParams, ThermalParams
from piezohyd_gym.physics.statics import quasi_static_peaks
from piezohyd_gym.studies import thermal as study

TP = ThermalParams()


def _loss(tp, volts):
    """Total loss [J] of a sampled voltage path, stepping loss_energy along it."""
    mem, total = th.LossMemory.start([volts[0]]), 0.0
    for a, b in zip(volts[:-1], volts[1:]):
        e, mem = th.loss_energy(tp, np.array([a]), np.array([b]), mem)
        assert e[0] >= -1e-18  # never a gain
        total += float(e[0])
    return total


@pytest.mark.parametrize("shape", ["sine", "pulse", "triangle"])
@pytest.mark.parametrize("upp", [200.0, 1000.0])
def test_loss_per_cycle_is_the_datasheet_rule(shape, upp):
    cycles, n = 5, 400
    ph = np.linspace(0.0, cycles, cycles * n + 1)
    if shape == "sine":
        v = 0.5 * upp * (1.0 - np.cos(2 * np.pi * ph))
    elif shape == "pulse":
        v = np.where((ph % 1.0) < 0.5, 0.0, upp)
    else:
        v = upp * (1.0 - np.abs(2.0 * (ph % 1.0) - 1.0))
    per_cycle = _loss(TP, v) / cycles
    rule = th.mean_loss_power(TP, 1.0, upp)  # [J per cycle] at 1 Hz
    assert per_cycle == pytest.approx(rule, rel=2e-3)


def test_a_minor_loop_costs_its_own_share():
    big = np.r_[np.linspace(0, 1000, 101), np.linspace(1000, 0, 101)[1:]]
    minor = np.r_[np.linspace(0, 600, 61), np.linspace(600, 500, 11)[1:], np.linspace(500, 1000, 51)[1:]]
    minor = np.r_[minor, np.linspace(1000, 0, 101)[1:]]
    k = 0.125 * math.pi * TP.loss_tangent * TP.stack_capacitance_f
    extra = _loss(TP, minor) - _loss(TP, big)
    # the excursion 600 -> 500 -> 600 is a loop of 100 V: two half cycles of 100 V
    assert extra == pytest.approx(2 * k * 100.0**2, rel=1e-6)


def test_no_step_no_loss_and_the_memory_is_kept():
    mem = th.LossMemory.start([0.0, 9.0])
    _, mem = th.loss_energy(TP, np.array([0.0, 9.0]), np.array([5.0, 5.0]), mem)
    e, after = th.loss_energy(TP, np.array([5.0, 5.0]), np.array([5.0, 5.0]), mem)
    assert np.all(e == 0.0)
    assert list(after.direction) == [1.0, -1.0] and list(after.count) == list(mem.count)


def test_rows_are_independent_and_deep_nesting_is_bounded():
    rng = np.random.default_rng(0)
    paths = np.cumsum(rng.normal(0.0, 30.0, (3, 400)), axis=1)
    mem = th.LossMemory.start(paths[:, 0], depth=4)
    total = np.zeros(3)
    for k in range(399):
        e, mem = th.loss_energy(TP, paths[:, k], paths[:, k + 1], mem)
        assert np.all(e >= -1e-15) and np.all(mem.count <= 4)
        total += e
    for r in range(3):
        m1 = th.LossMemory.start([paths[r, 0]], depth=4)
        t1 = 0.0
        for k in range(399):
            e1, m1 = th.loss_energy(TP, paths[r, k : k + 1], paths[r, k + 1 : k + 2], m1)
            t1 += float(e1[0])
        assert t1 == pytest.approx(total[r], rel=1e-12)


def test_network_step_is_exact_and_reaches_the_steady_state():
    power = 7.0
    coarse = th.network(TP, 1.0)
    fine = th.network(TP, 1e-3)
    a = np.zeros((1, 2))
    b = np.zeros((1, 2))
    for _ in range(50):
        a = th.advance_temperatures(coarse, a, np.array([power]))
    for _ in range(50_000):
        b = th.advance_temperatures(fine, b, np.array([power]))
    np.testing.assert_allclose(a, b, rtol=1e-9)
    long = th.network(TP, 1e5)
    s = th.advance_temperatures(long, np.zeros((1, 2)), np.array([power]))
    gsb, gba = TP.stack_body_conductance_w_per_k, TP.body_ambient_conductance_w_per_k
    np.testing.assert_allclose(s[0], [power * (1 / gsb + 1 / gba), power / gba], rtol=1e-9)
    # the surroundings' temperature is followed with no loss
    amb = th.advance_temperatures(long, np.zeros((1, 2)), np.array([0.0]), np.array([3.0]))
    np.testing.assert_allclose(amb[0], [3.0, 3.0], rtol=1e-9)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.inf, "1"])
def test_network_refuses_a_bad_step(dt):
    with pytest.raises(ValueError, match="dt_s must be a finite number > 0"):
        th.network(TP, dt)


def test_the_check_valve_ratchet():
    tmin = np.array(0.0)
    path = [0.5, 1.0, -2.0, -1.0, 0.0, -3.0]
    want_exp = [0.5, 1.0, 0.0, 1.0, 2.0, 0.0]
    want_min = [0.0, 0.0, -2.0, -2.0, -2.0, -3.0]
    for t, we, wm in zip(path, want_exp, want_min):
        exp, tmin = th.ratchet(t, tmin)
        assert float(exp) == we and float(tmin) == wm


def test_thermal_volume_and_pressure_rise():
    p = load_params()
    vol = th.oil_volume_m3(p)
    assert float(th.thermal_volume(p, 2.0)) == pytest.approx(2.0 * (1.34e-3 - 6.9e-5) * vol)
    rise = th.pressure_rise(p, np.array([406e3]), 0.1)
    from piezohyd_gym.physics.fluid import bulk_modulus

    assert float(rise[0]) == pytest.approx(float(bulk_modulus(406e3, p.fluid)) * p.thermal.net_expansion_per_k * 0.1)


def test_scaled_params():
    p = load_params()
    assert th.scaled_params(p, 0.0) is p
    q = th.scaled_params(p, 10.0)
    assert q.diaphragm.ogden_mu_pa[0] == pytest.approx(p.diaphragm.ogden_mu_pa[0] * (1 + 10 * 3.4e-3))
    assert q.hysteresis.force_coeff_n_m2_per_c == pytest.approx(p.hysteresis.force_coeff_n_m2_per_c * 1.02)
    assert q.hysteresis.coercive_field_v_per_m == pytest.approx(p.hysteresis.coercive_field_v_per_m * 0.97)
    with pytest.raises(ValueError, match=r"\[thermal\] coercive_field_per_k = -0.003 gives a factor"):
        th.scaled_params(p, 400.0)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"loss_tangent": -0.1}, r"\[thermal\] loss_tangent"),
        ({"model": "hot"}, r"\[thermal\] model must be one of \('off', 'lumped'\)"),
        ({"housing_expansion_per_k": 2e-3}, "housing_expansion_per_k must not exceed oil_expansion_per_k"),
        ({"stack_heat_capacity_j_per_k": 0.0}, r"\[thermal\] stack_heat_capacity_j_per_k"),
    ],
)
def test_bad_thermal_values_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        load_params().replace(thermal=kw)


def test_the_thermal_section_is_neutral_in_the_fingerprint_while_off():
    p = load_params()
    assert "thermal" not in p.fingerprint_repr()
    on = p.replace(thermal={"model": "lumped"})
    assert "ThermalParams(model='lumped'" in on.fingerprint_repr()
    # off, its values are not read: they do not move the fingerprint either
    assert p.replace(thermal={"loss_tangent": 0.2}).fingerprint_repr() == p.fingerprint_repr()


def test_a_file_without_the_thermal_section_is_refused_by_name(tmp_path):
    p = load_params()
    d = p.to_dict()
    d.pop("thermal")
    with pytest.raises(ValueError, match=r"section \[thermal\] missing in <dict>"):
        ActuatorParams.from_dict(d)


def test_extra_volume_in_the_quasi_static_balance():
    p = load_params()
    f = np.array([0.0, 2000.0])
    assert np.array_equal(quasi_static_peaks(p, f), quasi_static_peaks(p, f, extra_volume_m3=0.0))
    up = quasi_static_peaks(p, f, extra_volume_m3=2e-9)
    assert np.all(up > quasi_static_peaks(p, f))
    with pytest.raises(ValueError, match="extra_volume_m3 must be >= 0"):
        quasi_static_peaks(p, f, extra_volume_m3=-1e-9)


def test_study_rest_shift_and_band():
    p = load_params()
    shifts = [study.rest_shift(p, t) for t in (0.0, 0.1, 0.5, 1.0)]
    assert abs(shifts[0]) < 1e-15
    assert np.all(np.diff(shifts) > 0)
    band = study.band_temperature(p)
    assert study.rest_shift(p, band) == pytest.approx(100e-6, abs=1e-9)
    # cooling is refilled: only the moduli move the rest (a few um per K, not ~100)
    assert abs(study.rest_shift(p, -1.0)) < 5e-6


def test_study_heating_matches_the_closed_forms():
    p = load_params()
    h = study.heating(p, 1000.0, 1000.0, band_k=0.5, dt_s=0.05, duration_s=60.0)
    assert h["power_w"] == pytest.approx(0.25 * math.pi * 0.05 * 1000.0 * 0.75e-6 * 1000.0**2)
    assert h["stack_rate_k_per_s"] == pytest.approx(h["power_w"] / 18.0)
    assert 0 < h["band_time_s"] < 60.0


# ------------------------------------------------------------------ the warm rest state
def _warm(seat, theta, tmin, ambient=(0.0, 300e3, 0.0, 0.0)):
    from piezohyd_gym.physics.model import get_plant

    plant = get_plant("calibrated")
    op = plant.operating_point(np.array(ambient), seat=seat)
    return plant, op, *th.warm_rest(plant, op, np.array(theta), np.array(tmin))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("with_seat", [False, True])
def test_the_dynamic_model_stays_at_the_warm_rest(backend, with_seat):
    from piezohyd_gym.physics.core import CoreState, advance
    from piezohyd_gym.physics.valve import SeatParams

    plant, op, warm, x = _warm(SeatParams() if with_seat else None, [1.0, 1.0, -2.0, 0.5], [0.0, 0.0, -2.0, -1.0])
    assert np.array_equal(warm.x2_rest_m, op.x2_rest_m)  # the seat and the read-out stay
    hyst = plant.hem.poled_state(4, warm.variation.coercive_field_scale)
    st = CoreState(x=x, hysterons=hyst, voltage_v=np.zeros(4), force_n=np.zeros(4))
    for _ in range(100):
        st = advance(plant, warm, st, np.zeros(4), 2e-5, backend=backend)
    assert np.max(np.abs(st.x[:, 4] - x[:, 4])) < 1e-12  # [m]
    assert np.max(np.abs(st.x[:, 3] - x[:, 3])) < 1e-3  # [Pa]
    shift = x[:, 4] - op.x2_rest_m
    assert shift[0] == pytest.approx(study.rest_shift(plant.params, 1.0), rel=5e-3)
    assert shift[2] == pytest.approx(study.rest_shift(plant.params, -2.0), rel=1e-9)
    # refilled at -1 K and warmed to +0.5 K: 1.5 K of sealed expansion, more than 1 K's
    assert shift[3] > shift[0]


def test_the_reference_temperature_gives_the_rest_state():
    plant, op, warm, x = _warm(None, [0.0, 0.0], [0.0, 0.0], ambient=(0.0, 500e3))
    np.testing.assert_allclose(x, plant.rest_state(op), rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize(
    "theta,tmin,match",
    [
        ([1.0], [2.0], "theta_min_k must not exceed theta_k"),
        ([np.nan], [0.0], "theta_k and theta_min_k must be finite"),
        ([9.0], [0.0], "pushes the apex onto the seat at rest"),
    ],
)
def test_warm_rest_refuses(theta, tmin, match):
    from piezohyd_gym.physics.valve import SeatParams

    with pytest.raises(ValueError, match=match):
        _warm(SeatParams(), theta, tmin, ambient=(0.0,))
