"""The absolute-voltage mode as an ``env_wrapper``: configs, model metadata (new and old), and
the shipped models acting exactly as before the wrapper existed."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from piezohyd_gym.agents.evaluation.rollout import make_eval_env, rollout  # noqa: E402
from piezohyd_gym.agents.rl.action_modes import ABSOLUTE_VOLTAGE, env_wrapper_from_metadata  # noqa: E402
from piezohyd_gym.agents.rl.models import load_sb3_controller  # noqa: E402
from piezohyd_gym.agents.rl.zoo_config import config_from_mapping, vector_env_wrapper  # noqa: E402
from piezohyd_gym.envs.config import observation_names  # noqa: E402
from piezohyd_gym.package_data import shipped_models_dir  # noqa: E402
from piezohyd_gym.wrappers import AbsoluteVoltageVector  # noqa: E402

BASE = {"n_timesteps": 10, "policy": "MlpPolicy"}


def test_env_wrapper_key_gives_the_vector_form():
    cfg = config_from_mapping(dict(BASE, env_wrapper=ABSOLUTE_VOLTAGE), "ppo")
    assert cfg.env_wrapper == ABSOLUTE_VOLTAGE
    env = cfg.wrap_vector_env(make_eval_env(2))
    assert isinstance(env, AbsoluteVoltageVector)
    none = config_from_mapping(dict(BASE), "ppo")
    assert none.env_wrapper is None and none.wrap_vector_env is None
    # the zoo's other spellings: a list, a {name: kwargs} mapping
    assert config_from_mapping(dict(BASE, env_wrapper=[{ABSOLUTE_VOLTAGE: None}]), "ppo").env_wrapper == [
        {ABSOLUTE_VOLTAGE: {}}
    ]


def test_env_wrapper_errors_name_the_problem():
    with pytest.raises(
        ValueError,
        match="'action_mode' is not an rl-baselines3-zoo key; for absolute voltage "
        "commands write env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage",
    ):
        config_from_mapping(dict(BASE, action_mode="absolute"), "ppo")
    with pytest.raises(ValueError, match="'gymnasium.wrappers.ClipAction' has no vector form"):
        config_from_mapping(dict(BASE, env_wrapper="gymnasium.wrappers.ClipAction"), "ppo")
    with pytest.raises(ValueError, match="cannot import 'no_such_module'"):
        vector_env_wrapper("no_such_module.Wrapper")
    with pytest.raises(ValueError, match="'frame_stack' is an rl-baselines3-zoo key that piezohyd train does not"):
        config_from_mapping(dict(BASE, frame_stack=4), "ppo")


def test_normalize_discounts_with_the_algo_gamma_as_in_the_zoo():
    cfg = config_from_mapping(dict(BASE, normalize="dict(norm_obs=True, gamma=0.9)", gamma=0.98), "ppo")
    assert cfg.normalize == {"norm_obs": True, "gamma": 0.98}
    assert config_from_mapping(dict(BASE, normalize=True), "ppo").normalize == {}


def test_metadata_names_the_wrapper_and_old_action_mode_entries_are_read_as_it():
    assert env_wrapper_from_metadata({"env_wrapper": ABSOLUTE_VOLTAGE}) == ABSOLUTE_VOLTAGE
    assert env_wrapper_from_metadata({"env_wrapper": None, "action_mode": "absolute"}) is None  # the new key wins
    assert env_wrapper_from_metadata({"action_mode": "absolute"}) == ABSOLUTE_VOLTAGE
    assert env_wrapper_from_metadata({"action_mode": "increment"}) is None
    assert env_wrapper_from_metadata({}) is None
    with pytest.raises(
        ValueError, match="m.json: action_mode must be one of \\('increment', 'absolute'\\), got 'volts'"
    ):
        env_wrapper_from_metadata({"action_mode": "volts"}, "m.json")
    with_filter = [ABSOLUTE_VOLTAGE, "piezohyd_gym.wrappers.TrackingErrorFilter"]  # round 7's SAC and TD3
    for name, wrapper in (("ppo_s0", ABSOLUTE_VOLTAGE), ("sac_s0", with_filter), ("td3_s0", with_filter)):
        meta = json.loads((shipped_models_dir() / f"{name}.json").read_text())
        assert meta["env_wrapper"] == wrapper and "action_mode" not in meta


class _OldPolicy:
    """How the shipped absolute-mode models were evaluated up to commit 80b6c7d: the conversion
    inside the policy, from the raw observation's voltage."""

    def __init__(self, ctrl, cfg):
        self.ctrl, self.cfg = ctrl, cfg

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        c, cfg = self.ctrl, self.cfg
        raw = np.asarray(observation, np.float32)
        obs = raw if c.vecnormalize is None else c.vecnormalize.normalize_obs(raw)
        a, _ = c.model.predict(obs, deterministic=deterministic)
        a = np.clip(np.asarray(a, np.float64).reshape(len(raw), -1)[:, 0], -1.0, 1.0)
        v_cmd = cfg.min_voltage_v + 0.5 * (a + 1.0) * (cfg.max_voltage_v - cfg.min_voltage_v)
        v_prev = np.asarray(raw, np.float64)[:, observation_names(cfg).index("voltage[t]")] * cfg.voltage_scale_v
        return np.clip((v_cmd - v_prev) / cfg.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None], None


@pytest.mark.parametrize("name", ["ppo_s0", "ppo_s3"])
def test_shipped_models_act_exactly_as_before_with_new_and_old_metadata(tmp_path, name):
    """Bit-identical rollouts: the wrapper path (new metadata, and an old ``action_mode`` json)
    against the old in-policy conversion.  Only the PPO models still have the wrapper that an
    old ``action_mode`` can name (round 7's SAC and TD3 add ``TrackingErrorFilter``)."""
    src = shipped_models_dir()
    for f in src.glob(f"{name}*"):
        shutil.copy(f, tmp_path / f.name)
    meta = json.loads((src / f"{name}.json").read_text())
    old_meta = {
        ("action_mode" if k == "env_wrapper" else k): ("absolute" if k == "env_wrapper" else v) for k, v in meta.items()
    }
    (tmp_path / f"{name}.json").write_text(json.dumps(old_meta))

    env = make_eval_env(4, {"max_episode_steps": 150})
    new = load_sb3_controller(src / f"{name}.zip")
    old_json = load_sb3_controller(tmp_path / f"{name}.zip")
    assert new.env_wrapper == old_json.env_wrapper == ABSOLUTE_VOLTAGE
    ref = rollout(_OldPolicy(new, env.unwrapped.config), 4, 10_000, env=env)
    for ctrl in (new, old_json):
        ro = rollout(ctrl, 4, 10_000, env=env)
        for k in ("error", "voltage", "reward", "length"):
            np.testing.assert_array_equal(getattr(ro, k), getattr(ref, k), err_msg=k)


def test_absolute_mode_trains_and_reloads(tmp_path):
    """A tiny absolute-mode PPO run stores its wrapper, and the reloaded controller applies it."""
    import yaml

    from piezohyd_gym.agents.rl.train import TrainArgs, train

    cfg_path = tmp_path / "ppo.yml"
    cfg_path.write_text(
        yaml.safe_dump(
            {
                "PiezoHydraulic-v0": {
                    "n_timesteps": 256,
                    "policy": "MlpPolicy",
                    "n_envs": 2,
                    "env_wrapper": ABSOLUTE_VOLTAGE,
                    "n_steps": 64,
                    "batch_size": 64,
                    "n_epochs": 1,
                    "policy_kwargs": "dict(net_arch=[8])",
                }
            }
        )
    )
    res = train(
        TrainArgs(
            algo="ppo",
            seed=0,
            config=cfg_path,
            log_dir=tmp_path / "run",
            model_out=tmp_path / "ppo_s0.zip",
            curve_out=tmp_path / "c.csv",
            eval_freq=0,
            checkpoint_freq=0,
            progress_bar=False,
            env_kwargs={"max_episode_steps": 50},
        )
    )
    assert json.loads(res.model_path.with_suffix(".json").read_text())["env_wrapper"] == ABSOLUTE_VOLTAGE
    ctrl = load_sb3_controller(res.model_path)
    assert ctrl.env_wrapper == ABSOLUTE_VOLTAGE
    assert isinstance(ctrl.wrap_vector_env(make_eval_env(3)), AbsoluteVoltageVector)
    a, _ = ctrl.predict(np.zeros((3, 17), np.float32))
    assert a.shape == (3, 1) and np.all(np.abs(a) <= 1.0)
