"""Residual RL on a classical controller (agents/rl/residual.py): zero residual is the base
controller bit for bit, the correction is bounded and reported, scalar equals vector, and the
wrapper is an env_wrapper that training and a model's record can name."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401
from piezohyd_gym.agents.benchmark.track_run import track_controllers
from piezohyd_gym.agents.evaluation.rollout import rollout
from piezohyd_gym.agents.evaluation.tracks import load_track
from piezohyd_gym.agents.rl.residual import ResidualOnClassical, ResidualOnClassicalVector, base_gains_from
from piezohyd_gym.agents.rl.zoo_config import ENV_WRAPPERS, check_env_wrapper_names, vector_env_wrapper
from piezohyd_gym.envs.functional import action_to_voltage

N, T = 3, 120


class _Const:
    """A residual policy that outputs ``value`` (and sees the wrapped env)."""

    def __init__(self, value: float, **kw):
        self.value, self.kw = value, kw

    def wrap_vector_env(self, env):
        return ResidualOnClassicalVector(env, **self.kw)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full((np.asarray(obs).shape[0], 1), self.value, np.float32), state


@pytest.mark.parametrize("track, base", [("ideal", "inverse_ff_dob"), ("deploy", "feedforward_pi")])
def test_zero_residual_is_the_base_controller(track, base):
    tr = load_track(track)
    env = tr.make_vec(N, max_episode_steps=T)
    ref = rollout(track_controllers(tr, max_episode_steps=T)[base], N, 5000, env=env)
    got = rollout(_Const(0.0, base=base, track=track), N, 5000, env=env)
    np.testing.assert_array_equal(got.error, ref.error)
    np.testing.assert_array_equal(got.voltage, ref.voltage)


def test_the_correction_is_bounded_and_clipping_reported():
    tr = load_track("ideal")
    env = ResidualOnClassicalVector(tr.make_vec(N, max_episode_steps=T), bound=0.1)
    obs, _ = env.reset(seed=5000)
    assert obs.shape == (N, env.env.single_observation_space.shape[0] + 1)
    v_prev = np.zeros(N)
    for k in range(60):
        base = obs[:, -1].astype(np.float64)
        residual = 1.0 if k % 2 else -1.0
        obs, _, _, _, info = env.step(np.full((N, 1), residual * 3.0, np.float32))  # beyond [-1, 1]: clipped
        np.testing.assert_array_equal(info["base_action"], base.astype(np.float32))
        assert info["residual_clipped"].all()
        sent = np.clip(base + 0.1 * residual, -1, 1).astype(np.float32).astype(np.float64)
        np.testing.assert_allclose(info["voltage"], action_to_voltage(env.cfg, v_prev, sent)[0], rtol=0, atol=1e-9)
        v_prev = info["voltage"]


def test_scalar_equals_vector_row():
    tr = load_track("deploy")
    venv = ResidualOnClassicalVector(tr.make_vec(1, max_episode_steps=T), track="deploy")
    env = ResidualOnClassical(tr.make(max_episode_steps=T), track="deploy")
    ov, _ = venv.reset(seed=7)
    os_, _ = env.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(T - 1):
        np.testing.assert_array_equal(ov[0], os_)
        a = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
        ov, rv, *_ = venv.step(a)
        os_, rs, *_ = env.step(a[0])
        assert rv[0] == rs


def test_autoreset_restarts_the_base_controller():
    """Through two episodes per row (autoreset after 40 steps), zero residual equals the base
    controller told of each new episode, as every controller is."""
    tr = load_track("ideal")

    def run(with_wrapper: bool) -> np.ndarray:
        env = tr.make_vec(2, max_episode_steps=40)
        base = track_controllers(tr, max_episode_steps=40)["inverse_ff_dob"]
        if with_wrapper:
            env = ResidualOnClassicalVector(env, observe_base=False)
        obs, _ = env.reset(seed=11)
        state, start, errs = None, np.ones(2, bool), []
        for _ in range(80):
            if with_wrapper:
                action = np.zeros((2, 1), np.float32)
            else:
                action, state = base.predict(obs, state=state, episode_start=start)
            obs, _, term, trunc, info = env.step(action)
            start = term | trunc
            errs.append(info["tracking_error"])
        return np.array(errs)

    np.testing.assert_array_equal(run(True), run(False))


def test_named_as_an_env_wrapper_and_refused_after_another():
    name = "piezohyd_gym.agents.rl.residual.ResidualOnClassical"
    assert name in ENV_WRAPPERS
    spec = [{name: {"track": "deploy", "bound": 0.2}}]
    check_env_wrapper_names(spec)  # a model's record may name it without trust
    wrap = vector_env_wrapper(spec)
    env = wrap(load_track("deploy").make_vec(2, max_episode_steps=10))
    assert isinstance(env, ResidualOnClassicalVector) and env.bound == 0.2 and env.track == "deploy"
    after = vector_env_wrapper(["piezohyd_gym.wrappers.TrackingErrorFilter", name])
    with pytest.raises(ValueError, match="must be the first env_wrapper"):
        after(load_track("ideal").make_vec(2, max_episode_steps=10))


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"bound": 0.0}, r"bound must be in \(0, 2\]"),
        ({"base": "oracle_mpc"}, "base must be one of"),
        ({"track": "x"}, "unknown track"),
    ],
)
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        ResidualOnClassicalVector(gym.make_vec("PiezoHydraulic-v1", num_envs=1), **kw)


def test_a_residual_model_round_trips_and_is_evaluated(tmp_path, monkeypatch, capsys):
    """A tiny SAC trained on the wrapped env, saved in the safe format with its env_wrapper,
    loads without trust and is scored on a track by ``piezohyd evaluate``."""
    import json

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from piezohyd_gym.agents.rl.policy_file import export_policy
    from piezohyd_gym.agents.rl.zoo_config import algo_class
    from piezohyd_gym.cli.main import main as piezohyd

    spec = [{"piezohyd_gym.agents.rl.residual.ResidualOnClassical": {"track": "deploy", "bound": 0.2}}]
    tr = load_track("deploy")
    venv = VecNormalize(
        DummyVecEnv([lambda: ResidualOnClassical(tr.make(max_episode_steps=16), track="deploy", bound=0.2)])
    )
    model = algo_class("sac")(
        "MlpPolicy", venv, seed=0, device="cpu", learning_starts=8, batch_size=8, policy_kwargs={"net_arch": [8]}
    )
    model.learn(32)
    path = export_policy(model, venv, spec, tmp_path / "sac_s0.safetensors")
    monkeypatch.chdir(tmp_path)
    assert piezohyd(["evaluate", str(path), "--track", "deploy", "--quick", "--episodes", "2", "--no-oracle"]) == 0
    assert "sac_s0 on deploy/test: settled RMSE" in capsys.readouterr().out
    card = json.loads((tmp_path / "runs" / "evaluate" / "scorecards" / "deploy" / "sac_s0.json").read_text())
    assert card["kind"] == "sb3" and np.isfinite(card["metrics"]["rmse_settled"])


def test_an_ended_rows_final_observation_carries_the_base_action():
    """SB3 normalizes ``info["final_obs"]`` with the wrapped shape: the ended rows' last
    observations get the base action too (at that observation, from the ending episode)."""
    env = ResidualOnClassicalVector(load_track("deploy").make_vec(2, max_episode_steps=5), track="deploy")
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, _, term, trunc, info = env.step(np.zeros((2, 1), np.float32))
    assert (term | trunc).all()
    d = env.single_observation_space.shape[0]
    assert all(np.asarray(f).shape == (d,) for f in info["final_obs"]) and obs.shape == (2, d)
    assert all(-1.0 <= float(np.asarray(f)[-1]) <= 1.0 for f in info["final_obs"])


@pytest.mark.parametrize("track", ["ideal", "deploy"])
def test_piezohyd_train_with_the_residual_config(tmp_path, track):
    """``configs/sac_residual.yml`` trains on either track through episode ends (the final
    observations normalized in the wrapped shape) and records its wrappers, the base's gains
    those of the track trained on."""
    import json

    from piezohyd_gym.agents.rl.train import TrainArgs, train
    from piezohyd_gym.package_data import shipped_config

    train(
        TrainArgs(
            algo="sac",
            config=shipped_config("sac_residual.yml"),
            track=track,
            total_timesteps=240,
            n_envs=2,
            env_kwargs={"max_episode_steps": 40},
            eval_freq=0,
            log_dir=tmp_path / "run",
            model_out=tmp_path / "models" / "sac_s0.zip",
            curve_out=tmp_path / "curves" / "sac_s0.csv",
        )
    )
    meta = json.loads((tmp_path / "models" / "sac_s0.json").read_text())
    assert meta["track"]["name"] == track
    assert meta["env_wrapper"][0] == {
        "piezohyd_gym.agents.rl.residual.ResidualOnClassical": {"bound": 0.25, "track": track}
    }
    assert (tmp_path / "models" / "sac_s0.safetensors").is_file()


RES = "piezohyd_gym.agents.rl.residual.ResidualOnClassical"
FILTER = "piezohyd_gym.wrappers.TrackingErrorFilter"


@pytest.mark.parametrize(
    "spec, track, wanted",
    [
        ([{RES: {"bound": 0.25}}, FILTER], "ideal", [{RES: {"bound": 0.25, "track": "ideal"}}, FILTER]),
        ({RES: {"bound": 2.0}}, "deploy", {RES: {"bound": 2.0, "track": "deploy"}}),
        (RES, "deploy", {RES: {"track": "deploy"}}),
        ([{RES: {"track": "deploy"}}], "deploy", [{RES: {"track": "deploy"}}]),
        (FILTER, "deploy", FILTER),
        (None, "deploy", None),
    ],
)
def test_the_residual_base_takes_the_gains_of_the_track_trained_on(spec, track, wanted):
    assert base_gains_from(spec, track, "cfg") == wanted


def test_a_track_file_is_named_by_the_shipped_track_of_its_content_or_its_absolute_path(tmp_path, monkeypatch):
    from piezohyd_gym.package_data import shipped_config

    monkeypatch.chdir(tmp_path)
    Path("same.toml").write_bytes(shipped_config("track_deploy.toml").read_bytes())
    Path("mine.toml").write_bytes(shipped_config("track_deploy.toml").read_bytes() + b"# mine\n")
    assert base_gains_from({RES: {}}, "same.toml", "cfg") == {RES: {"track": "deploy"}}
    assert base_gains_from({RES: {}}, "mine.toml", "cfg") == {RES: {"track": str(tmp_path / "mine.toml")}}
    assert base_gains_from({RES: {"track": "deploy"}}, "same.toml", "cfg") == {RES: {"track": "deploy"}}
    with pytest.raises(ValueError, match="track 'deploy' is not the track trained on"):
        base_gains_from({RES: {"track": "deploy"}}, "mine.toml", "cfg")


@pytest.mark.parametrize(
    "spec, track, message",
    [
        (
            {RES: {"bound": 0.25}},
            None,
            "cfg: ResidualOnClassical names no track for its base's gains: train with --track T, or give track: "
            "in the config",
        ),
        (
            {RES: {"track": "nope"}},
            "deploy",
            "cfg: ResidualOnClassical's track: unknown track 'nope'; shipped: ideal, deploy, legacy_v0 "
            "(or a track file, *.toml)",
        ),
    ],
)
def test_a_residual_base_without_a_track_it_can_read_is_refused(spec, track, message):
    with pytest.raises(ValueError) as e:
        base_gains_from(spec, track, "cfg")
    assert str(e.value) == message


def test_a_config_naming_another_track_than_the_training_one_is_refused(tmp_path):
    from piezohyd_gym.agents.rl.train import TrainArgs, train
    from piezohyd_gym.errors import InputError

    with pytest.raises(ValueError) as e:
        base_gains_from([{RES: {"track": "deploy", "bound": 0.25}}], "ideal", "cfg")
    assert str(e.value) == (
        "cfg: ResidualOnClassical's track 'deploy' is not the track trained on ('ideal'); "
        "leave track out of the config to take the training track's gains"
    )
    cfg = tmp_path / "res.yml"
    cfg.write_text(
        "PiezoHydraulic-v0:\n  n_timesteps: 100\n  policy: MlpPolicy\n  env_wrapper:\n"
        f"    - {RES}: {{track: deploy, bound: 0.25}}\n",
        encoding="utf-8",
    )
    with pytest.raises(InputError) as e:
        train(TrainArgs(algo="sac", config=cfg, track="ideal", log_dir=tmp_path / "run", progress_bar=False))
    assert str(e.value).startswith(f"--config {cfg}: env_wrapper: ResidualOnClassical's track 'deploy' is not")
    assert not (tmp_path / "run").exists()
