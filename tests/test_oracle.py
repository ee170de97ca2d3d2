"""The oracle MPC (true plant, ambient and targets) and its replayable cache."""

from __future__ import annotations

import numpy as np
import pytest

import piezohyd_gym  # noqa: F401
from piezohyd_gym.agents.controllers import FeedforwardPI
from piezohyd_gym.agents.controllers.oracle import CachedOracle, OracleCacheMismatch, OracleMPC, find_cache, run_oracle
from piezohyd_gym.agents.evaluation.rollout import make_eval_env, rollout
from piezohyd_gym.agents.evaluation.stats import window_rmse


def test_oracle_beats_feedforward_pi_on_a_short_episode():
    """Two episodes of 150 steps (3 ms): the oracle's whole and settled RMSE are below the tuned FF+PI's."""
    env = make_eval_env(2, {"max_episode_steps": 150})
    ro_pi = rollout(FeedforwardPI.from_env_config(env.unwrapped.config), 2, 5000, env=env)
    oracle = OracleMPC(env, horizon=15, iterations=2)
    ro_or = rollout(oracle, 2, 5000, env=env)
    assert ro_or.rmse() < 0.8 * ro_pi.rmse()
    assert window_rmse(ro_or.error, ro_or.active, 100)[1] < window_rmse(ro_pi.error, ro_pi.active, 100)[1]
    assert oracle.calls == 150 and oracle.plan_s > 0


def test_oracle_needs_the_native_vector_env():
    import gymnasium as gym

    with pytest.raises(TypeError, match="native vector env"):
        OracleMPC(gym.make("CartPole-v1"))


def test_cached_oracle_replays_the_run_exactly_and_refuses_other_episodes(tmp_path):
    kw = {"max_episode_steps": 40}
    run = run_oracle(2, 5000, kw, out_dir=tmp_path, horizon=8, iterations=1, first_iterations=2)
    assert run.path.is_file() and run.path.with_suffix(".json").is_file()
    env = make_eval_env(2, kw)
    assert find_cache(env.unwrapped.config, tmp_path) == [run.path]
    assert find_cache(make_eval_env(2, {"max_episode_steps": 41}).unwrapped.config, tmp_path) == []
    again = run_oracle(2, 5000, kw, out_dir=None, horizon=8, iterations=1, first_iterations=2)
    np.testing.assert_array_equal(again.actions, run.actions)  # the oracle itself is deterministic
    replay = CachedOracle(find_cache(env.unwrapped.config, tmp_path))
    ro = rollout(replay, 2, 5000, env=env)
    np.testing.assert_array_equal(ro.error, run.rollout.error)  # deterministic: the same rollout, bit for bit
    with pytest.raises(OracleCacheMismatch, match="piezohyd oracle --seed SEED"):
        rollout(replay, 2, 5002, env=env)


def test_cached_oracle_names_a_trajectory_that_left_the_cache(tmp_path):
    """Same episodes, other numerics (here: the valve seat's contact refinement, which the env
    config's fingerprint does not cover): the replay stops at the first step whose displacement
    differs, and says why."""
    from dataclasses import replace

    kw = {"max_episode_steps": 60}
    run = run_oracle(2, 5000, kw, out_dir=tmp_path, horizon=8, iterations=1, first_iterations=2)
    replay = CachedOracle(run.path)
    env = make_eval_env(2, kw)
    obs, _ = env.reset(seed=5000, options={"ambient_pressure": run.rollout.ambient})
    _, state = replay.predict(obs)
    cache = replay.caches[0]
    bumped = replace(
        cache,
        displacement=cache.displacement + np.where(np.arange(cache.displacement.shape[0])[:, None] >= 5, 1e-5, 0.0),
    )
    replay.caches[0] = bumped
    for t in range(1, 5):
        obs[:, 0] = bumped.displacement[t]
        _, state = replay.predict(obs, state=state)
    obs[:, 0] = cache.displacement[5]
    with pytest.raises(
        OracleCacheMismatch, match=r"left the cached one at step 5 \(the physics or its numerics changed"
    ):
        replay.predict(obs, state=state)
