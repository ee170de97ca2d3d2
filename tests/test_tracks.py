"""The benchmark tracks (configs/track_*.toml): loading, frozen seed blocks, the track run, the
live oracle and its cache, scorecards, the leaderboard, and piezohyd benchmark / evaluate on them."""

from __future__ import annotations

import csv
import dataclasses
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from piezohyd_gym.agents.benchmark import generalization
from piezohyd_gym.agents.benchmark.scorecard import leaderboard_markdown, read_scorecards
from piezohyd_gym.agents.benchmark.track_run import (
    APPROACHES,
    ORACLE,
    oracle_key,
    pending_approaches,
    run_track,
    track_controllers,
)
from piezohyd_gym.agents.evaluation.stats import paired_gap_closed
from piezohyd_gym.agents.evaluation.tracks import (
    SEED_USES,
    TRACKS,
    check_not_test_seeds,
    clear_of_test_blocks,
    frozen_blocks,
    load_track,
    shipped_tracks,
)
from piezohyd_gym.cli.main import main as piezohyd
from piezohyd_gym.errors import InputError

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------ loading
@pytest.mark.parametrize("name", TRACKS)
def test_shipped_track_loads_and_builds(name):
    tr = load_track(name)
    assert tr.name == name and tr.path.name == f"track_{name}.toml" and len(tr.digest) == 64
    env = tr.make_vec(2, max_episode_steps=5)
    assert env.unwrapped.config.max_episode_steps == 5
    env.close()


def test_tracks_are_what_they_say():
    t = shipped_tracks()
    ideal, deploy, legacy = t["ideal"].config(), t["deploy"].config(), t["legacy_v0"].config()
    assert (
        t["ideal"].env_id == t["deploy"].env_id == "PiezoHydraulic-v1" and t["legacy_v0"].env_id == "PiezoHydraulic-v0"
    )
    assert ideal.params.name == deploy.params.name == "calibrated_v1" and ideal.seat_model == "rubber"
    assert ideal.sensor_noise == (0.0, 0.0, 0.0) and ideal.observation_delay_steps == 0 and not ideal.randomize.entries
    # deploy: every sensor effect on, a delay of one step, plant variation, a temperature range
    assert all(x > 0 for x in deploy.sensor_noise) and deploy.sensor_bandwidth_hz == 5000.0
    assert all(x > 0 for x in deploy.sensor_resolution) and deploy.observation_delay_steps == 1
    assert deploy.randomize.preset == "robust_v1" and deploy.temperature_range_k == (-1.0, 0.1)
    assert set(t["deploy"].sources) == {"displacement", "pressure", "adc"}
    assert legacy.params.name == "calibrated"


def _write(tmp_path, body: str) -> Path:
    p = tmp_path / "t.toml"
    p.write_text(textwrap.dedent(body))
    return p


GOOD = """
[track]
name = "mine"
title = "t"
env_id = "PiezoHydraulic-v1"
gains = "classical_ideal.toml"
reference = "inverse_ff_dob"
[env]
{env}
[seeds]
test = {test}
test_extended = [60000, 10]
"""


def test_track_file_by_path(tmp_path):
    tr = load_track(_write(tmp_path, GOOD.format(env="sensor_noise = [1e-6, 0.0, 0.0]", test="[61000, 5]")))
    assert tr.name == "mine" and tr.config().sensor_noise == (1e-6, 0.0, 0.0) and str(tr.test) == "61000-61004"


@pytest.mark.parametrize(
    "env, test, match",
    [
        ("", "[10, 5]", r"test block 10-14 meets the seeds of piezohyd gains"),
        ("", "[20500, 5]", r"test block 20500-20504 meets the seeds of generalization"),
        ("", "[60005, 5]", r"test 60005-60009 and test_extended 60000-60009 overlap"),
        ("", "[61000, 0]", r"seed block must have first >= 0 and count >= 1"),
        ("", "61000", r"\[seeds\] test must be \[first, episodes\]"),
        ("bogus_keyword = 1", "[61000, 5]", r"\[env\] .*bogus_keyword"),
    ],
)
def test_track_file_errors(tmp_path, env, test, match):
    with pytest.raises(InputError, match=match):
        load_track(_write(tmp_path, GOOD.format(env=env, test=test)))


def test_track_file_structure_errors(tmp_path):
    with pytest.raises(InputError, match=r"unknown track 'nope'; shipped: ideal, deploy, legacy_v0"):
        load_track("nope")
    with pytest.raises(InputError, match=r"unknown section \[extra\]"):
        load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 5]") + "[extra]\n"))
    with pytest.raises(InputError, match=r"missing keys in \[track\]: \['reference'\]"):
        load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 5]").replace('reference = "inverse_ff_dob"', "")))
    with pytest.raises(InputError, match=r"unknown keys in \[seeds\]: \['train'\]"):
        load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 5]") + "train = [0, 1]\n"))


def test_digest_is_the_files_content(tmp_path):
    a = load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 5]")))
    b = load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 6]")))
    assert (
        a.digest != b.digest and a.digest == load_track(_write(tmp_path, GOOD.format(env="", test="[61000, 5]"))).digest
    )


# ------------------------------------------------------------------------ frozen seeds
def _used_blocks() -> list[tuple[str, int, int]]:
    """Every block of episode seeds the trainers, tuners and gain tuning use, read from them."""
    from piezohyd_gym.agents.hpo.tune import TuneSpec
    from piezohyd_gym.agents.rl import dagger
    from piezohyd_gym.agents.rl.train import TrainArgs
    from piezohyd_gym.cli.gains import TUNING_EPISODES, TUNING_SEED
    from piezohyd_gym.studies.sensitivity import SEED as SENSITIVITY_SEED

    out = []
    for cls in (TrainArgs, TuneSpec):
        f = {x.name: x for x in dataclasses.fields(cls)}
        out.append((f"{cls.__name__} eval", f["eval_seed"].default, f["n_eval_episodes"].default))
    out.append(("gains", TUNING_SEED.lo, TUNING_SEED.hi - TUNING_SEED.lo + 1))
    assert TUNING_EPISODES.hi + TUNING_SEED.lo <= 10_000
    lo, hi = generalization.SEED_BLOCK
    out.append(("generalization", lo, hi - lo + 1))
    for c in generalization.CONDITIONS:
        out.append((f"generalization {c.name}", c.seed, 100))
    out.append(("sensitivity", SENSITIVITY_SEED, 100))
    last = dagger.validation_seed(dagger.MAX_SEEDS - 1) + dagger.MAX_EPISODES
    assert dagger.round_seed(dagger.MAX_SEEDS - 1, dagger.MAX_ROUNDS - 1) + dagger.MAX_EPISODES <= last
    out.append(("distill rounds and validation", dagger.SEED_BLOCK, last - dagger.SEED_BLOCK))
    for meta in sorted((REPO / "results" / "models").glob("**/*.json")):  # the shipped models' training envs
        d = json.loads(meta.read_text())
        if "seed" in d:
            out.append((meta.stem, int(d["seed"]), int(d.get("n_envs", 16))))
    return out


def test_frozen_blocks_are_disjoint_from_every_training_tuning_and_selection_block():
    used = _used_blocks()
    assert len(used) > 10
    for name, block in frozen_blocks():
        for what, first, count in used:
            assert not block.overlaps(first, count), f"{name} {block} meets {what} {first}+{count}"
        for what, lo, hi in SEED_USES:
            assert not block.overlaps(lo, hi - lo + 1), (name, what)
    blocks = [b for _, b in frozen_blocks()]
    for i, a in enumerate(blocks):
        for b in blocks[i + 1 :]:
            assert not a.overlaps(b.first, b.count), (a, b)


def test_refusing_test_seeds():
    with pytest.raises(
        InputError, match=r"^x: seeds 12050-12059 meet the frozen test block ideal/test \(12000-12099\)"
    ):
        check_not_test_seeds(12050, 10, "x")
    check_not_test_seeds(0, 9_999, "x")  # the gain tuning's range is clear
    assert clear_of_test_blocks(12000 - 3, 8) not in range(11_990, 12_100) and clear_of_test_blocks(5, 8) == 5


def test_train_refuses_a_seed_in_a_test_block(tmp_path):
    from piezohyd_gym.agents.rl.train import TrainArgs, train

    with pytest.raises(
        InputError, match=r"--seed 13000 \(the 8 training envs are seeded seed \+ i\): seeds 13000-13007"
    ):
        train(TrainArgs(algo="ppo", seed=13000, total_timesteps=10, log_dir=tmp_path / "r", n_envs=8))


def test_gains_refuse_a_test_block():
    from piezohyd_gym.agents.controllers.gains import run_tuning

    with pytest.raises(ValueError, match="tuning episodes must have seeds below 10000"):
        run_tuning(["constant_voltage"], n_episodes=4, seed=12000, track="ideal")


# ------------------------------------------------------------------------------ statistics
def test_gap_closed():
    rng = np.random.default_rng(0)
    cnt = np.full(30, 100.0)
    ref, best = rng.uniform(1, 2, 30) * cnt, rng.uniform(0.01, 0.1, 30) * cnt
    for x, want in ((ref, 0.0), (best, 1.0)):
        share, lo, hi = paired_gap_closed(x, cnt, ref, cnt, best, cnt)
        assert share == pytest.approx(want) and lo <= share <= hi
    mid = (np.sqrt(ref.sum()) * 0.5 + np.sqrt(best.sum()) * 0.5) ** 2 / ref.sum() * ref
    assert paired_gap_closed(mid, cnt, ref, cnt, best, cnt)[0] == pytest.approx(0.5)
    assert np.isnan(paired_gap_closed(ref, cnt, ref, cnt, ref, cnt)[0])  # the oracle no better: undefined
    with pytest.raises(ValueError, match="one length"):
        paired_gap_closed(ref[:3], cnt, ref, cnt, best, cnt)


# --------------------------------------------------------------------------- the track run
@pytest.fixture(scope="module")
def deploy_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("tracks")
    kw = dict(
        quick=True, n_episodes=2, out_dir=root / "tracks", scorecard_dir=root / "cards", oracle_cache=root / "oracle"
    )
    first = run_track("deploy", **kw)
    again = run_track("deploy", **kw)
    return root, first, again


def test_track_run_has_every_row_and_the_oracle(deploy_run):
    root, res, again = deploy_run
    names = [r["controller"] for r in res.rows]
    assert set(names) == {*track_controllers("deploy"), ORACLE}
    by = {r["controller"]: r for r in res.rows}
    assert by["inverse_ff_dob"]["ratio"] == pytest.approx(1.0) and by[ORACLE]["gap_closed"] == pytest.approx(1.0)
    assert by[ORACLE]["rmse_settled"] < by["inverse_ff_dob"]["rmse_settled"]
    assert res.oracle_status.startswith("live") and again.oracle_status.startswith("cached")
    np.testing.assert_array_equal(again.rollouts[ORACLE].error, res.rollouts[ORACLE].error)
    md = (root / "tracks" / "deploy" / "track.md").read_text()
    assert "| td3_dagger | sb3 | pending: not trained on this track yet (issue 26)" in md and "declared exception" in md
    assert len(list((root / "oracle").glob("deploy_*.npz"))) == 1


@pytest.mark.parametrize(
    "names, pending",
    [
        ([], APPROACHES),
        (
            ["td3_dagger_res_s0", "td3_dagger_res_ft_s3", "inverse_ff_dob"],
            ("td3_dagger", "sac_residual", "tqc_residual", "ppo_lstm_residual"),
        ),
        # a seed's name, not a prefix: td3_dagger_res_s0 is no seed of td3_dagger
        (
            ["td3_dagger_res_s0", "tqc_residual_s1", "ppo_lstm_residual_s0"],
            ("td3_dagger", "td3_dagger_res_ft", "sac_residual"),
        ),
    ],
)
def test_the_approaches_without_a_seed_are_pending(names, pending):
    assert pending_approaches(names) == pending


def test_scorecards_and_leaderboard(deploy_run):
    root, res, _ = deploy_run
    cards = read_scorecards(root / "cards")
    assert {c["controller"] for c in cards} == {r["controller"] for r in res.rows}
    c = next(c for c in cards if c["controller"] == "feedforward_pi")
    assert c["track"]["name"] == "deploy" and c["test_set"] == {
        "name": "test",
        "first_seed": 13000,
        "episodes": 2,
        "steps": 200,
    }
    assert c["env"]["id"] == "PiezoHydraulic-v1" and len(c["env"]["fingerprint"]) > 8 and c["package"]["version"]
    assert c["metrics"]["rmse_settled"] == pytest.approx(
        next(r for r in res.rows if r["controller"] == "feedforward_pi")["rmse_settled"]
    )
    board = leaderboard_markdown(cards)
    assert "## `deploy` / `test` (2 episodes x 200 steps)" in board and board.index(f"| 1 | {ORACLE} |") > 0


def test_oracle_key_names_what_it_depends_on():
    a, b = load_track("ideal"), load_track("deploy")
    fp = a.config().fingerprint()
    k = oracle_key(a, 12000, 8, 200, fp)
    assert k == oracle_key(a, 12000, 8, 200, fp)
    assert (
        len({k, oracle_key(b, 12000, 8, 200, fp), oracle_key(a, 12001, 8, 200, fp), oracle_key(a, 12000, 8, 201, fp)})
        == 4
    )


def test_a_missing_oracle_is_named(tmp_path):
    res = run_track("ideal", quick=True, n_episodes=2, out_dir=tmp_path, oracle=False)
    assert ORACLE not in res.rollouts and res.oracle_status == "not run (--no-oracle)"
    md = (tmp_path / "ideal" / "track.md").read_text()
    assert f"| {ORACLE} | oracle | missing: not run (--no-oracle) |" in md
    with open(tmp_path / "ideal" / "track.csv", newline="") as f:
        row = next(r for r in csv.DictReader(f) if r["controller"] == ORACLE)
    assert row["kind"] == "oracle" and row["note"] == "missing: not run (--no-oracle)" and row["rmse_settled"] == ""


# ------------------------------------------------------------------------------ the CLI
def test_cli_benchmark_tracks(tmp_path, capsys):
    assert (
        piezohyd(
            ["benchmark", "--track", "ideal", "--quick", "--episodes", "2", "--no-oracle", "--results", str(tmp_path)]
        )
        == 0
    )
    assert (tmp_path / "tracks" / "ideal" / "track.md").is_file() and (tmp_path / "leaderboard.md").is_file()
    assert (tmp_path / "scorecards" / "ideal" / "inverse_ff_dob.json").is_file()
    # the shipped learned controllers of the track (results/models/ideal/) are scored by default
    from piezohyd_gym.agents.benchmark.track_run import track_models_dir
    from piezohyd_gym.agents.rl.models import model_files
    from piezohyd_gym.agents.rl.policy_file import model_stem

    shipped = track_models_dir("ideal")
    assert shipped is not None and shipped.name == "ideal"
    md = (tmp_path / "tracks" / "ideal" / "track.md").read_text()
    for p in model_files(shipped):
        assert f"| {model_stem(p)} |" in md
    capsys.readouterr()
    assert piezohyd(["benchmark", "--track", "legacy_v0", "ideal"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "piezohyd benchmark: error: --track legacy_v0 runs the first rounds' benchmark on its own; name it alone"
    ]
    assert piezohyd(["benchmark", "--track", "nope"]) == 2


def _policy_module(tmp_path) -> str:
    (tmp_path / "tiny_policy_mod.py").write_text(
        "import numpy as np\n\ndef act(obs):\n    obs = np.asarray(obs)\n    return np.zeros(obs.shape[:-1] + (1,), np.float32)\n"
    )
    return "tiny_policy_mod:act"


def _onnx_file(tmp_path, obs_dim: int) -> str:
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper, numpy_helper

    w = numpy_helper.from_array(np.zeros((obs_dim, 1), np.float32), "w")
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "w"], ["a"])],
        "tiny",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("a", TensorProto.FLOAT, ["batch", 1])],
        [w],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "tiny.onnx"
    onnx.save(model, str(path))
    return str(path)


@pytest.mark.parametrize("form", ["module", "onnx", "project"])
def test_cli_evaluate_each_policy_form(tmp_path, monkeypatch, capsys, form):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    obs_dim = load_track("deploy").make().observation_space.shape[0]
    spec = {
        "module": lambda: _policy_module(tmp_path),
        "onnx": lambda: _onnx_file(tmp_path, obs_dim),
        "project": lambda: str(REPO / "results" / "models" / "ppo_s0.safetensors"),
    }[form]()
    args = ["evaluate", spec, "--track", "deploy", "--quick", "--episodes", "2", "--no-oracle", "--name", "mine"]
    assert piezohyd(args) == 0
    out = capsys.readouterr().out
    assert "mine on deploy/test: settled RMSE" in out
    card = json.loads((tmp_path / "runs" / "evaluate" / "scorecards" / "deploy" / "mine.json").read_text())
    assert card["controller"] == "mine" and card["reference"] == "inverse_ff_dob" and card["metrics"]["n_episodes"] == 2
    assert card["oracle"] == "not run (--no-oracle)" and card["kind"] == ("sb3" if form == "project" else "user")
    assert not (tmp_path / "runs" / "evaluate" / "scorecards" / "deploy" / "inverse_ff_dob.json").exists()


def test_cli_evaluate_errors(tmp_path, capsys):
    assert piezohyd(["evaluate", str(tmp_path / "none.onnx"), "--quick"]) == 2
    assert "none.onnx" in capsys.readouterr().err
    assert piezohyd(["evaluate", "tiny_policy_mod:act", "--name", "inverse_ff_dob", "--quick"]) == 2


def test_train_on_a_track_records_it(tmp_path):
    """``piezohyd train --track deploy`` trains on the track's env (its keywords recorded) and the
    record matches the current env (no provenance warning for a preset's name)."""
    from piezohyd_gym.agents.rl.provenance import env_config_mismatch
    from piezohyd_gym.agents.rl.train import TrainArgs, train

    res = train(
        TrainArgs(
            algo="ppo",
            seed=3,
            track="deploy",
            total_timesteps=256,
            n_envs=2,
            eval_freq=0,
            log_dir=tmp_path / "run",
            model_out=tmp_path / "models" / "ppo_s3.zip",
            curve_out=tmp_path / "curves" / "ppo_s3.csv",
        )
    )
    meta = json.loads((tmp_path / "models" / "ppo_s3.json").read_text())
    tr = load_track("deploy")
    assert meta["track"] == {"name": "deploy", "digest": tr.digest} and res.num_timesteps >= 256
    assert meta["env_kwargs"]["randomize"] == "robust_v1" and meta["env_kwargs"]["observation_delay_steps"] == 1
    assert meta["env_kwargs"]["params"] == "calibrated_v1"
    assert env_config_mismatch(meta) == []


def test_tune_on_a_track(tmp_path, monkeypatch):
    """``piezohyd tune --track deploy``: the trials train and are scored on the track's env."""
    monkeypatch.chdir(tmp_path)
    argv = ["tune", "--algo", "ppo", "--n-trials", "1", "--track", "deploy", "--total-timesteps", "256"]
    assert piezohyd([*argv, "--n-envs", "2", "--n-eval-episodes", "2", "--results", "."]) == 0
    meta = json.loads(next(tmp_path.glob("runs/tune/ppo/trial_0000/*.json")).read_text())
    assert meta["track"]["name"] == "deploy" and meta["env_kwargs"]["randomize"] == "robust_v1"


def test_cli_evaluate_a_project_model_needs_the_rl_extra(monkeypatch, capsys):
    import piezohyd_gym.cli._common as common

    monkeypatch.setattr(common, "missing_rl_modules", lambda: ["stable_baselines3"])
    model = str(REPO / "results" / "models" / "ppo_s0.safetensors")
    assert piezohyd(["evaluate", model, "--quick"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        'piezohyd evaluate needs the [rl] extra (missing: stable_baselines3): pip install "piezohyd-gym[rl]"'
    ]
