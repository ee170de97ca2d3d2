"""piezohyd distill (agents/rl/dagger.py): the oracle's labels, the resumable rounds, the model
file the benchmark loads, and refused arguments."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from piezohyd_gym.agents.controllers.oracle import OracleMPC  # noqa: E402
from piezohyd_gym.agents.evaluation.rollout import rollout  # noqa: E402
from piezohyd_gym.agents.evaluation.tracks import load_track  # noqa: E402
from piezohyd_gym.agents.rl.dagger import DaggerArgs, round_seed, run_dagger, validation_seed  # noqa: E402
from piezohyd_gym.agents.rl.residual import ResidualOnClassicalVector  # noqa: E402
from piezohyd_gym.envs.functional import action_to_voltage  # noqa: E402
from piezohyd_gym.errors import InputError  # noqa: E402
from piezohyd_gym.wrappers import AbsoluteVoltageVector  # noqa: E402

TINY = {"rounds": 2, "episodes": 3, "steps": 30, "validation": 2, "epochs": 2, "net_arch": (16, 16)}


def _run(tmp_path, **kw):
    a = DaggerArgs(**{**TINY, **kw, "models": tmp_path / "models", "run_dir": tmp_path / "run"})
    lines: list[str] = []
    return a, run_dagger(a, log=lines.append), lines


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("dagger"))


class _Recorder:
    """The oracle alone, through the student's action wrapper, recording what it commands there."""

    def __init__(self, mode: str):
        self.mode, self.commands = mode, []

    def wrap_vector_env(self, env):
        self.oracle = OracleMPC(env)
        if self.mode == "absolute":
            return AbsoluteVoltageVector(env)
        if self.mode == "residual":
            return ResidualOnClassicalVector(env, track="deploy", bound=2.0)
        return env

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        a, plans = self.oracle.predict(obs, state=state, episode_start=episode_start)
        if self.mode == "absolute":  # the voltage the increment applies, as a command in [-1, 1]
            cfg = self.oracle.config
            v = action_to_voltage(cfg, self.oracle.batch.core.voltage_v, np.asarray(a, float)[:, 0])[0]
            a = (2 * (v - cfg.min_voltage_v) / (cfg.max_voltage_v - cfg.min_voltage_v) - 1).astype(np.float32)[:, None]
        elif self.mode == "residual":  # the correction of the base's increment (observed, entry 17)
            a = ((np.asarray(a, float) - obs[:, 17:18].astype(float)) / 2.0).astype(np.float32)
        self.commands.append(np.asarray(a)[:, 0])
        return a, plans


@pytest.mark.parametrize(
    "mode, kw, width",
    [
        ("absolute", None, 31),
        pytest.param("increments", {"increments": True}, 31, marks=pytest.mark.slow),
        pytest.param("residual", {"residual_bound": 2.0}, 32, marks=pytest.mark.slow),
    ],
)
def test_round_zero_is_the_oracles_own_rollout_labelled_by_it(tiny, tmp_path, mode, kw, width):
    a, res, _ = tiny if kw is None else _run(tmp_path, rounds=1, validation=0, **kw)
    assert a.mode == mode
    track = load_track(a.track)
    rec = _Recorder(mode)
    rollout(rec, a.episodes, round_seed(a.seed, 0), env=track.make_vec(a.episodes, max_episode_steps=a.steps))
    with np.load(a.folder / "round_0.npz") as z:
        x, y = z["x"], z["y"]
    assert x.shape == (a.episodes * a.steps, width)
    np.testing.assert_array_equal(y[:, 0], np.stack(rec.commands).reshape(-1))  # step-major, as recorded
    assert np.ptp(y) > 0.1
    assert res.rounds[0]["p_oracle"] == 1.0


def test_the_model_loads_as_a_safe_td3_model_and_acts_as_the_kept_student(tiny):
    from piezohyd_gym.agents.rl.models import load_sb3_controller

    a, res, _ = tiny
    assert res.model_path == a.models / "deploy" / "td3_dagger_s0.safetensors"
    ctrl = load_sb3_controller(res.model_path)
    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    assert meta["track"]["name"] == "deploy" and meta["approach"] == "dagger"
    assert meta["labels"] == 2 * a.episodes * a.steps and meta["oracle_label_wall_s"] > 0
    assert meta["best_round"] == res.best_round == int(np.argmin([r["validation_rmse"] for r in res.rounds]))
    ro = rollout(ctrl, 2, validation_seed(a.seed), env=load_track("deploy").make_vec(2))
    kept = np.sqrt(np.nanmean(ro.error[100:] ** 2))
    assert kept == pytest.approx(res.rounds[res.best_round]["validation_rmse"], rel=1e-4)  # SB3 rescales the action


def test_a_rerun_loads_the_finished_rounds(tiny, tmp_path):
    a, res, _ = tiny
    before = res.model_path.read_bytes()
    again = run_dagger(a, log=(lines := []).append)
    assert [ln.split(":")[0].strip() for ln in lines] == ["round 0", "round 1"] and all("loaded" in ln for ln in lines)
    assert again.model_path.read_bytes() == before
    more = run_dagger(DaggerArgs(**{**TINY, "rounds": 3, "models": a.models, "run_dir": a.folder}), log=lines.append)
    assert len(more.rounds) == 3 and more.rounds[2]["p_oracle"] == a.beta**2 and "loaded" not in lines[-1]
    with pytest.raises(InputError, match=re.escape(f"{a.folder}: holds a run with other arguments")):
        run_dagger(DaggerArgs(**{**TINY, "epochs": 3, "models": a.models, "run_dir": a.folder}))


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"rounds": 10}, "--rounds: at most 9, got 10"),
        ({"beta": 1.0}, "DaggerArgs.beta must be a number in (0, 1), got 1.0"),
        ({"residual_bound": 2.5}, "DaggerArgs.residual_bound must be a number in [0, 2], got 2.5"),
        ({"seed": 100}, "--seed: at most 99"),
        ({"episodes": 1001}, "--episodes and --validation: at most 1000 each"),
    ],
)
def test_bad_arguments_are_refused_by_name(kw, message):
    with pytest.raises(InputError, match=re.escape(message)):
        DaggerArgs(**kw)


def test_a_v0_track_is_refused(tmp_path):
    with pytest.raises(InputError, match=re.escape("--track legacy_v0: the oracle's distillation is built for")):
        _run(tmp_path, track="legacy_v0")


def test_the_cli_error_is_one_line(capsys):
    from piezohyd_gym.cli.main import main

    assert main(["distill", "--rounds", "12"]) == 2
    assert capsys.readouterr().err.strip() == "piezohyd distill: error: --rounds: at most 9, got 12"
