"""The agents' absolute-voltage action mode and its conversion to the env's increments."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.agents.action_modes import absolute_to_increment
from piezohyd_gym.agents.hyperparams import config_from_mapping
from piezohyd_gym.envs.functional import EnvConfig, observation_names


@pytest.mark.parametrize(
    "a, v_prev, expected",
    [(-1.0, 0.0, 0.0), (0.0, 450.0, 0.5), (0.0, 500.0, 0.0), (1.0, 0.0, 1.0), (-1.0, 1000.0, -1.0), (3.0, 990.0, 0.1)],
)
def test_absolute_command_becomes_the_increment_towards_it(a, v_prev, expected):
    cfg = EnvConfig()
    obs = np.zeros((1, len(observation_names(cfg))), np.float32)
    obs[0, observation_names(cfg).index("voltage[t]")] = v_prev / cfg.voltage_scale_v
    out = absolute_to_increment(np.array([[a]]), obs, cfg)
    assert out.shape == (1, 1) and out.dtype == np.float32
    assert out[0, 0] == pytest.approx(expected, abs=1e-6)


def test_action_mode_key_is_validated():
    base = {"n_timesteps": 10, "policy": "MlpPolicy"}
    assert config_from_mapping(dict(base, action_mode="absolute"), "ppo").action_mode == "absolute"
    assert config_from_mapping(dict(base), "ppo").action_mode == "increment"
    with pytest.raises(ValueError, match="action_mode must be 'increment' or 'absolute', got 'volts'"):
        config_from_mapping(dict(base, action_mode="volts"), "ppo")


def test_absolute_mode_trains_and_reloads(tmp_path):
    """A tiny absolute-mode PPO run saves its mode, and the reloaded controller converts."""
    import yaml

    from piezohyd_gym.agents.sb3_models import load_sb3_controller
    from piezohyd_gym.agents.train import TrainArgs, train

    cfg_path = tmp_path / "ppo.yml"
    cfg_path.write_text(yaml.safe_dump({"PiezoHydraulic-v0": {
        "n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2, "action_mode": "absolute", "n_steps": 64,
        "batch_size": 64, "n_epochs": 1, "policy_kwargs": "dict(net_arch=[8])"}}))
    res = train(TrainArgs(algo="ppo", seed=0, config=cfg_path, log_dir=tmp_path / "run", model_out=tmp_path / "ppo_s0.zip",
                          curve_out=tmp_path / "c.csv", eval_freq=0, checkpoint_freq=0, progress_bar=False,
                          env_kwargs={"max_episode_steps": 50}))
    ctrl = load_sb3_controller(res.model_path)
    assert ctrl.action_mode == "absolute"
    obs = np.zeros((3, 17), np.float32)
    a, _ = ctrl.predict(obs)
    assert a.shape == (3, 1) and np.all(np.abs(a) <= 1.0)
