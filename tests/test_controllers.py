"""The classical controllers: protocol, design from the linear model, tracking."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401
from piezohyd_gym.agents.controllers import NOMINAL_AMBIENT_PA, FeedforwardDesign, FeedforwardPI, LinearFeedforward
from piezohyd_gym.agents.evaluation.protocol import Controller


def _track(cls, freq_hz: float, steps: int = 1000, ambient=NOMINAL_AMBIENT_PA) -> np.ndarray:
    env = gym.make("PiezoHydraulic-v0", ambient_pressure=ambient)
    t = np.arange(steps + 100) * env.unwrapped.config.dt
    obs, _ = env.reset(seed=0, options={"target": 0.5 + 0.4 * np.sin(2 * np.pi * freq_hz * t)})
    ctrl = cls(env.unwrapped.config)
    state, errs = None, []
    for k in range(steps):
        a, state = ctrl.predict(obs, state, np.array([k == 0]))
        assert a.shape == (1,) and a.dtype == np.float32
        obs, _, term, trunc, info = env.step(a)
        assert not term
        errs.append(info["tracking_error"])
    return np.array(errs)


@pytest.mark.parametrize("cls, bound", [(LinearFeedforward, 0.08), (FeedforwardPI, 0.02)])
def test_feedforward_tracks_slow_target_on_nominal_plant(cls, bound):
    """50 Hz sine of the opening (0.1-0.9) at 207 kPa: RMS error over the last 10 ms,
    after the approach from rest, below 0.08 (feedforward) and 0.02 (with PI)."""
    e = _track(cls, 50.0)
    assert np.sqrt(np.mean(e[500:] ** 2)) < bound


def test_design_is_derived_from_the_linear_model():
    from piezohyd_gym.envs.config import EnvConfig

    cfg = EnvConfig()
    d = LinearFeedforward(cfg).design
    assert d.ambient_pa == 207e3 and d.x0_m == pytest.approx(cfg.seat_gap_m - cfg.jet_diameter_m / 8)
    assert 300 < d.v0_v < 700 and 0.5e-6 < d.gain_m_per_v < 3e-6 and 0 < d.delay_s < 1e-3
    # static gain consistent with a small-signal simulation of the linear-stack plant
    lin = cfg.params.replace(stack={"model": "linear"})
    r = piezohyd_gym.simulate(
        np.r_[np.linspace(0, d.v0_v, 2000), np.full(1500, d.v0_v), np.full(1500, d.v0_v + 5)],
        2e-5,
        params=lin,
        ambient_pressure=207e3,
    )
    dx = r.displacement[-1] - r.displacement[3499]
    assert dx / 5 == pytest.approx(d.gain_m_per_v, rel=0.05)
    assert FeedforwardDesign.from_params(cfg.params, d.x0_m) == d


def test_controllers_satisfy_the_protocol_batched():
    from piezohyd_gym.envs.config import EnvConfig

    cfg = EnvConfig()
    for ctrl in (LinearFeedforward(cfg), FeedforwardPI(cfg)):
        assert isinstance(ctrl, Controller)
        obs = np.zeros((3, 17), np.float32)
        a, s = ctrl.predict(obs, None, np.ones(3, bool))
        assert a.shape == (3, 1) and np.all(np.abs(a) <= 1)
        with pytest.raises(ValueError, match=r"observation must have shape \(17,\) or \(n, 17\)"):
            ctrl.predict(np.zeros(5))


def test_pi_integrator_resets_on_episode_start():
    from piezohyd_gym.envs.config import EnvConfig

    ctrl = FeedforwardPI(EnvConfig())
    obs = np.zeros((2, 17), np.float32)
    obs[:, 8] = 0.5  # target: half open
    obs[:, 0] = 0.94  # displacement [mm], a little short of the target's 0.95 mm
    obs[:, 7] = ctrl.design.v0_v / 1000.0  # applied voltage near the feedforward's: no saturation
    _, s = ctrl.predict(obs, None, np.ones(2, bool))
    _, s = ctrl.predict(obs, s, np.zeros(2, bool))
    assert np.all(s > 0)
    _, s2 = ctrl.predict(obs, s, np.array([True, False]))
    assert abs(s2[0]) < abs(s2[1])


def test_pi_integrator_holds_while_the_increment_saturates():
    """Anti-windup: during the approach from 0 V (command beyond one step) nothing integrates."""
    from piezohyd_gym.envs.config import EnvConfig

    ctrl = FeedforwardPI(EnvConfig())
    obs = np.zeros((1, 17), np.float32)
    obs[:, 8] = 0.5  # at rest (0 V, displacement 0) the command is ~455 V away
    a, s = ctrl.predict(obs, None, np.ones(1, bool))
    assert a[0, 0] == 1.0 and s[0] == 0.0
