"""Physical bounds: simulate refuses inputs outside the documented range and stops a diverged run."""

from __future__ import annotations

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics.bounds import (
    MAX_AMBIENT_PA,
    STATE_BOUND_NAMES,
    OutOfRangeWarning,
    SimulationDiverged,
    state_violations,
    voltage_range_v,
)
from piezohyd_gym.physics.model import get_plant

DT = 2e-5


def _ramp(v_end: float, n: int = 50) -> np.ndarray:
    return np.linspace(0.0, v_end, n)


def _paper_printed_constants():
    """The paper's printed nozzle constants: V20 = 0.01 mL, R_f = 8.8e3 Pa s/m^3 (per volume flow)."""
    p = pg.load_params("paper")
    f = p.fluid
    a_o = np.pi * (0.5 * f.orifice_diameter_m) ** 2
    k = (1 + f.loss_coefficient) / a_o**2 - 1 / p.stack.piston_area_m2**2
    r_f_mass = 8.8e3 / f.density_kg_per_m3  # [Pa s/kg] the model's mass-flow resistance
    return p.replace(fluid={"chamber2_volume_m3": 1e-8, "nominal_flow_m3_per_s": r_f_mass / k})


def test_rated_voltage_range_of_the_shipped_sets():
    for name in pg.available_params():
        lo, hi = voltage_range_v(pg.load_params(name))
        assert lo == pytest.approx(-200.0) and hi == pytest.approx(1200.0)


@pytest.mark.parametrize(
    "voltage, ambient, message",
    [
        (_ramp(-5000.0), 0.0, r"voltage -5000 V is outside the stack's rated range \[-200, 1200\] V"),
        (_ramp(1e5), 0.0, r"voltage 100000 V is outside the stack's rated range \[-200, 1200\] V"),
        (_ramp(500.0), 1e12, r"ambient_pressure 1e\+12 Pa is outside the model's range \[0, 2e\+06\] Pa"),
        (_ramp(500.0), -50e3, r"ambient_pressure -50000 Pa is outside the model's range \[0, 2e\+06\] Pa"),
    ],
)
def test_inputs_outside_the_documented_range_are_refused_by_name(voltage, ambient, message):
    with pytest.raises(ValueError, match=message + r".*pass allow_out_of_range=True"):
        pg.simulate(voltage, DT, ambient_pressure=ambient)


def test_out_of_range_inputs_run_when_allowed():
    with pytest.warns(OutOfRangeWarning, match=r"^voltage 1300 V is outside .*; simulated anyway"):
        r = pg.simulate(_ramp(1300.0), DT, allow_out_of_range=True)
    assert np.isfinite(r.displacement).all()
    with pytest.warns(OutOfRangeWarning, match=r"^ambient_pressure 2\.2e\+06 Pa is outside .*; simulated anyway"):
        r = pg.simulate(_ramp(500.0), DT, ambient_pressure=MAX_AMBIENT_PA * 1.1, allow_out_of_range=True)
    assert np.isfinite(r.displacement).all()


def test_below_vacuum_is_refused_even_when_allowed():
    with pytest.raises(ValueError, match=r"ambient_pressure -1e\+06 Pa is below vacuum \(-101325 Pa\)"):
        pg.simulate(_ramp(500.0), DT, ambient_pressure=-1e6, allow_out_of_range=True)


def test_a_diverging_run_is_stopped_by_the_state_bounds_not_returned():
    """The paper's printed constants diverge at h = 10 us while staying finite (1e10 m and more)."""
    p = _paper_printed_constants()
    dt = 1e-5
    t = np.arange(2000) * dt
    v = 500.0 * (1 - np.cos(2 * np.pi * 50 * t))
    with pytest.raises(
        SimulationDiverged,
        match=r"the simulation diverged at t = .* s \(sample \d+\) in actuator 0: "
        r".*The integrator \(trbdf2, step h = dt/substeps = 1e-05 s\) is too coarse",
    ):
        pg.simulate(v, dt, params=p)
    # the advice is true: ten substeps (h = 1 us) integrate the same drive within the bounds
    r = pg.simulate(v, dt, params=p, substeps=10)
    assert np.abs(r.displacement).max() < 2e-3


def test_simulation_diverged_is_a_floating_point_error():
    assert issubclass(SimulationDiverged, FloatingPointError)


@pytest.mark.parametrize("name", STATE_BOUND_NAMES)
def test_each_state_bound_trips_on_its_own(name):
    plant = get_plant(None)
    op = plant.operating_point(np.zeros(2), n=2)
    x = plant.rest_state(op)
    assert not any(v.any() for v in state_violations(plant, op, x).values())
    bad = x.copy()
    atm = plant.params.fluid.atmospheric_pressure_pa
    if name == "stretch":
        bad[1, 4] = 1.0  # 1 m of diaphragm travel
    elif name == "piston":
        bad[1, 0] = 1e-3  # 1 mm of a 22 mm stack
    elif name == "vacuum":
        bad[1, 2] = -atm - 1.0
    elif name == "pressure":
        bad[1, 3] = 200e6
    else:
        bad[1, 5] = np.nan
    v = state_violations(plant, op, bad)
    assert v[name].tolist() == [False, True]
    assert [k for k in STATE_BOUND_NAMES if v[k].any()] == [name]


def test_a_rest_pressure_below_vacuum_is_refused_at_load(tmp_path):
    """Found by the Hypothesis test of parameter files: a bias of -406 kPa put the rest state below vacuum."""
    p = tmp_path / "neg_bias.toml"
    p.write_text('extends = "calibrated"\n[operating]\nbias_pressure_pa = -406e3\n')
    with pytest.raises(
        ValueError,
        match=r"\[operating\] bias_pressure_pa = -406000.0 \(tracks_ambient\) leaves no rest "
        r"state .*internal rest pressure -406000 Pa .* is at or below vacuum \(-101325 Pa\)",
    ):
        pg.load_params(p)


def test_the_env_terminates_a_diverging_integration_by_name():
    """The paper's printed constants at h = 20 us: the env ends the episode, naming the limit."""
    import gymnasium as gym

    env = gym.make(
        "PiezoHydraulic-v0",
        params=_paper_printed_constants(),
        substeps=1,
        ambient_pressure=0.0,
        max_voltage_step_v=140.0,
    )
    env.reset(seed=0)
    for k in range(1000):
        obs, r, term, trunc, info = env.step(np.ones(1, np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(r)
        if term or trunc:
            break
    assert term and info["violations"], (k, info)
    assert set(info["violations"]) <= {"over_stretch", "cavitation", "over_pressure", "piston_travel", "non_finite"}
    x = env.unwrapped.state.core.x
    assert np.abs(x[:, 4]).max() < 1.0  # stopped long before 1e92 m


def test_piston_travel_and_hysteron_limits_of_the_env():
    from piezohyd_gym.envs.config import EnvConfig
    from piezohyd_gym.envs.functional import check_limits

    cfg = EnvConfig()
    plant = get_plant(cfg.params)
    op = plant.operating_point(np.zeros(3), n=3)
    x = plant.rest_state(op)
    x[1, 0] = 0.5e-3  # 0.5 mm piston travel on a 22 mm stack: beyond 1 %
    h = plant.hem.poled_state(3)
    h[2, 0] = np.nan
    flags = check_limits(cfg, plant, x, hysterons=h)
    assert flags["piston_travel"].tolist() == [False, True, False]
    assert flags["non_finite"].tolist() == [False, False, True]
