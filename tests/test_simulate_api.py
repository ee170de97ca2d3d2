"""The open-loop API, the parameter files, calibration against Table 2, and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics.choices import PARAM_CHOICES
from piezohyd_gym.physics.params import ActuatorParams, FluidParams, StackParams
from piezohyd_gym.studies.calibration import load_table2, peak_response


def test_simulate_shapes_and_fields():
    v = np.linspace(0, 300, 50)
    r = pg.simulate(v, 2e-5)
    for name in (
        "t",
        "displacement",
        "diaphragm_position",
        "piston_displacement",
        "pressure1",
        "pressure2",
        "stack_force",
        "polarization",
    ):
        assert getattr(r, name).shape == (50,), name
    assert r.t[1] - r.t[0] == pytest.approx(2e-5)
    rb = pg.simulate(np.stack([v, v]), 2e-5)
    assert rb.displacement.shape == (2, 50)
    assert pg.simulate(v, 2e-5, params=pg.load_params().replace(stack={"model": "linear"})).polarization is None


def test_batch_is_identical_to_one_by_one():
    dt = 2e-5
    t = np.arange(300) * dt
    V = np.stack([800 * np.sin(2 * np.pi * 300 * t) ** 2, 400 * (t > 2e-3), 1000 * t / t[-1]])
    amb = np.array([0.0, 300e3, 690e3])
    rb = pg.simulate(V, dt, ambient_pressure=amb)
    for i in range(3):
        ri = pg.simulate(V[i], dt, ambient_pressure=amb[i])
        np.testing.assert_allclose(rb.displacement[i], ri.displacement, rtol=0, atol=1e-15)
        np.testing.assert_allclose(rb.pressure1[i], ri.pressure1, rtol=1e-14)


def test_default_params_are_the_calibrated_set():
    assert pg.load_params() == pg.load_params("calibrated")
    assert {"calibrated", "paper", "paper_refit", "uncalibrated"} <= set(pg.available_params())


def test_params_round_trip(tmp_path):
    p = pg.load_params()
    pg.save_params(p, tmp_path / "x.toml")
    assert pg.load_params(tmp_path / "x.toml") == p


def test_calibrated_model_reproduces_table2_within_5_percent():
    """The calibration goal: one parameter set, one bias, four voltages within 5 %."""
    tb = load_table2()
    p = pg.load_params("calibrated")
    out = peak_response(p, tb.voltage_v, dt=1e-4)
    err = out["diaphragm"] / tb.diaphragm_m - 1
    assert np.all(np.abs(err) < 0.05), err
    amp = out["diaphragm"] / out["free"]
    assert np.all(np.diff(amp) < 0), amp  # amplification rises as voltage falls
    assert len({p.operating.bias_pressure_pa}) == 1


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "voltage, match",
    [
        (np.array([0.0, np.nan, 1.0]), "voltage contains NaN values"),
        (np.array([0.0, np.inf]), "voltage contains infinite values"),
        (np.zeros((2, 3, 4)), r"voltage must have shape \(T,\) or \(N, T\), got shape \(2, 3, 4\)"),
        (np.zeros(0), "voltage must not be empty"),
    ],
)
def test_bad_voltage_is_refused(voltage, match):
    with pytest.raises(ValueError, match=match):
        pg.simulate(voltage, 1e-5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": -1.0}, "dt must be a positive finite number of seconds"),
        ({"dt": float("nan")}, "dt must be a positive finite number of seconds"),
        ({"dt": 1e-5, "substeps": 0}, "substeps must be an integer >= 1"),
        ({"dt": 1e-5, "method": "rk4"}, r"method must be one of \('trbdf2', .*\), got 'rk4'"),
        ({"dt": 1e-5, "ambient_pressure": np.zeros(3)}, r"ambient_pressure must be a scalar or have shape \(1,\)"),
        ({"dt": 1e-5, "ambient_pressure": float("nan")}, "ambient_pressure must be finite"),
        ({"dt": 1e-5, "params": "nonexistent"}, "unknown parameter set 'nonexistent'"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pg.simulate(np.zeros(3), **kwargs)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: FluidParams(chamber1_volume_m3=-1e-6), r"^\[fluid\] chamber1_volume_m3 must be > 0, got -1e-06$"),
        (lambda: FluidParams(chamber2_volume_m3=0.0), r"^\[fluid\] chamber2_volume_m3 must be > 0, got 0.0$"),
        (lambda: StackParams(mass_kg=float("nan")), r"^\[stack\] mass_kg must be finite, got nan$"),
        (
            lambda: StackParams(model="quadratic"),
            r"\[stack\] model must be one of \('linear', 'ferroelectric'\), got 'quadratic'",
        ),
        (
            lambda: FluidParams(air_compliance_fraction=1.5),
            r"^\[fluid\] air_compliance_fraction must be in \[0, 1\], got 1.5$",
        ),
    ],
)
def test_impossible_parameters_are_refused(build, match):
    with pytest.raises(ValueError, match=match):
        build()


@pytest.mark.parametrize("choice", PARAM_CHOICES, ids=lambda c: c.key)
def test_unknown_choice_is_refused_with_the_allowed_values(choice):
    klass = type(getattr(ActuatorParams(), choice.section))
    with pytest.raises(ValueError) as err:
        klass(**{choice.field: "bogus"})
    assert str(err.value) == f"[{choice.section}] {choice.field} must be one of {choice.values}, got 'bogus'"
    for value in choice.values:  # and every value of the table is accepted
        assert getattr(klass(**{choice.field: value}), choice.field) == value


def test_unknown_config_key_is_refused(tmp_path):
    good = pg.load_params().to_dict()
    bad = dict(good)
    bad["fluid"] = dict(good["fluid"], chamber_volume_m3=1e-6)
    with pytest.raises(
        ValueError, match=r"^unknown key \[fluid\] chamber_volume_m3 in <dict>; the keys of \[fluid\] are"
    ):
        ActuatorParams.from_dict(bad)
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[pump]\nrate = 1.0\n')
    with pytest.raises(ValueError, match=r"^unknown section \[pump\] in .*bad.toml; the sections are"):
        pg.load_params(path)
    path.write_text('extends = "calibrated"\n[fluid]\nchamber1_volume_m3 = "big"\n')
    with pytest.raises(ValueError, match=r"^\[fluid\] chamber1_volume_m3 must be a number, got 'big' in .*bad.toml$"):
        pg.load_params(path)
    with pytest.raises(ValueError, match=r"^unknown key \[fluid\] volume; the keys of \[fluid\] are"):
        pg.load_params().replace(fluid={"volume": 1.0})


def test_bias_above_instability_is_refused():
    p = pg.load_params("paper").replace(operating={"bias_pressure_pa": 450e3})
    with pytest.raises(ValueError, match="at or above the instability pressure"):
        pg.simulate(np.zeros(2), 1e-5, params=p)


def test_params_are_frozen():
    p = pg.load_params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.fluid.chamber1_volume_m3 = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("dt", [np.float32(2e-5), np.float64(2e-5), np.float16(2e-5), 2e-5])
@pytest.mark.parametrize("substeps", [np.int64(2), np.int32(2), np.uint8(2), 2])
def test_numpy_scalars_are_accepted_for_dt_and_substeps(dt, substeps):
    r = pg.simulate(np.linspace(0.0, 300.0, 5), dt, substeps=substeps)
    ref = pg.simulate(np.linspace(0.0, 300.0, 5), float(dt), substeps=2)
    np.testing.assert_array_equal(r.displacement, ref.displacement)
    assert r.t.dtype == np.float64 and r.t[1] == float(dt)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": True}, r"^dt must be a positive finite number of seconds, got True$"),
        ({"dt": np.float32("nan")}, r"^dt must be a positive finite number of seconds, got np.float32\(nan\)$"),
        ({"dt": 10**400}, r"^dt must be a positive finite number of seconds"),
        ({"dt": "2e-5"}, r"^dt must be a positive finite number of seconds, got '2e-5'$"),
        ({"dt": 2e-5, "substeps": True}, r"^substeps must be an integer >= 1, got True$"),
        ({"dt": 2e-5, "substeps": np.float64(2.0)}, r"^substeps must be an integer >= 1, got np.float64\(2.0\)$"),
        ({"dt": 2e-5, "substeps": np.int64(0)}, r"^substeps must be an integer >= 1, got np.int64\(0\)$"),
    ],
)
def test_bad_dt_and_substeps_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pg.simulate(np.zeros(3), **kwargs)
