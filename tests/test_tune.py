"""Hyperparameter search and multi-seed training as Optuna studies (agents/hpo/).

Tiny budgets throughout: 2 sub-envs, 150-step episodes (50 settled steps after the 2 ms
start-up window), 256-2048 training steps, an 8-unit network.  The worker processes are
real processes on one SQLite file (``--jobs 2``, and a worker process killed with SIGKILL).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
optuna = pytest.importorskip("optuna")

from optuna.trial import TrialState  # noqa: E402

from piezohyd_gym.agents.hpo import lockstep, workers  # noqa: E402
from piezohyd_gym.agents.hpo import seeds as hpo_seeds  # noqa: E402
from piezohyd_gym.agents.hpo import space as hpo_space  # noqa: E402
from piezohyd_gym.agents.hpo import tune as hpo  # noqa: E402
from piezohyd_gym.agents.hpo.seeds import SeedsSpec, parse_seeds  # noqa: E402
from piezohyd_gym.agents.hpo.space import load_search_space  # noqa: E402
from piezohyd_gym.agents.hpo.tune import TuneSpec  # noqa: E402
from piezohyd_gym.agents.rl.train import TrainArgs, train  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

BASE = """\
PiezoHydraulic-v0:
  n_timesteps: 100000
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {max_episode_steps: 150}
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_steps: 32
  batch_size: 64
  n_epochs: 1
  gamma: 0.98
  policy_kwargs: "dict(net_arch=[8])"
"""

SEARCH = """\
base: base.yml
n_timesteps: 256
fixed: {gae_lambda: 0.9}
search:
  learning_rate: {type: float, low: 1e-5, high: 1.0e-3, log: true}   # 1e-5: a string to YAML 1.1, read as a number
  n_epochs: {type: int, low: 1, high: 3}
  clip_range: {type: categorical, choices: [0.1, 0.2]}
"""


@pytest.fixture
def space_dir(tmp_path: Path) -> Path:
    (tmp_path / "base.yml").write_text(BASE, encoding="utf-8")
    (tmp_path / "search.yml").write_text(SEARCH, encoding="utf-8")
    return tmp_path


def _spec(d: Path, **kw) -> TuneSpec:
    base = dict(
        algo="ppo",
        n_trials=2,
        search=d / "search.yml",
        storage=f"sqlite:///{d / 'study.db'}",
        study_name="s",
        n_evaluations=2,
        n_eval_episodes=2,
        heartbeat=1,
        results=d / "results",
        runs=d / "runs",
        n_startup_trials=1,
    )
    base.update(kw)
    return TuneSpec(**base)


def _study(d: Path, name: str = "s"):
    return optuna.load_study(study_name=name, storage=f"sqlite:///{d / 'study.db'}")


def _cli_tune(d: Path, n: int, *extra: str) -> list[str]:
    return [
        "tune",
        "--algo",
        "ppo",
        "--n-trials",
        str(n),
        "--search",
        str(d / "search.yml"),
        "--storage",
        f"sqlite:///{d / 'study.db'}",
        "--study-name",
        "s",
        "--n-evaluations",
        "2",
        "--n-eval-episodes",
        "2",
        "--heartbeat",
        "1",
        "--results",
        str(d / "results"),
        "--runs",
        str(d / "runs"),
        *extra,
    ]


def _done(study) -> list:
    return [t for t in study.get_trials() if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]


# ------------------------------------------------------------------------ search space
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_shipped_search_spaces_load(algo):
    space = load_search_space(REPO / "configs" / f"{algo}_search.yml", algo)
    assert space.base.name == f"{algo}.yml" and space.n_timesteps > 0 and space.search
    assert space.search["learning_rate"] == {
        "type": "float",
        "low": space.search["learning_rate"]["low"],
        "high": space.search["learning_rate"]["high"],
        "log": True,
        "step": None,
    }


def test_search_space_errors_name_the_key(space_dir):
    space = load_search_space(space_dir / "search.yml", "ppo")
    assert space.search["learning_rate"]["low"] == 1e-5 and space.fixed == {"gae_lambda": 0.9}
    bad = {
        "  learning_rat: {type: float, low: 0.1, high: 0.2}\n": "learning_rat",
        "  gamma: {type: float, low: 0.99, high: 0.9}\n": "gamma: need low < high",
        "  ent_coef: {type: float, low: 0.0, high: 0.1, log: true}\n": "ent_coef: a log scale",
        "  vf_coef: {type: uniform, low: 0.1, high: 0.2}\n": "vf_coef: type must be",
        "  policy_kwargs: {type: categorical, choices: ['dict(net_arch=[8])', 'os.system(1)']}\n": "policy_kwargs",
    }
    for line, msg in bad.items():
        (space_dir / "bad.yml").write_text(SEARCH.replace("search:\n", "search:\n" + line), encoding="utf-8")
        with pytest.raises(ValueError, match=msg.replace("[", r"\[")):
            load_search_space(space_dir / "bad.yml", "ppo")


@pytest.mark.parametrize(
    "entry, msg",
    [
        (
            "[{learning_rat: 1.0e-4}]",
            "enqueue[0]: 'learning_rat' is not a searched key (search: learning_rate, n_epochs, clip_range)",
        ),
        ("[{clip_range: 0.3}]", "enqueue[0]: clip_range: 0.3 is outside the search space [0.1, 0.2]"),
        ("[{n_epochs: 2}, {n_epochs: 5}]", "enqueue[1]: n_epochs: 5 is outside the search space [1, 3]"),
        ("[{n_epochs: 1.5}]", "enqueue[0]: n_epochs: 1.5 is outside the search space [1, 3]"),
        ("[{learning_rate: true}]", "enqueue[0]: learning_rate: expected a number, got True"),
        ("[{learning_rate: 2e-3}]", "enqueue[0]: learning_rate: 0.002 is outside the search space [1e-05, 0.001]"),
        ("[{n_epochs: 2}, {n_epochs: 2}]", "enqueue[1] repeats an earlier entry"),
        ("[{}]", "enqueue[0]: expected a non-empty mapping"),
        ("{n_epochs: 1}", "enqueue must be a list of mappings"),
    ],
)
def test_enqueue_entries_outside_the_space_are_refused_by_name(space_dir, entry, msg):
    (space_dir / "bad.yml").write_text(SEARCH + f"enqueue: {entry}\n", encoding="utf-8")
    with pytest.raises(
        ValueError,
        match="^--search "
        + str(space_dir / "bad.yml").replace("[", r"\[")
        + ": "
        + msg.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)"),
    ):
        load_search_space(space_dir / "bad.yml", "ppo")


def test_enqueue_reads_numbers_as_the_ranges_do_and_keeps_to_a_step(space_dir):
    stepped = SEARCH.replace(
        "n_epochs: {type: int, low: 1, high: 3}", "n_epochs: {type: int, low: 1, high: 7, step: 2}"
    )
    (space_dir / "s.yml").write_text(stepped + "enqueue: [{learning_rate: 1e-4, n_epochs: 5}]\n", encoding="utf-8")
    space = load_search_space(space_dir / "s.yml", "ppo")  # 1e-4: a string to YAML 1.1, read as a number
    assert space.enqueue == [{"learning_rate": 1e-4, "n_epochs": 5}]
    assert isinstance(space.enqueue[0]["learning_rate"], float) and isinstance(space.enqueue[0]["n_epochs"], int)
    (space_dir / "s.yml").write_text(stepped + "enqueue: [{n_epochs: 4}]\n", encoding="utf-8")
    with pytest.raises(
        ValueError, match=r"enqueue\[0\]: n_epochs: 4 is outside the search space \[1, 7\] in steps of 2"
    ):
        load_search_space(space_dir / "s.yml", "ppo")


def test_an_enqueued_trial_that_was_skipped_is_queued_again(space_dir):
    """Two workers, a target below the number of entries: an entry may end 'skipped' (never trained);
    the next run with a higher target queues it again, and it trains."""
    entries = [{"n_epochs": 1}, {"n_epochs": 2}, {"n_epochs": 3}]
    (space_dir / "search.yml").write_text(
        SEARCH + "enqueue:\n" + "".join(f"  - {{n_epochs: {e['n_epochs']}}}\n" for e in entries), encoding="utf-8"
    )
    space = load_search_space(space_dir / "search.yml", "ppo")
    study = optuna.create_study(study_name="s", storage=f"sqlite:///{space_dir / 'study.db'}")
    assert hpo_space.enqueue_trials(study, space) == 3
    # as a worker that found the target reached leaves it: the third entry ends FAIL + skipped
    for e in entries:
        t = study.ask()
        t.suggest_int("n_epochs", 1, 3)
        if e["n_epochs"] < 3:
            study.tell(t, 0.5)
        else:
            with pytest.raises(workers.Skipped):
                workers.skip(t, "the study already has its trials")
            study.tell(t, state=TrialState.FAIL)
    assert hpo_space.enqueue_trials(study, space) == 1  # the skipped one, again; the two done ones are held
    assert hpo_space.enqueue_trials(study, space) == 0  # and only once
    waiting = [t for t in study.get_trials() if t.state == TrialState.WAITING]
    assert [t.system_attrs["fixed_params"] for t in waiting] == [{"n_epochs": 3}]


@pytest.mark.slow
def test_enqueued_trials_run_first_once_and_keys_left_out_are_sampled(space_dir):
    (space_dir / "search.yml").write_text(
        SEARCH + "enqueue:\n  - {learning_rate: 3.0e-4, n_epochs: 2, clip_range: 0.2}\n  - {n_epochs: 3}\n",
        encoding="utf-8",
    )
    space = load_search_space(space_dir / "search.yml", "ppo")
    assert space.enqueue == [{"learning_rate": 3e-4, "n_epochs": 2, "clip_range": 0.2}, {"n_epochs": 3}]
    hpo.tune(_spec(space_dir, n_trials=2, pruner="none"))
    study = _study(space_dir)
    t0, t1 = study.get_trials()
    assert t0.params == {"learning_rate": 3e-4, "n_epochs": 2, "clip_range": 0.2} and t0.user_attrs["enqueued"]
    assert t1.params["n_epochs"] == 3 and set(t1.params) == {"learning_rate", "n_epochs", "clip_range"}
    assert study.user_attrs["search_space"]["enqueue"] == space.enqueue  # part of the study's identity
    # a rerun with a higher target continues the study and queues nothing twice
    hpo.tune(_spec(space_dir, n_trials=3, pruner="none"))
    trials = _study(space_dir).get_trials()
    assert len(trials) == 3 and not trials[2].user_attrs.get("enqueued")
    assert all(t.state == TrialState.COMPLETE for t in trials)


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5, 0-2,2") == [0, 1, 2, 5]
    for bad in ("3-1", "a", "1-", ""):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


# ----------------------------------------------------------------- claiming (no races)
def test_claim_rules_earlier_trials_win(tmp_path):
    """The checks that keep a race between workers from training a trial or a seed twice."""
    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'c.db'}", study_name="c")
    # seeds: two live trials with seed 1 -> only the earlier trains; a COMPLETE seed is never retrained
    for s in (1, 1, 2):
        study.enqueue_trial({"seed": s})
    t0, t1, t2 = (study.ask() for _ in range(3))
    for t in (t0, t1, t2):
        t.suggest_categorical("seed", [0, 1, 2])
    assert workers.claim(study, t0.number, seeds=[0, 1, 2], seed=1) is None
    assert "held by trial 0" in workers.claim(study, t1.number, seeds=[0, 1, 2], seed=1)
    study.tell(t2, 0.5)
    late = study.ask({"seed": optuna.distributions.CategoricalDistribution([0, 1, 2])})
    assert "held by trial 2 (COMPLETE)" in workers.claim(study, late.number, seeds=[0, 1, 2], seed=2)
    # search: with a target of 3, the 4th live-or-done trial does not train; a FAIL frees its slot
    assert workers.claim(study, late.number, n_target=3, done_states=(TrialState.COMPLETE,)) is not None
    study.tell(t1, state=TrialState.FAIL)
    assert workers.claim(study, late.number, n_target=3, done_states=(TrialState.COMPLETE,)) is None


# --------------------------------------------------------------------------- search
@pytest.mark.slow
def test_two_workers_finish_n_trials_and_the_best_config_trains(space_dir):
    from piezohyd_gym.cli.main import main

    assert main(_cli_tune(space_dir, 4, "--jobs", "2", "--env-kwarg", "max_episode_steps=160")) == 0
    study = _study(space_dir)
    done = _done(study)
    assert len(done) == 4, [(t.number, t.state) for t in study.get_trials()]
    # every trial that trained is counted once, in its own run folder, trained once
    trained = [t for t in study.get_trials() if "skipped" not in t.user_attrs]
    assert {t.state for t in trained} <= {TrialState.COMPLETE, TrialState.PRUNED}
    dirs = [t.user_attrs["run_dir"] for t in done]
    assert len(set(dirs)) == 4
    for t in done:
        if t.state == TrialState.COMPLETE:
            meta = json.loads(next(Path(t.user_attrs["run_dir"]).glob("ppo_trial_*.json")).read_text())
            assert meta["resumed_from"] is None and meta["num_timesteps"] >= 256
            assert meta["hyperparams"]["gae_lambda"] == 0.9  # fixed
            assert meta["hyperparams"]["learning_rate"] == t.params["learning_rate"]
        assert max(t.intermediate_values) < 256  # intermediate reports before the end; the final is the value
    assert study.user_attrs["eval_seed"] == 1_000_000  # the training-time episodes, not the benchmark's 10000+
    out = space_dir / "results" / "tuning"
    rows = (out / "s.csv").read_text().splitlines()
    assert rows[0].startswith("number,state,value") and len(rows) == 1 + len(study.get_trials())
    assert (out / "s.png").stat().st_size > 0

    # the best config round-trips into train
    best = study.best_trial
    a = TrainArgs(
        algo="ppo",
        config=out / "s_best.yml",
        total_timesteps=128,
        eval_freq=0,
        log_dir=space_dir / "rt",
        model_out=space_dir / "rt" / "ppo_rt.zip",
        curve_out=space_dir / "rt" / "c.csv",
        progress_bar=False,
    )
    res = train(a)
    meta = json.loads(a.model_out.with_suffix(".json").read_text())
    assert res.num_timesteps >= 128
    for k, v in best.params.items():
        assert meta["hyperparams"][k] == v
    assert meta["hyperparams"]["n_timesteps"] == 100000  # the base's full budget, not the trials'
    assert meta["env_kwargs"]["max_episode_steps"] == 160  # the study's --env-kwarg, as the trials ran
    assert res.model.learning_rate == best.params["learning_rate"]


class _AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study, trial) -> bool:
        return True


def test_a_pruned_trial_stops_early(space_dir):
    out = hpo.tune(_spec(space_dir, n_trials=1, total_timesteps=1024, n_evaluations=4), pruner=_AlwaysPrune())
    (t,) = _study(space_dir).get_trials()
    assert t.state == TrialState.PRUNED and list(t.intermediate_values) == [256]
    from piezohyd_gym.agents.rl.callbacks import read_curve

    curve = read_curve(Path(t.user_attrs["run_dir"]) / "learning_curve.csv")
    assert [r["timesteps"] for r in curve] == [0, 256]  # stopped at its first report, far from 1024
    assert "best" not in out["files"] and out["best"] is None
    assert "at least 2 complete trials" in out["importances_note"]


@pytest.mark.slow
def test_killed_worker_leaves_the_study_consistent_and_a_rerun_resumes_it(space_dir):
    # no pruner: this test is about the kill and the resume; with the median pruner the retry may
    # legitimately be pruned when the rerun's other trial reports first (seen once in CI)
    spec = _spec(space_dir, total_timesteps=2048, n_evaluations=4, pruner="none")
    proc = workers.mp_context().Process(target=hpo.tune_worker, args=(spec,))  # a worker process, as --jobs starts
    proc.start()
    ptr = space_dir / "runs" / "trial_0000" / "checkpoints" / "latest.json"
    try:
        deadline = time.monotonic() + 60
        while not ptr.exists() and proc.is_alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ptr.exists(), "the worker wrote no checkpoint"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.join()
    assert proc.exitcode == -signal.SIGKILL
    study = _study(space_dir)
    (t0,) = study.get_trials()
    assert t0.state == TrialState.RUNNING and _done(study) == []  # nothing half-counted
    ckpt = json.loads(ptr.read_text())["num_timesteps"]
    assert 0 < ckpt < 2048

    hpo.tune(spec)  # the same command again
    study = _study(space_dir)
    trials = study.get_trials()
    assert len(_done(study)) == 2 and trials[0].state == TrialState.FAIL
    (retry,) = [t for t in trials if t.system_attrs.get("failed_trial") == 0]
    assert retry.state == TrialState.COMPLETE and retry.params == t0.params
    assert retry.user_attrs["resumed_from"] == ckpt and retry.user_attrs["run_dir"] == t0.user_attrs["run_dir"]
    steps = sorted(retry.intermediate_values)
    assert steps[0] == 512 and steps == sorted(set(steps))  # the killed part's reports, replayed, then the rest
    meta = json.loads(next((space_dir / "runs" / "trial_0000").glob("ppo_trial_*.json")).read_text())
    assert meta["resumed_from"] >= ckpt and meta["num_timesteps"] >= 2048


# -------------------------------------------------------------------------- seeds
def _seeds_argv(d: Path, seeds: str, *extra: str) -> list[str]:
    return [
        "train",
        "--algo",
        "ppo",
        "--config",
        str(d / "base.yml"),
        "--seeds",
        seeds,
        "--total-timesteps",
        "256",
        "--eval-freq",
        "128",
        "--n-eval-episodes",
        "2",
        "--checkpoint-freq",
        "128",
        "--no-progress-bar",
        "--results",
        str(d / "results"),
        "--storage",
        f"sqlite:///{d / 'seeds.db'}",
        "--study-name",
        "seeds",
        "--heartbeat",
        "1",
        *extra,
    ]


@pytest.mark.slow
def test_seeds_are_claimed_exclusively_by_two_workers(space_dir, monkeypatch):
    from piezohyd_gym.cli.main import main

    monkeypatch.chdir(space_dir)  # runs/ppo_s<seed> of the current folder
    assert main(_seeds_argv(space_dir, "0-3", "--jobs", "2")) == 0
    study = optuna.load_study(study_name="seeds", storage=f"sqlite:///{space_dir / 'seeds.db'}")
    trained = [t for t in study.get_trials() if "skipped" not in t.user_attrs]
    assert sorted(t.params["seed"] for t in trained) == [0, 1, 2, 3]  # each seed trained by exactly one trial
    assert all(t.state == TrialState.COMPLETE for t in trained)
    for s in range(4):
        meta = json.loads((space_dir / "results" / "models" / f"ppo_s{s}.json").read_text())
        assert meta["seed"] == s and meta["resumed_from"] is None and meta["num_timesteps"] >= 256
        assert (space_dir / "runs" / f"ppo_s{s}" / "checkpoints" / "latest.json").exists()
    n = len(study.get_trials())
    assert main(_seeds_argv(space_dir, "0-3")) == 0  # done: nothing is trained again
    assert len(study.get_trials()) == n


class _Stop(Exception):
    pass


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_a_dead_workers_seed_is_reclaimed_and_resumes_from_its_checkpoint(space_dir, monkeypatch):
    """A seed whose worker died (heartbeat stopped) is queued again and resumes in its own run folder."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 200:
                raise _Stop
            return True

    monkeypatch.chdir(space_dir)
    spec = SeedsSpec(
        train=TrainArgs(
            algo="ppo",
            config=space_dir / "base.yml",
            total_timesteps=256,
            eval_freq=128,
            n_eval_episodes=2,
            checkpoint_freq=128,
            progress_bar=False,
            results=space_dir / "results",
        ),
        seeds=[0, 1],
        storage=f"sqlite:///{space_dir / 'seeds.db'}",
        study_name="seeds",
        heartbeat=1,
    )
    spec = spec.resolved()
    study, storage = hpo_seeds._open_seeds_study(spec)
    # a worker claimed seed 1, beat once, trained to a checkpoint at 128 steps and died at 200
    t = study.ask()
    assert t.suggest_categorical("seed", [0, 1]) in (0, 1)
    dead_seed = t.params["seed"]
    storage.record_heartbeat(t._trial_id)
    with pytest.raises(_Stop):
        train(TrainArgs(**{**spec.train.__dict__, "seed": dead_seed}), extra_callbacks=[StopAt()])
    time.sleep(2.5)  # past the grace period

    rows = hpo_seeds.train_seeds(spec)
    by_seed = {r["seed"]: r for r in rows}
    assert by_seed[dead_seed]["resumed_from"] == 128 and by_seed[dead_seed]["num_timesteps"] >= 256
    assert by_seed[1 - dead_seed]["resumed_from"] is None
    trials = study.get_trials()
    assert trials[0].state == TrialState.FAIL
    assert [t.system_attrs.get("failed_trial") for t in trials if t.params.get("seed") == dead_seed][1:] == [0]


# ---------------------------------------------------------------------------- CLI
def test_tune_without_optuna_says_so_and_seed_options_need_seeds(tmp_path, capsys):
    import subprocess

    code = "import sys; sys.modules['optuna'] = None\nfrom piezohyd_gym.cli.main import main\nsys.exit(main(sys.argv[1:]))\n"
    r = subprocess.run(
        [sys.executable, "-c", code, "tune", "--n-trials", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert r.returncode == 2 and r.stderr.strip() == (
        'piezohyd tune needs the [rl] extra (missing: optuna): pip install "piezohyd-gym[rl]"'
    )
    from piezohyd_gym.cli.main import main

    assert main(["train", "--jobs", "2"]) == 2
    assert capsys.readouterr().err == "piezohyd train: error: --jobs needs --seeds\n"
    assert main(["train", "--seeds", "0-1", "--log-dir", str(tmp_path / "x")]) == 2
    assert "--log-dir names one run" in capsys.readouterr().err
    assert (
        main(
            [
                "tune",
                "--n-trials",
                "1",
                "--storage",
                "postgresql+pg8000://u:secret@127.0.0.1:1/x",
                "--results",
                str(tmp_path / "r"),
                "--runs",
                str(tmp_path / "runs"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "database driver is not installed (No module named 'pg8000')" in err and "psycopg2-binary" in err
    assert "secret" not in err
    assert list(tmp_path.iterdir()) == []


def test_best_config_header_names_the_base_without_a_machine_path(tmp_path, monkeypatch):
    from piezohyd_gym.agents.hpo.report import display_path as _display_path
    from piezohyd_gym.package_data import shipped_config

    monkeypatch.chdir(tmp_path)
    assert _display_path(shipped_config("ppo.yml")) == "configs/ppo.yml"  # a shipped config
    (tmp_path / "mine.yml").write_text("x: 1\n")
    assert _display_path(tmp_path / "mine.yml") == "mine.yml"  # under the working folder


# ------------------------------------------------------------- several seeds per trial
def _reports(path: Path) -> dict[int, float]:
    import csv

    with open(path, newline="") as f:
        return {int(r["timesteps"]): float(r["rmse_settled"]) for r in csv.DictReader(f)}


@pytest.mark.slow
def test_trial_seeds_value_is_the_mean_of_seeds_that_train_as_they_would_alone(space_dir):
    import statistics

    out = hpo.tune(_spec(space_dir, n_trials=1, trial_seeds=2, pruner="none"))
    study = _study(space_dir)
    (t,) = study.get_trials()
    assert t.state == TrialState.COMPLETE and study.user_attrs["trial_seeds"] == 2
    assert t.user_attrs["seeds"] == [0, 1] and t.user_attrs["resumed_from"] == [None, None]
    v0, v1 = t.user_attrs["seed_values"]
    assert v0 != v1 and t.value == statistics.fmean([v0, v1])
    run = Path(t.user_attrs["run_dir"])
    seed_reports = []
    for s, v in ((0, v0), (1, v1)):
        meta = json.loads((run / f"seed_{s}" / f"ppo_trial_0000_s{s}.json").read_text())
        assert meta["seed"] == s and meta["num_timesteps"] >= 256
        seed_reports.append(_reports(run / f"seed_{s}" / "reports.csv"))
        assert seed_reports[-1][max(seed_reports[-1])] == v
    # the trial was told the mean of the seeds at each evaluation step
    assert list(t.intermediate_values) == [128]
    assert t.intermediate_values[128] == statistics.fmean(r[128] for r in seed_reports)
    rows = (space_dir / "results" / "tuning" / "s.csv").read_text().splitlines()
    assert rows[0].startswith("number,state,value,value_seed_0,value_seed_1,seed_sd,")
    assert f"mean of seeds 0, 1: {v0:.4g}, {v1:.4g}" in out["files"]["best"].read_text()
    # a seed of the trial trains exactly as a one-seed trial of that seed and these values
    lone = optuna.create_study(study_name="lone", storage=f"sqlite:///{space_dir / 'study.db'}")
    lone.enqueue_trial(t.params)
    hpo.tune(_spec(space_dir, n_trials=1, seed=1, study_name="lone", pruner="none", runs=space_dir / "lone"))
    (t1,) = _study(space_dir, "lone").get_trials()
    assert t1.value == v1 and "seed_values" not in t1.user_attrs


@pytest.mark.slow
def test_trial_seeds_prune_on_their_mean_and_a_study_keeps_its_number_of_seeds(space_dir, capsys):
    import statistics

    from piezohyd_gym.cli.main import main

    class Recording(optuna.pruners.BasePruner):
        def __init__(self):
            self.seen = []

        def prune(self, study, trial) -> bool:
            self.seen.append(dict(trial.intermediate_values))
            return True

    pruner = Recording()
    hpo.tune(_spec(space_dir, n_trials=1, total_timesteps=1024, n_evaluations=4, trial_seeds=2), pruner=pruner)
    (t,) = _study(space_dir).get_trials()
    assert t.state == TrialState.PRUNED and list(t.intermediate_values) == [256]
    run = Path(t.user_attrs["run_dir"])
    at_256 = [_reports(run / f"seed_{s}" / "reports.csv")[256] for s in (0, 1)]
    assert pruner.seen == [{256: statistics.fmean(at_256)}]  # one decision, on the mean
    from piezohyd_gym.agents.rl.callbacks import read_curve

    for s in (0, 1):  # both seeds stopped there, far from 1024, and their checkpoints are gone
        assert [r["timesteps"] for r in read_curve(run / f"seed_{s}" / "learning_curve.csv")] == [0, 256]
        assert not (run / f"seed_{s}" / "checkpoints").exists()

    capsys.readouterr()
    assert main(_cli_tune(space_dir, 1, "--total-timesteps", "1024", "--n-evaluations", "4", "--trial-seeds", "1")) == 2
    assert capsys.readouterr().err == (
        "piezohyd tune: error: study 's' was created with another trial_seeds (2); "
        "this run has 1: use another --study-name\n"
    )
    # a study from before --trial-seeds was scored on one seed a trial
    old = optuna.create_study(study_name="old", storage=f"sqlite:///{space_dir / 'study.db'}")
    old.set_user_attr("kind", "tune")
    workers.check_study_attrs(old, {"kind": "tune", "trial_seeds": 1}, older={"trial_seeds": 1})
    with pytest.raises(ValueError, match=r"another trial_seeds \(1\); this run has 2"):
        workers.check_study_attrs(old, {"kind": "tune", "trial_seeds": 2}, older={"trial_seeds": 1})


@pytest.mark.slow
def test_a_killed_trial_of_two_seeds_resumes_each_seed_from_its_checkpoint(space_dir):
    spec = _spec(space_dir, n_trials=1, total_timesteps=1024, n_evaluations=4, pruner="none", trial_seeds=2)
    proc = workers.mp_context().Process(target=hpo.tune_worker, args=(spec,))
    proc.start()
    ptrs = [space_dir / "runs" / "trial_0000" / f"seed_{s}" / "checkpoints" / "latest.json" for s in (0, 1)]
    try:
        deadline = time.monotonic() + 60
        while not ptrs[1].exists() and proc.is_alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ptrs[1].exists(), "the worker wrote no checkpoint of seed 1"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.join()
    ckpts = [json.loads(p.read_text())["num_timesteps"] for p in ptrs]
    assert 0 < ckpts[1] <= ckpts[0] < 1024

    hpo.tune(spec)
    trials = _study(space_dir).get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.COMPLETE]
    retry = trials[1]
    assert retry.user_attrs["resumed_from"] == ckpts and retry.params == trials[0].params
    import csv

    rows = list(csv.DictReader((space_dir / "results" / "tuning" / "s.csv").open()))
    assert rows[1]["resumed_from"] == f"{ckpts[0]};{ckpts[1]}"  # one entry per seed in the trials table
    steps = sorted(retry.intermediate_values)
    assert steps == [256, 512, 768]  # the killed part's means, replayed, then the rest
    for s, ckpt in zip((0, 1), ckpts):
        meta = json.loads((space_dir / "runs" / "trial_0000" / f"seed_{s}" / f"ppo_trial_0000_s{s}.json").read_text())
        assert meta["seed"] == s and meta["resumed_from"] == ckpt and meta["num_timesteps"] >= 1024


@pytest.mark.parametrize("raises", [False, True])
def test_time_in_the_eval_hook_is_not_training_wall_time(tmp_path, monkeypatch, raises):
    """A seed of a multi-seed trial waits in its hook for the others: its wall_time_s leaves that out."""
    from piezohyd_gym.agents.rl import callbacks

    clock = [1000.0]
    monkeypatch.setattr(callbacks.time, "perf_counter", lambda: clock[0])

    def hook(row, ro):
        clock[0] += 100.0  # the wait
        if raises:
            raise optuna.TrialPruned

    cb = callbacks.EvalCheckpointCallback(
        tmp_path, eval_freq=1, n_eval_episodes=1, eval_seed=0, checkpoint_freq=0, elapsed_s=5.0, on_eval=hook
    )
    clock[0] += 2.0  # training
    assert cb.wall_time() == 7.0
    if raises:
        with pytest.raises(optuna.TrialPruned):
            cb._call_hook({}, None)
    else:
        cb._call_hook({}, None)
    clock[0] += 3.0  # more training
    assert cb.wall_time() == 10.0


def test_lockstep_resumes_the_run_furthest_behind_and_stops_the_others_on_an_error(monkeypatch):
    from types import SimpleNamespace

    from piezohyd_gym.agents.rl import train as train_module

    order, ended = [], []

    def fake_train(args, on_eval):
        try:
            for t in (t for t in (0, 100, 200) if t > args.start):
                if args.seed == 1 and t == 100 and args.fail:
                    raise ValueError("NaN in seed 1")
                order.append((args.seed, t))
                on_eval({"timesteps": t}, None)
        except BaseException as exc:
            ended.append((args.seed, type(exc).__name__))
            raise
        return args.seed

    monkeypatch.setattr(train_module, "train", fake_train)
    start = [100, -1]  # seed 0 resumed from a checkpoint at 100: seed 1 catches up first
    runs = [(SimpleNamespace(seed=s, start=start[s], fail=False), lambda row, ro: None) for s in (0, 1)]
    assert lockstep.Lockstep(runs, start=start).run(lambda: None) == [0, 1]
    assert order == [(1, 0), (1, 100), (0, 200), (1, 200)]
    runs = [(SimpleNamespace(seed=s, start=-1, fail=True), lambda row, ro: None) for s in (0, 1)]
    with pytest.raises(ValueError, match="NaN in seed 1"):
        lockstep.Lockstep(runs, start=[-1, -1]).run(lambda: None)
    assert sorted(ended) == [(0, "_Stopped"), (1, "ValueError")]  # seed 0, parked at 100, was stopped


class _Terminal:
    """A stderr that says it is a terminal (the trials' progress bar shows only on one)."""

    def __init__(self):
        import io

        self.buf = io.StringIO()

    def isatty(self) -> bool:
        return True

    def __getattr__(self, name):
        return getattr(self.buf, name)


@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_the_progress_bar_over_the_trials_does_not_get_in_the_way(space_dir, monkeypatch, jobs):
    from piezohyd_gym.cli.main import main

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert main(_cli_tune(space_dir, 2, "--jobs", jobs, "--pruner", "none")) == 0
    assert len(_done(_study(space_dir))) == 2
    assert "2/2" in term.buf.getvalue()  # the bar, on the terminal
    assert main(_cli_tune(space_dir, 2, "--no-progress")) == 0  # done already; no bar


def test_train_seeds_on_a_track_is_its_own_study_and_scored_on_the_tracks_env(space_dir):
    """The study name depends on the track (the same config on another track is other work),
    and a seed with nothing left to train is evaluated on the track's env, not on v0."""
    from piezohyd_gym.agents.evaluation.tracks import load_track

    t = TrainArgs(algo="ppo", config=space_dir / "base.yml")
    names = {
        track: SeedsSpec(train=dataclasses.replace(t, track=track), seeds=[0, 1]).resolved().study_name
        for track in (None, "ideal", "deploy")
    }
    assert len(set(names.values())) == 3
    _, env_kwargs = hpo_seeds._seeds_setup(SeedsSpec(train=dataclasses.replace(t, track="deploy"), seeds=[0]))
    assert env_kwargs == {**load_track("deploy").make_kwargs, "max_episode_steps": 150}
