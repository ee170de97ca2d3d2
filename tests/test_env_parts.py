"""Pure pieces of the environment layer: valve, targets, config, action map, reward."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.envs import config as cf
from piezohyd_gym.envs import functional as fn
from piezohyd_gym.envs import targets as tg
from piezohyd_gym.physics.valve import closing_range, valve_gap, valve_opening


# ------------------------------------------------------------------------------ valve
@pytest.mark.parametrize(
    "disp_um, expected",
    [(-100.0, 1.0), (0.0, 1.0), (900.0, 1.0), (950.0, 0.5), (975.0, 0.25), (1000.0, 0.0), (1500.0, 0.0)],
)
def test_valve_default_geometry(disp_um, expected):
    assert valve_opening(disp_um * 1e-6) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("d_jet, gap", [(400e-6, 1e-3), (200e-6, 0.5e-3), (1e-3, 2e-3)])
def test_valve_geometry_configurable(d_jet, gap):
    start, shut = closing_range(d_jet, gap)
    assert start == pytest.approx(gap - d_jet / 4) and shut == gap
    assert valve_opening(start, d_jet, gap) == pytest.approx(1.0)
    assert valve_opening(0.5 * (start + shut), d_jet, gap) == pytest.approx(0.5)
    assert valve_opening(shut, d_jet, gap) == 0.0
    x = np.linspace(-1e-3, 3e-3, 401)
    o = valve_opening(x, d_jet, gap)
    assert np.all((o >= 0) & (o <= 1)) and np.all(np.diff(o) <= 0)  # monotone closing
    np.testing.assert_allclose(valve_gap(x, gap), gap - x)


# ---------------------------------------------------------------------------- targets
def test_pulse_train_reproducible_and_in_range():
    cfg = tg.TargetConfig()
    a, ta = tg.generate_targets(np.random.default_rng(5), 3000, 2e-5, cfg)
    b, tb = tg.generate_targets(np.random.default_rng(5), 3000, 2e-5, cfg)
    np.testing.assert_array_equal(a, b)
    assert ta == tb
    assert 100.0 <= ta.frequency_hz <= 1000.0 and 0.2 <= ta.duty <= 0.8
    assert 0.0 <= ta.low <= 0.4 and 0.6 <= ta.high <= 1.0 and 0.02 <= ta.edge_fraction <= 0.2
    assert a.min() >= ta.low - 1e-12 and a.max() <= ta.high + 1e-12
    # the draws do not depend on the length: a prefix of a longer episode
    c, _ = tg.generate_targets(np.random.default_rng(5), 100, 2e-5, cfg)
    np.testing.assert_array_equal(c, a[:100])


def test_pulse_train_shape():
    tr = tg.PulseTrain(frequency_hz=500.0, duty=0.5, low=0.1, high=0.9, edge_fraction=0.1, phase=0.0)
    y = tg.pulse_train_samples(tr, 100, 2e-5)  # period 100 samples, edges 10 samples
    assert y[0] == pytest.approx(0.1)  # start of the rise
    assert y[5] == pytest.approx(0.5)  # raised-cosine midpoint
    assert np.all(np.diff(y[:10]) > 0)
    np.testing.assert_allclose(y[10:50], 0.9)
    assert y[55] == pytest.approx(0.5)
    np.testing.assert_allclose(y[60:100], 0.1)
    dy = np.abs(np.diff(y))
    assert dy.max() < 0.8 * np.pi / 2 / 10 + 1e-9  # smooth edges, no jump


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pulse_train_frequency_range_configurable(seed):
    cfg = tg.TargetConfig(frequency_range_hz=(200.0, 250.0))
    tr = tg.sample_pulse_train(np.random.default_rng(seed), cfg)
    assert 200.0 <= tr.frequency_hz <= 250.0


def test_user_target_held_and_cut():
    t = tg.prepare_user_target([0.1, 0.2, 0.3], 6)
    np.testing.assert_array_equal(t, [0.1, 0.2, 0.3, 0.3, 0.3, 0.3])
    np.testing.assert_array_equal(tg.prepare_user_target(np.linspace(0, 1, 10), 4), np.linspace(0, 1, 10)[:4])


@pytest.mark.parametrize(
    "bad, match",
    [
        ([[0.1, 0.2]], r"target must be a 1-D sequence, got shape \(1, 2\)"),
        ([], "target must not be empty"),
        ([0.1, np.nan], "target contains NaN or infinite values"),
        ([0.1, np.inf], "target contains NaN or infinite values"),
        ([0.1, 1.5], r"target values must lie in \[0, 1\], got min 0.1 and max 1.5"),
    ],
)
def test_user_target_invalid(bad, match):
    with pytest.raises(ValueError, match=match):
        tg.prepare_user_target(bad, 10)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"frequency_range_hz": (500.0, 100.0)}, "target_frequency_range must have low <= high"),
        ({"duty_range": (0.2, 1.2)}, r"target_duty_range must lie within \[0.0, 1.0\]"),
        ({"edge_range": (0.1, 0.6)}, r"target_edge_range must lie within \[0.0, 0.5\]"),
        ({"low_range": "ab"}, "target_low_range must be a pair"),
    ],
)
def test_target_config_invalid(kw, match):
    with pytest.raises(ValueError, match=match):
        tg.TargetConfig(**kw)


# ----------------------------------------------------------------------------- config
def test_config_defaults():
    c = cf.EnvConfig()
    assert c.dt == cf.DEFAULT_DT == 2e-5 and c.substeps == cf.DEFAULT_SUBSTEPS == 2
    assert c.max_episode_steps == 1000 and c.method == "trbdf2"
    assert c.slew_limit_v == pytest.approx(140.0)
    assert c.observe_ambient is False and c.ambient_range == (0.0, 690e3)
    assert len(cf.observation_names(c)) == 17
    assert len(cf.observation_names(cf.EnvConfig(observe_ambient=True))) == 18


def test_config_unknown_keyword():
    with pytest.raises(TypeError, match="unknown keyword argument 'bogus'"):
        cf.EnvConfig.from_kwargs({"dt": 1e-5, "bogus": 1})


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"dt": -1.0}, "dt must be > 0, got -1.0"),
        ({"dt": float("nan")}, "dt must be finite"),
        ({"substeps": 0}, "substeps must be >= 1, got 0"),
        ({"substeps": 1.5}, "substeps must be an integer"),
        ({"method": "rk4"}, "method must be one of"),
        ({"max_episode_steps": 0}, "max_episode_steps must be >= 1"),
        ({"max_voltage_step_v": 0.0}, "max_voltage_step_v must be > 0"),
        ({"min_voltage_v": 10.0}, "the voltage range must contain the rest voltage 0 V"),
        ({"effort_weight": -0.1}, "effort_weight must be >= 0"),
        ({"ambient_pressure": -2e5}, r"ambient_pressure must be >= -101325.0 Pa \(vacuum\)"),
        ({"ambient_range": (1e5, 0.0)}, "ambient_range must be finite with"),
        ({"observe_ambient": "yes"}, "observe_ambient must be a bool"),
        ({"target_frequency_range": (100.0, 30e3)}, "exceeds the Nyquist frequency"),
        ({"max_stretch": 0.5}, "max_stretch must be > 1"),
        ({"params": "no_such_set"}, "unknown parameter set 'no_such_set'"),
        ({"params": 3}, "params must be None, a parameter-set name"),
    ],
)
def test_config_invalid_values(kw, match):
    with pytest.raises(ValueError, match=match):
        cf.EnvConfig(**kw)


# ------------------------------------------------------------------ action -> voltage
def test_action_to_voltage_clipping_flags():
    c = cf.EnvConfig()
    v_prev = np.array([0.0, 500.0, 950.0, 20.0, 500.0])
    a = np.array([0.5, 2.0, 1.0, -1.0, -3.0])
    v, dv, ac, vc, sl = fn.action_to_voltage(c, v_prev, a)
    np.testing.assert_allclose(v, [50.0, 600.0, 1000.0, 0.0, 400.0])
    np.testing.assert_allclose(dv, v - v_prev)
    np.testing.assert_array_equal(ac, [False, True, False, False, True])
    np.testing.assert_array_equal(vc, [False, False, True, True, False])
    np.testing.assert_array_equal(sl, [False] * 5)


def test_slew_limit():
    c = cf.EnvConfig(max_voltage_step_v=300.0)  # slew limit 140 V per 20 us step
    v, dv, ac, vc, sl = fn.action_to_voltage(c, np.array([0.0, 500.0, 500.0]), np.array([1.0, -1.0, 0.1]))
    np.testing.assert_allclose(v, [140.0, 360.0, 530.0])
    np.testing.assert_array_equal(sl, [True, True, False])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan], np.float32), "action contains NaN values"),
        (np.array([np.inf], np.float32), "action contains infinite values"),
        (np.zeros(2, np.float32), r"action must have shape \(1,\), got shape \(2,\)"),
        ("x", "action must be numeric"),
    ],
)
def test_validate_actions_errors(action, match):
    with pytest.raises(ValueError, match=match):
        fn.validate_actions(action, 1)


def test_validate_actions_vector_shapes():
    assert fn.validate_actions(np.zeros((3, 1)), 3).shape == (3,)
    assert fn.validate_actions(np.zeros(3), 3).shape == (3,)
    with pytest.raises(ValueError, match=r"action must have shape \(3, 1\), got shape \(2, 1\)"):
        fn.validate_actions(np.zeros((2, 1)), 3)


def test_reward_bounds():
    c = cf.EnvConfig(effort_weight=0.05)
    rng = np.random.default_rng(0)
    o, t = rng.uniform(0, 1, 1000), rng.uniform(0, 1, 1000)
    dv = rng.uniform(-100, 100, 1000)
    r = fn.tracking_reward(c, o, t, dv)
    np.testing.assert_allclose(r, -((o - t) ** 2) - 0.05 * (dv / 100) ** 2)
    assert r.min() >= -1.05 and r.max() <= 0.0
    worst = fn.tracking_reward(c, np.array([0.0, np.nan]), np.array([1.0, 0.5]), np.array([100.0, 0.0]))
    np.testing.assert_allclose(worst, [-1.05, -1.05])


# ------------------------------------------------------------------ observation/limits
def test_build_observation_clips_and_flags():
    c = cf.EnvConfig(n_past_voltages=2, n_preview=2)
    low, high = cf.observation_bounds(c)
    out = np.zeros((3, low.size), np.float32)
    clipped = fn.build_observation(
        c,
        displacement=np.array([0.5e-3, 20e-3, np.nan]),
        opening=np.array([0.5, 0.0, np.nan]),
        p1_rel=np.array([1e5, 0.0, 0.0]),
        p2_rel=np.array([2e5, -50e6, 0.0]),
        vhist=np.array([[100.0, 200.0]] * 3),
        target_now=np.array([0.3, 0.3, 0.3]),
        preview=np.array([[0.4, 0.5]] * 3),
        ambient=np.zeros(3),
        low=low,
        high=high,
        out=out,
    )
    np.testing.assert_array_equal(clipped, [False, True, True])
    np.testing.assert_allclose(out[0], [0.5, 0.5, 0.1, 0.2, 0.1, 0.2, 0.3, 0.4, 0.5], rtol=1e-6)
    assert out[1, 0] == 10.0 and out[1, 3] == -10.0
    assert np.all(np.isfinite(out)) and np.all(out >= low) and np.all(out <= high)


def test_check_limits_names():
    from piezohyd_gym.physics.model import P1, P2, X2, get_plant

    c = cf.EnvConfig()
    plant = get_plant(c.params)
    x = np.tile(plant.rest_state(plant.operating_point(0.0, n=1)), (5, 1))
    x[1, X2] = 10.0 * c.params.diaphragm.radius_m  # far over-stretched
    x[2, P1] = -95e3  # 6 kPa absolute
    x[3, P2] = 6e6
    x[4, P1] = np.nan
    flags = fn.check_limits(c, plant, x)
    assert tuple(flags) == cf.VIOLATIONS
    expect = {"over_stretch": 1, "cavitation": 2, "over_pressure": 3, "non_finite": 4}
    for name, row in expect.items():
        np.testing.assert_array_equal(flags[name], np.arange(5) == row, err_msg=name)
