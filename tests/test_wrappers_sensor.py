"""Sensor wrappers: ObservationNoise (Gaussian, own seeded generator) and DelayObservation,
scalar and vector forms, and their use as a list of ``env_wrapper`` entries with kwargs."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from helpers_vector import compare_vector_to_sync

import piezohyd_gym  # noqa: F401
from piezohyd_gym.envs import PiezoHydraulicEnv
from piezohyd_gym.wrappers import (
    NOISE_BOUND_SIGMAS,
    DelayObservation,
    DelayObservationVector,
    ObservationNoise,
    ObservationNoiseVector,
)

KW = {"max_episode_steps": 6}
STD = {"displacement": 0.01, "pressure1": 0.02, "pressure2": 0.02}


def _run(env, seed, steps=6, n=None):
    shape = (1,) if n is None else (n, 1)
    out = [env.reset(seed=seed)[0]]
    rng = np.random.default_rng(5)
    for _ in range(steps):
        o, *_ = env.step(rng.uniform(-1, 1, shape).astype(np.float32))
        out.append(o)
    return np.array(out)


def test_noise_is_reproducible_from_the_seed_and_only_on_the_named_entries():
    clean = _run(PiezoHydraulicEnv(**KW), 3)
    a = _run(ObservationNoise(PiezoHydraulicEnv(**KW), std=STD), 3)
    b = _run(ObservationNoise(PiezoHydraulicEnv(**KW), std=STD), 3)
    c = _run(ObservationNoise(PiezoHydraulicEnv(**KW), std=STD), 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:, 0], c[:, 0])
    names = PiezoHydraulicEnv().observation_names
    noisy = [names.index(k) for k in STD]
    quiet = [j for j in range(len(names)) if j not in noisy]
    np.testing.assert_array_equal(a[:, quiet], clean[:, quiet])  # same episode underneath
    dev = (a - clean)[:, noisy] / np.array(list(STD.values()), np.float32)
    assert np.all(dev != 0) and 0.5 < dev.std() < 1.6  # unit Gaussian (7 x 3 samples)


def test_zero_std_is_the_identity_and_the_space_is_widened_not_clipped():
    env = ObservationNoise(PiezoHydraulicEnv(**KW), std=0.0)
    np.testing.assert_array_equal(_run(env, 1), _run(PiezoHydraulicEnv(**KW), 1))
    assert env.observation_space == PiezoHydraulicEnv(**KW).observation_space
    env = ObservationNoise(PiezoHydraulicEnv(**KW), std=0.05)
    base = PiezoHydraulicEnv(**KW).observation_space
    assert env.observation_space.shape == base.shape == (17,)
    np.testing.assert_allclose(env.observation_space.high - base.high, NOISE_BOUND_SIGMAS * 0.05, rtol=1e-6)
    obs = _run(env, 2)
    assert obs.shape == (7, 17) and obs.dtype == np.float32
    assert np.any(obs[:, 1] > 1.0)  # the opening at 1 (rest) plus noise: not clipped


@pytest.mark.parametrize(
    "std, message",
    [
        (-0.1, "ObservationNoise: std must be finite and >= 0, got -0.1"),
        (float("nan"), "ObservationNoise: std must be finite and >= 0, got nan"),
        ("0.1", "ObservationNoise: std must be a number, got '0.1'"),
        ([0.1] * 3, "ObservationNoise: std must have one entry per observation entry (17), got 3"),
        ({"pressure": 0.1}, "ObservationNoise: unknown observation entry 'pressure' in std; entries: displacement, "),
        ({"opening": -1}, "ObservationNoise: std['opening'] must be finite and >= 0, got -1.0"),
    ],
)
def test_bad_std_is_refused_by_name(std, message):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        ObservationNoise(PiezoHydraulicEnv(), std=std)
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        ObservationNoiseVector(gym.make_vec("PiezoHydraulic-v0", num_envs=2), std=std)


def _sync(n, wrap):
    return SyncVectorEnv(
        [lambda: wrap(PiezoHydraulicEnv(**KW)) for _ in range(n)], autoreset_mode=AutoresetMode.SAME_STEP
    )


def test_noise_vector_equals_sync_of_scalar_wrappers_with_autoreset():
    n = 3
    native = ObservationNoiseVector(gym.make_vec("PiezoHydraulic-v0", num_envs=n, **KW), std=STD)
    assert native.single_observation_space == ObservationNoise(PiezoHydraulicEnv(**KW), std=STD).observation_space
    compare_vector_to_sync(native, _sync(n, lambda e: ObservationNoise(e, std=STD)), n)


@pytest.mark.parametrize("delay", [0, 2])
def test_delay_vector_equals_sync_of_gymnasium_delay(delay):
    n = 3
    native = DelayObservationVector(gym.make_vec("PiezoHydraulic-v0", num_envs=n, **KW), delay=delay)
    sync = _sync(n, lambda e: gym.wrappers.DelayObservation(e, delay=delay))
    compare_vector_to_sync(native, sync, n)


def test_delay_is_gymnasiums_and_refuses_a_bad_delay():
    assert issubclass(DelayObservation, gym.wrappers.DelayObservation)
    obs = _run(DelayObservation(PiezoHydraulicEnv(**KW), delay=2), 1, steps=5)
    clean = _run(PiezoHydraulicEnv(**KW), 1, steps=5)
    np.testing.assert_array_equal(obs[:2], 0.0)
    np.testing.assert_array_equal(obs[2:], clean[:-2])
    with pytest.raises(ValueError, match=re.escape("DelayObservation: delay must be an integer >= 0 [steps], got -1")):
        DelayObservationVector(gym.make_vec("PiezoHydraulic-v0", num_envs=2), delay=-1)


def test_a_list_of_wrappers_with_kwargs_is_an_env_wrapper_of_piezohyd_train():
    from piezohyd_gym.agents.rl.zoo_config import vector_env_wrapper

    spec = [
        "piezohyd_gym.wrappers.AbsoluteVoltage",
        {"piezohyd_gym.wrappers.ObservationNoise": {"std": STD}},
        {"piezohyd_gym.wrappers.DelayObservation": {"delay": 1}},
    ]
    wrap = vector_env_wrapper(spec)
    venv = wrap(gym.make_vec("PiezoHydraulic-v0", num_envs=2, **KW))
    assert isinstance(venv, DelayObservationVector)
    assert isinstance(venv.env, ObservationNoiseVector) and venv.env.std[0] == 0.01
    obs, _ = venv.reset(seed=0)
    np.testing.assert_array_equal(obs, 0.0)  # delayed by one step
    obs, *_ = venv.step(np.zeros((2, 1), np.float32))
    assert obs.shape == (2, 17) and np.all(obs[:, 0] != 0.0) and np.all(obs[:, 1] == 1.0)  # noisy displacement of rest


def test_piezohyd_train_runs_with_a_list_of_sensor_wrappers(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    from piezohyd_gym.agents.rl.models import load_sb3_controller
    from piezohyd_gym.agents.rl.train import TrainArgs, train

    cfg = tmp_path / "noisy.yml"
    cfg.write_text(
        """\
PiezoHydraulic-v0:
  n_timesteps: 512
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: false
  env_kwargs: {max_episode_steps: 50}
  env_wrapper:
    - piezohyd_gym.wrappers.AbsoluteVoltage
    - piezohyd_gym.wrappers.ObservationNoise: {std: {displacement: 0.005, pressure1: 0.01}}
    - piezohyd_gym.wrappers.DelayObservation: {delay: 1}
  n_steps: 128
  batch_size: 128
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
""",
        encoding="utf-8",
    )
    a = TrainArgs(
        algo="ppo",
        seed=1,
        config=cfg,
        eval_freq=256,
        n_eval_episodes=2,
        checkpoint_freq=256,
        log_dir=tmp_path / "run",
        model_out=tmp_path / "ppo_s1.zip",
        curve_out=tmp_path / "c.csv",
        progress_bar=False,
    )
    res = train(a)
    assert res.num_timesteps >= 512 and a.model_out.exists()
    ctrl = load_sb3_controller(a.model_out)
    venv = ctrl.wrap_vector_env(gym.make_vec("PiezoHydraulic-v0", num_envs=2, **KW))
    assert isinstance(venv, DelayObservationVector) and isinstance(venv.env, ObservationNoiseVector)
