"""TrackingErrorFilter: low-passed tracking errors appended to the observation, scalar and
vector forms, checked against a hand-computed filter, a SyncVectorEnv of scalar wrappers,
bad time constants, and a model trained and rolled out through it."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from helpers_vector import compare_vector_to_sync
from helpers_vector import random_episode as _episode

import piezohyd_gym  # noqa: F401
from piezohyd_gym.envs import PiezoHydraulicEnv
from piezohyd_gym.wrappers import (
    AbsoluteVoltage,
    ObservationNoise,
    TrackingErrorFilter,
    TrackingErrorFilterVector,
)

KW = {"max_episode_steps": 7}


@pytest.mark.parametrize("taus", [(10.0, 200.0), 3, [1.5]])
def test_the_filter_is_the_moving_average_of_target_minus_opening(taus):
    bare = _episode(PiezoHydraulicEnv(**KW), 4, 6)
    wrapped = TrackingErrorFilter(PiezoHydraulicEnv(**KW), time_constants_steps=taus)
    obs = _episode(wrapped, 4, 6)
    t = np.atleast_1d(np.asarray(taus, float))
    assert obs.shape == (7, 17 + t.size)
    np.testing.assert_array_equal(obs[:, :17], bare)  # the env's own entries are untouched
    names = wrapped.env.unwrapped.observation_names
    e = bare[:, names.index("target")].astype(float) - bare[:, names.index("opening")]
    lam = np.exp(-1.0 / t)
    z = np.zeros(t.size)
    for k in range(len(e)):
        z = lam * z + (1 - lam) * e[k]
        np.testing.assert_allclose(obs[k, 17:], z, rtol=1e-6, atol=1e-7)
    assert wrapped.observation_names[17:] == [f"error_filter[{x:g}]" for x in t]
    np.testing.assert_array_equal(wrapped.observation_space.low[17:], -1.0)
    np.testing.assert_array_equal(wrapped.observation_space.high[17:], 1.0)


def test_the_filter_restarts_at_reset():
    env = TrackingErrorFilter(PiezoHydraulicEnv(**KW))
    first = _episode(env, 9, 6)
    again = _episode(env, 9, 6)
    np.testing.assert_array_equal(first, again)
    assert np.all(first[-1, 17:] != 0.0)


@pytest.mark.parametrize("absolute", [False, True])
def test_vector_form_equals_a_sync_vector_env_of_scalar_wrappers(absolute):
    from piezohyd_gym.wrappers import AbsoluteVoltageVector

    n = 3
    native = gym.make_vec("PiezoHydraulic-v0", num_envs=n, **KW)
    native = TrackingErrorFilterVector(AbsoluteVoltageVector(native) if absolute else native)

    def make():
        e = PiezoHydraulicEnv(**KW)
        return TrackingErrorFilter(AbsoluteVoltage(e) if absolute else e)

    sync = SyncVectorEnv([make for _ in range(n)], autoreset_mode=AutoresetMode.SAME_STEP)
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space.shape == (n, 19)
    compare_vector_to_sync(native, sync, n, steps=20, atol=1e-7)


@pytest.mark.parametrize(
    "taus, message",
    [
        ([], "TrackingErrorFilter: time_constants_steps must name at least one time constant [steps]"),
        (0, "TrackingErrorFilter: time_constants_steps[0] must be finite and > 0 [steps], got 0"),
        ((10, -1.0), "TrackingErrorFilter: time_constants_steps[1] must be finite and > 0 [steps], got -1.0"),
        ((float("nan"),), "TrackingErrorFilter: time_constants_steps[0] must be finite and > 0 [steps], got nan"),
        (("10",), "TrackingErrorFilter: time_constants_steps[0] must be a number [steps], got '10'"),
        (True, "TrackingErrorFilter: time_constants_steps[0] must be a number [steps], got True"),
    ],
)
def test_bad_time_constants_are_refused_by_name(taus, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        TrackingErrorFilter(PiezoHydraulicEnv(**KW), time_constants_steps=taus)
    with pytest.raises(ValueError, match=re.escape(message)):
        TrackingErrorFilterVector(gym.make_vec("PiezoHydraulic-v0", num_envs=2, **KW), time_constants_steps=taus)


def test_an_env_without_opening_and_target_is_refused():
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="TrackingErrorFilter needs a 1-D Box observation space"):
        TrackingErrorFilter(gym.make("Blackjack-v1"))
    with pytest.raises(ValueError, match="observation_names include 'opening' and 'target'"):
        TrackingErrorFilter(env)


def test_it_filters_what_the_agent_observes_after_sensor_noise():
    std = {"opening": 0.05}
    noisy = _episode(ObservationNoise(PiezoHydraulicEnv(**KW), std=std), 2, 3)
    both = _episode(
        TrackingErrorFilter(ObservationNoise(PiezoHydraulicEnv(**KW), std=std), time_constants_steps=2), 2, 3
    )
    np.testing.assert_array_equal(both[:, :17], noisy)
    names = PiezoHydraulicEnv(**KW).observation_names
    e = noisy[:, names.index("target")].astype(float) - noisy[:, names.index("opening")]  # the noisy opening
    lam = np.exp(-0.5)
    np.testing.assert_allclose(both[:2, 17], [(1 - lam) * e[0], lam * (1 - lam) * e[0] + (1 - lam) * e[1]], rtol=1e-5)


def test_a_model_trained_through_the_filter_is_rolled_out_through_it(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    from piezohyd_gym.agents.evaluation.rollout import rollout
    from piezohyd_gym.agents.rl.models import load_sb3_controller
    from piezohyd_gym.agents.rl.train import TrainArgs, train

    cfg = tmp_path / "filtered.yml"
    cfg.write_text(
        """\
PiezoHydraulic-v0:
  n_timesteps: 256
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs: {max_episode_steps: 40}
  env_wrapper:
    - piezohyd_gym.wrappers.AbsoluteVoltage
    - piezohyd_gym.wrappers.TrackingErrorFilter: {time_constants_steps: [5, 50]}
  n_steps: 64
  batch_size: 64
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
""",
        encoding="utf-8",
    )
    a = TrainArgs(
        algo="ppo",
        seed=1,
        config=cfg,
        eval_freq=128,
        n_eval_episodes=2,
        checkpoint_freq=128,
        log_dir=tmp_path / "run",
        model_out=tmp_path / "ppo_s1.zip",
        curve_out=tmp_path / "c.csv",
        progress_bar=False,
    )
    train(a)
    ctrl = load_sb3_controller(a.model_out)
    assert ctrl.model.observation_space.shape == (19,)
    venv = ctrl.wrap_vector_env(gym.make_vec("PiezoHydraulic-v0", num_envs=2, max_episode_steps=40))
    assert isinstance(venv, TrackingErrorFilterVector) and venv.time_constants_steps == (5.0, 50.0)
    ro = rollout(ctrl, 3, seed=11, env_kwargs={"max_episode_steps": 40})
    assert np.isfinite(ro.rmse())

    # the benchmark loads it: the shape check goes through the model's own wrappers
    from piezohyd_gym.agents.benchmark.run import sb3_controllers

    loaded = sb3_controllers(tmp_path, {"max_episode_steps": 40})
    assert list(loaded) == ["ppo_s1"]
    wrappers = "['piezohyd_gym.wrappers.AbsoluteVoltage', {'piezohyd_gym.wrappers.TrackingErrorFilter': {'time_constants_steps': [5, 50]}}]"
    with pytest.raises(
        ValueError,
        match=re.escape(
            "ppo_s1.safetensors: the model expects observations of shape (19,), the benchmark env gives (15,) "
            f"through its env_wrapper {wrappers} (trained with other env_kwargs?)"
        ),
    ):
        sb3_controllers(tmp_path, {"max_episode_steps": 40, "n_preview": 4})

    # and so does the generalization table: it runs where the wrapped shapes agree, n/a where not
    from piezohyd_gym.agents.benchmark.generalization import Condition, run_generalization

    conds = [
        Condition("same", "defaults", 29_300),
        Condition("short_preview", "4 preview samples", 29_400, {"n_preview": 4}),
    ]
    res = run_generalization({"ppo_s1": ctrl}, conds, episodes=2, base_env_kwargs={"max_episode_steps": 120})  # > 2 ms
    rows = {r["condition"]: r for r in res.rows}
    assert rows["same"]["status"] == "ok" and np.isfinite(rows["same"]["rmse_settled"])
    assert rows["short_preview"]["status"] == "n/a"
    assert rows["short_preview"]["note"] == "observes (19,), the condition's env gives (15,)"
