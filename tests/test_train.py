"""Training: YAML configs, a smoke run (save, reload, predict), resume from a checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from piezohyd_gym.agents.rl.callbacks import latest_checkpoint, read_curve, write_curve  # noqa: E402
from piezohyd_gym.agents.rl.models import load_sb3_controller, vecnormalize_path  # noqa: E402
from piezohyd_gym.agents.rl.train import TrainArgs, train  # noqa: E402
from piezohyd_gym.agents.rl.zoo_config import load_algo_config, parse_dict_expr  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHORT_ENV = {"max_episode_steps": 100}

PPO_TINY = """\
PiezoHydraulic-v0:
  n_timesteps: 2048
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {max_episode_steps: 100}
  n_steps: 256
  batch_size: 256
  n_epochs: 2
  gamma: 0.98
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh)"
"""

SAC_TINY = """\
PiezoHydraulic-v0:
  n_timesteps: 400
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: false
  env_kwargs: {max_episode_steps: 100}
  buffer_size: 5000
  learning_starts: 100
  batch_size: 32
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  policy_kwargs: "dict(net_arch=[16, 16])"
"""


def _cfg(tmp_path: Path, text: str, name: str = "tiny.yml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _args(tmp_path: Path, cfg: Path, algo: str = "ppo", **kw) -> TrainArgs:
    base = dict(
        algo=algo,
        seed=3,
        config=cfg,
        eval_freq=1024,
        n_eval_episodes=2,
        checkpoint_freq=1024,
        log_dir=tmp_path / "run",
        model_out=tmp_path / "models" / f"{algo}_s3.zip",
        curve_out=tmp_path / "curves" / f"{algo}_s3.csv",
        progress_bar=False,
    )
    base.update(kw)
    return TrainArgs(**base)


# --------------------------------------------------------------------------- configs
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_shipped_configs_parse(algo):
    cfg = load_algo_config(REPO / "configs" / f"{algo}.yml", algo)
    assert cfg.n_timesteps > 0 and cfg.n_envs >= 1
    assert 0 < cfg.hyperparams["gamma"] <= 1
    assert "net_arch" in cfg.hyperparams["policy_kwargs"]


@pytest.mark.parametrize(
    "name, algo, policy",
    [
        ("sac_residual", "sac", "MlpPolicy"),
        ("tqc_residual", "tqc", "MlpPolicy"),
        ("ppo_lstm_residual", "ppo_lstm", "MlpLstmPolicy"),
    ],
)
def test_the_residual_configs_parse_for_their_algorithm(name, algo, policy):
    cfg = load_algo_config(REPO / "configs" / f"{name}.yml", algo)
    assert cfg.policy == policy and cfg.env_wrapper[0] == {
        "piezohyd_gym.agents.rl.residual.ResidualOnClassical": {"bound": 0.25}
    }  # no track: piezohyd train --track gives the base its gains
    with pytest.raises(ValueError, match=f"unknown key .* for {'TD3' if algo != 'td3' else 'PPO'}"):
        load_algo_config(REPO / "configs" / f"{name}.yml", "td3" if algo != "td3" else "ppo")


TQC_TINY = SAC_TINY.replace(
    'policy_kwargs: "dict(net_arch=[16, 16])"',
    'top_quantiles_to_drop_per_net: 1\n  policy_kwargs: "dict(net_arch=[16, 16], n_quantiles=5, n_critics=2)"',
)
LSTM_TINY = (
    PPO_TINY.replace("policy: 'MlpPolicy'", "policy: 'MlpLstmPolicy'")
    .replace("n_timesteps: 2048", "n_timesteps: 512")
    .replace("n_steps: 256", "n_steps: 128")
    .replace("activation_fn=nn.Tanh)", "activation_fn=nn.Tanh, lstm_hidden_size=8)")
)


@pytest.mark.parametrize("algo, text", [("tqc", TQC_TINY), ("ppo_lstm", LSTM_TINY)])
def test_sb3_contrib_agents_train_and_act_from_their_safe_file(tmp_path, algo, text):
    """TQC and RecurrentPPO through piezohyd train: the safe file next to the zip acts as the
    trained model over a whole evaluation rollout (the LSTM's state carried by the rollout)."""
    from piezohyd_gym.agents.evaluation.rollout import rollout
    from piezohyd_gym.agents.rl.models import NormalizedPolicy

    a = _args(tmp_path, _cfg(tmp_path, text), algo=algo, eval_freq=0, checkpoint_freq=0)
    res = train(a)
    assert json.loads(a.model_out.with_suffix(".json").read_text())["algo"] == algo
    safe = load_sb3_controller(a.model_out)
    assert safe.path == a.model_out.with_suffix(".safetensors") and safe.algo == algo
    live = NormalizedPolicy(res.model, safe.vecnormalize)
    kw = {"max_episode_steps": 60}
    got, want = rollout(safe, 3, 500, env_kwargs=kw), rollout(live, 3, 500, env_kwargs=kw)
    assert np.array_equal(got.voltage, want.voltage) and np.isfinite(got.voltage).all()


def test_unknown_yaml_key_is_refused_by_name(tmp_path):
    p = _cfg(tmp_path, PPO_TINY + "  learning_rat: 0.001\n")
    with pytest.raises(ValueError, match="learning_rat"):
        load_algo_config(p, "ppo")
    p = _cfg(tmp_path, PPO_TINY.replace("PiezoHydraulic-v0:", "Pendulum-v1:"), "other.yml")
    with pytest.raises(ValueError, match="Pendulum-v1"):
        load_algo_config(p, "ppo")
    # a SAC-only key is unknown to PPO
    p = _cfg(tmp_path, PPO_TINY + "  buffer_size: 1000\n", "ppo_buf.yml")
    with pytest.raises(ValueError, match="buffer_size"):
        load_algo_config(p, "ppo")


def test_policy_kwargs_parser_is_safe():
    import torch.nn as nn

    assert parse_dict_expr("dict(net_arch=dict(pi=[64, 64], vf=[32]), log_std_init=-1.0, activation_fn=nn.ReLU)") == {
        "net_arch": {"pi": [64, 64], "vf": [32]},
        "log_std_init": -1.0,
        "activation_fn": nn.ReLU,
    }
    for bad in ("__import__('os').system('true')", "dict(a=open('x'))", "dict(**x)", "dict(a=os.sep)", "[1, 2]"):
        with pytest.raises(ValueError):
            parse_dict_expr(bad)


# ------------------------------------------------------------------------- training
def test_smoke_training_saves_reloads_and_predicts(tmp_path):
    a = _args(tmp_path, _cfg(tmp_path, PPO_TINY))
    res = train(a)
    assert res.num_timesteps >= 2048 and res.resumed_from is None
    assert a.model_out.exists() and vecnormalize_path(a.model_out).exists()
    meta = json.loads(a.model_out.with_suffix(".json").read_text())
    assert meta["algo"] == "ppo" and meta["num_timesteps"] == res.num_timesteps
    assert meta["cpu_time_s"] > 0 and meta["wall_time_s"] > 0  # the budget: steps, wall and CPU time
    # provenance: the resolved env config matches what the current code builds, and the run's machine/code
    from piezohyd_gym.agents.rl.provenance import env_config_mismatch
    from piezohyd_gym.envs.config import EnvConfig

    assert set(meta["env_config"]) == set(EnvConfig.field_names())
    assert env_config_mismatch(meta) == []
    assert meta["machine"]["cores"] >= 1 and meta["machine"]["cpu"] and meta["torch_threads"] == 1
    assert meta["package_version"] and "git_commit" in meta
    curve = read_curve(tmp_path / "run" / "learning_curve.csv")
    assert [r["timesteps"] for r in curve][0] == 0 and curve[-1]["timesteps"] == res.num_timesteps
    assert np.isfinite([r["rmse"] for r in curve]).all()
    assert read_curve(a.curve_out) == curve
    assert (tmp_path / "run" / "evaluations.npz").exists()
    assert list((tmp_path / "run").glob("PPO_*/events.out.tfevents.*")), "no TensorBoard log"
    # reload (with its VecNormalize statistics) and predict a batch
    ctrl = load_sb3_controller(a.model_out)
    assert ctrl.path == a.model_out.with_suffix(".safetensors")  # the safe file written next to the zip
    assert ctrl.vecnormalize is not None
    obs = np.zeros((5, 17), np.float32)
    act, state = ctrl.predict(obs, deterministic=True)
    assert act.shape == (5, 1) and np.all(np.abs(act) <= 1) and state is None
    # normalization applied: the raw model sees other inputs
    act_raw, _ = ctrl.model.predict(obs, deterministic=True)
    assert not np.allclose(act, act_raw) or np.allclose(ctrl.vecnormalize.obs_rms.mean, 0)


class _Stop(Exception):
    pass


class _StopAt(BaseCallback):
    def __init__(self, n: int):
        super().__init__()
        self.n = n

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.n:
            raise _Stop
        return True


@pytest.mark.slow
def test_interrupted_training_resumes_from_checkpoint(tmp_path):
    cfg = _cfg(tmp_path, PPO_TINY)
    a = _args(tmp_path, cfg, total_timesteps=4096)
    with pytest.raises(_Stop):
        train(a, extra_callbacks=[_StopAt(2600)])  # "killed" mid-rollout after 2600 steps
    found = latest_checkpoint(a.log_dir)
    assert found is not None and found[1]["num_timesteps"] == 2048
    assert (found[0] / "vecnormalize.pkl").exists()
    before = read_curve(a.log_dir / "learning_curve.csv")
    assert [r["timesteps"] for r in before] == [0, 1024, 2048]
    assert not a.model_out.exists()  # only a finished run writes the model
    # as if the dead run had evaluated once more past its checkpoint, and had run 500 s by it
    write_curve(a.log_dir / "learning_curve.csv", before + [dict(before[-1], timesteps=2560, mean_reward=999.0)])
    state = json.loads((found[0] / "state.json").read_text())
    assert 0 < state["cpu_time_s"]
    (found[0] / "state.json").write_text(json.dumps(dict(state, wall_time_s=500.0, cpu_time_s=300.0)))

    seen = []
    res = train(a, on_resume=lambda folder, steps: seen.append((folder.name, steps)))  # the same command again
    assert res.resumed_from == 2048 and res.num_timesteps == 4096
    assert seen == [("step_0000002048", 2048)]  # told before it trains
    assert res.model.num_timesteps == 4096
    after = read_curve(a.log_dir / "learning_curve.csv")
    ts = [r["timesteps"] for r in after]
    assert ts[:3] == [0, 1024, 2048] and ts[-1] == 4096 and len(after) > len(before)
    assert all(x < y for x, y in zip(ts, ts[1:])), ts  # the lost row at 2560 is gone
    assert 999.0 not in [r["mean_reward"] for r in after]
    assert after[:3] == before  # finished work kept as it was
    assert all(r["wall_time_s"] > 500.0 for r in after[3:])  # wall time continues from the checkpoint's
    meta = json.loads(a.model_out.with_suffix(".json").read_text())
    assert meta["wall_time_s"] > 500.0 and meta["cpu_time_s"] > 300.0  # and CPU time from the checkpoint's
    assert np.load(a.log_dir / "evaluations.npz")["timesteps"].tolist() == ts
    # finished: rerunning does no work
    again = train(a)
    assert again.resumed_from == 4096 and again.num_timesteps == 4096


def test_run_killed_before_its_first_checkpoint_restarts_with_a_fresh_curve(tmp_path):
    """The dead run's evaluations neither stay in the curve nor make the rerun skip its own."""
    a = _args(tmp_path, _cfg(tmp_path, PPO_TINY), total_timesteps=1024, eval_freq=512, checkpoint_freq=2048)
    with pytest.raises(_Stop):
        train(a, extra_callbacks=[_StopAt(300)])  # killed after the evaluation at step 0, before any checkpoint
    assert latest_checkpoint(a.log_dir) is None
    dead = read_curve(a.log_dir / "learning_curve.csv")
    assert [r["timesteps"] for r in dead] == [0]
    # mark the dead run's row (as if it had differed, and taken long)
    write_curve(a.log_dir / "learning_curve.csv", [dict(dead[0], mean_reward=999.0, wall_time_s=5000.0)])

    res = train(a)
    assert res.resumed_from is None and res.num_timesteps == 1024
    curve = read_curve(a.log_dir / "learning_curve.csv")
    assert [r["timesteps"] for r in curve] == [0, 512, 1024]
    assert 999.0 not in [r["mean_reward"] for r in curve] and curve[0]["mean_reward"] == dead[0]["mean_reward"]
    wall = [r["wall_time_s"] for r in curve]
    assert all(x < y for x, y in zip(wall, wall[1:])) and wall[-1] < 5000.0
    assert read_curve(a.curve_out) == curve
    assert np.load(a.log_dir / "evaluations.npz")["timesteps"].tolist() == [0, 512, 1024]


def test_off_policy_checkpoint_keeps_replay_buffer(tmp_path):
    cfg = _cfg(tmp_path, SAC_TINY)
    a = _args(tmp_path, cfg, algo="sac", total_timesteps=200, eval_freq=0, checkpoint_freq=100)
    train(a)
    folder, state = latest_checkpoint(a.log_dir)
    assert state["num_timesteps"] == 200 and (folder / "replay_buffer.pkl").exists()
    res = train(_args(tmp_path, cfg, algo="sac", total_timesteps=400, eval_freq=0, checkpoint_freq=100))
    assert res.resumed_from == 200 and res.num_timesteps == 400
    assert res.model.replay_buffer.size() * 2 == 400  # 2 envs: the first 200 steps were kept


def test_no_resume_starts_from_scratch(tmp_path):
    cfg = _cfg(tmp_path, SAC_TINY)
    a = _args(tmp_path, cfg, algo="sac", total_timesteps=200, eval_freq=0, checkpoint_freq=100)
    train(a)
    res = train(_args(tmp_path, cfg, algo="sac", total_timesteps=200, eval_freq=0, checkpoint_freq=100, resume=False))
    assert res.resumed_from is None and res.num_timesteps == 200


# ----------------------------------------------------------------------- --env-kwarg
@pytest.mark.parametrize(
    "text, expected",
    [
        ("ambient_pressure=1e5", ("ambient_pressure", 100000.0)),
        ("ambient_pressure=1.0e5", ("ambient_pressure", 100000.0)),
        ("ambient_pressure=2.07e5", ("ambient_pressure", 207000.0)),
        ("n_preview=-3", ("n_preview", -3)),
        (" observe_ambient = True ", ("observe_ambient", True)),
        ("ambient_pressure=None", ("ambient_pressure", None)),
        ("ambient_range=(0, 2.07e5)", ("ambient_range", (0, 207000.0))),
        ("ambient_range=[0, 1e5]", ("ambient_range", [0, 100000.0])),
        ("method=trbdf2", ("method", "trbdf2")),
        ("params='1e5'", ("params", "1e5")),  # quoted: a string, as in Python
        ("params=", ("params", "")),
    ],
)
def test_env_kwarg_values_are_read_like_python(text, expected):
    from piezohyd_gym.agents.rl.train import parse_env_kwarg

    got = parse_env_kwarg(text)
    assert got == expected and type(got[1]) is type(expected[1])


def test_env_kwarg_errors_name_the_keyword(capsys):
    from piezohyd_gym.agents.rl.train import EnvKwargError, check_env_kwargs, parse_env_kwarg
    from piezohyd_gym.envs.config import EnvConfig

    with pytest.raises(ValueError) as e:
        parse_env_kwarg("ambient_pressure")
    assert str(e.value) == "expected KEY=VALUE, got 'ambient_pressure'"
    with pytest.raises(ValueError) as e:
        parse_env_kwarg("1x=3")
    assert str(e.value) == "--env-kwarg 1x=3: '1x' is not a keyword name"
    # the CLI reports it as a usage error, one line with the message, exit 2
    from piezohyd_gym.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["train", "--env-kwarg", "ambient_pressure"])
    assert e.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        "piezohyd train: error: argument --env-kwarg: expected KEY=VALUE, got 'ambient_pressure'"
    )

    def msg(config, cli, where="c.yml"):
        with pytest.raises(EnvKwargError) as e:
            check_env_kwargs(config, cli, where)
        return str(e.value)

    assert msg({}, {"ambient_presure": 1e5}) == (
        "--env-kwarg ambient_presure=100000.0: PiezoHydraulic-v0 got unknown keyword argument 'ambient_presure'; "
        f"valid keyword arguments are: render_mode, {', '.join(EnvConfig.field_names())}"
    )
    assert msg({}, {"ambient_pressure": "1e5x"}) == (
        "--env-kwarg ambient_pressure='1e5x': ambient_pressure must be a number, got '1e5x'"
    )
    assert msg({}, {"ambient_pressure": 1e5, "max_voltage_v": -3}) == (
        "--env-kwarg max_voltage_v=-3: the voltage range must contain the rest voltage 0 V: need "
        "min_voltage_v <= 0 < max_voltage_v, got [0.0, -3.0]"
    )
    assert msg({}, {"params": "nope"}) == (
        "--env-kwarg params='nope': params: unknown parameter set 'nope': not a .toml file and not one of "
        "['calibrated', 'calibrated_energy', 'calibrated_v1', 'paper', 'paper_refit', 'uncalibrated', "
        "'uncalibrated_energy', 'uncalibrated_v1']"
    )
    assert msg({"method": "rk4"}, {"ambient_pressure": 1e5}) == (
        "c.yml: env_kwargs: method must be one of ('trbdf2', 'ros2', 'crank_nicolson', 'backward_euler'), got 'rk4'"
    )
    check_env_kwargs({}, {"ambient_pressure": 1e5, "ambient_range": (0, 2.07e5)})  # fine


def test_train_cli_reports_a_bad_env_kwarg_before_training(tmp_path, capsys):
    from piezohyd_gym.cli.main import build_parser, main

    run = tmp_path / "run"
    argv = [
        "train",
        "--log-dir",
        str(run),
        "--results",
        str(tmp_path / "res"),
        "--no-progress-bar",
        "--env-kwarg",
        "ambient_pressure=1e5",
        "--env-kwarg",
        "ambient_pressure=-5e5",
    ]
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        "piezohyd train: error: --env-kwarg ambient_pressure=-500000.0: ambient_pressure must be >= "
        "-101325.0 Pa (vacuum), got -500000.0\n"
    )
    assert not run.exists()  # nothing started
    from piezohyd_gym.cli.train import args_from_namespace

    ns = build_parser().parse_args(
        ["train", "--env-kwarg", "ambient_pressure=1.0e5", "--env-kwarg", "observe_ambient=True"]
    )
    assert args_from_namespace(ns).env_kwargs == {"ambient_pressure": 100000.0, "observe_ambient": True}
