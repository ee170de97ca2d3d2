"""``piezohyd benchmark``: every controller on the same held-out episodes.

Where it writes: ``./runs/benchmark/`` (ignored by git: a run leaves the clone clean);
``--update-reference``: ``./results/benchmark/``, the published tables; ``--results DIR``:
``DIR/benchmark/``; ``--quick``: ``./results/quick/benchmark/``.  At its end it compares its
``benchmark.csv`` (and ``generalization.csv``) with the published ones
(:func:`piezohyd_gym.package_data.published_benchmark_dir`) within the tolerance of
:mod:`piezohyd_gym.agents.benchmark.compare`, timing columns left out, and says whether it
reproduces them or which rows and columns differ; a difference is information, the exit code
stays 0.  A run whose conditions are not the published ones (``--episodes``, ``--seed``,
``--quick``, other models) is not compared, and says so.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from piezohyd_gym._number_readers import positive_int, positive_steps, seed_int
from piezohyd_gym.agents.benchmark import compare
from piezohyd_gym.agents.benchmark.generalization import CONDITIONS
from piezohyd_gym.agents.benchmark.report import GENERALIZATION_FILE
from piezohyd_gym.agents.benchmark.run import (
    CLASSICAL_ROWS,
    QUICK_EPISODES,
    QUICK_STEPS,
    ModelEnvWarning,
    default_controllers,
    default_curves,
    run_benchmark,
)
from piezohyd_gym.agents.evaluation.metrics import DEFAULT_EPISODES, DEFAULT_SEED
from piezohyd_gym.agents.evaluation.tracks import load_track
from piezohyd_gym.agents.rl.models import TrustedModelWarning, model_files
from piezohyd_gym.agents.rl.train import TrainArgs, train
from piezohyd_gym.agents.rl.zoo_config import LEGACY_ALGOS
from piezohyd_gym.cli._common import (
    RL_INSTALL,
    check_input_dir,
    check_output_dir,
    interrupted,
    missing_rl_modules,
    require_rl,
)
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import (
    DEFAULT_BENCHMARK_RUNS,
    default_results_dir,
    published_benchmark_dir,
    shipped_config,
    shipped_models_dir,
)

__all__ = ["add_benchmark_arguments", "register", "run", "results_root"]

#: the tables compared with the published ones
COMPARED = ("benchmark.csv", GENERALIZATION_FILE)


def add_benchmark_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--track",
        nargs="+",
        default=None,
        metavar="TRACK",
        help="the tracks to run: ideal, deploy (the default: both), legacy_v0 (PiezoHydraulic-v0, the first "
        "rounds' benchmark and its published tables) or a track file",
    )
    p.add_argument(
        "--test-set",
        choices=("test", "test-extended"),
        default="test",
        help="the track's frozen test block (default test; test-extended: the larger confirming block)",
    )
    p.add_argument(
        "--no-oracle",
        dest="oracle",
        action="store_false",
        help="leave the live oracle out of the track tables (its row then says so)",
    )
    p.add_argument(
        "--models",
        type=Path,
        default=None,
        help="folder of SB3 models <algo>_s<seed>.zip (default: the shipped models)",
    )
    p.add_argument("--no-models", dest="sb3", action="store_false", help="benchmark no SB3 model")
    p.add_argument(
        "--trust-models",
        action="store_true",
        help="also load SB3 zips and pickles that have no safe <model>.safetensors; unpickling runs any code "
        "in them: only for models from a source you trust (docs/safety.md)",
    )
    p.add_argument(
        "--results",
        "--out",
        dest="results",
        type=Path,
        default=None,
        help="results folder; the set goes into <results>/benchmark/ (default ./runs, with --quick ./results/quick)",
    )
    p.add_argument(
        "--update-reference",
        action="store_true",
        help="write the set into ./results/benchmark/, the published tables of the project "
        "(default: ./runs/benchmark/, which git ignores)",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help=f"held-out episodes (default {DEFAULT_EPISODES}, quick {QUICK_EPISODES})",
    )
    p.add_argument(
        "--seed", type=seed_int, default=DEFAULT_SEED, help=f"base seed of the episodes (default {DEFAULT_SEED})"
    )
    p.add_argument("--quick", action="store_true", help=f"{QUICK_EPISODES} episodes of {QUICK_STEPS} steps (seconds)")
    p.add_argument("--no-classical", dest="classical", action="store_false", help="skip the classical controllers")
    p.add_argument(
        "--curves",
        type=Path,
        default=None,
        help="learning-curve CSVs (default: those of the models, <models>/../learning_curves)",
    )
    p.add_argument(
        "--generalization",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also run every controller on the conditions outside the training distribution "
        "(piezohyd_gym.agents.benchmark.generalization.CONDITIONS, ~1 min; generalization.csv and a table in "
        "benchmark.md); default on, off with --quick",
    )
    p.add_argument(
        "--retrain",
        action="store_true",
        help="first train every --algos x --seeds from scratch into <results>/models (long; <results> is ./runs, ./results with --update-reference); the tables are then not compared with the published ones",
    )
    p.add_argument(
        "--algos",
        nargs="+",
        choices=LEGACY_ALGOS,
        default=None,
        help="algorithms for --retrain (default: ppo sac td3, those with a shipped config)",
    )
    p.add_argument(
        "--seeds", nargs="+", type=seed_int, default=[0, 1, 2], help="training seeds for --retrain (default 0 1 2)"
    )
    p.add_argument(
        "--runs",
        type=Path,
        default=Path("runs"),
        help="root of the run folders for --retrain (default ./runs; <runs>/<algo>_s<seed>)",
    )
    p.add_argument(
        "--retrain-timesteps",
        type=positive_steps,
        default=None,
        help="override n_timesteps of the configs for --retrain",
    )


def _command(a: argparse.Namespace) -> str:
    """The command line that regenerates this benchmark (without retraining)."""

    def path(p: Path) -> str:
        p = Path(p)
        return shlex.quote(p.as_posix() if not p.is_absolute() else str(p))

    parts = ["piezohyd benchmark"]
    if a.quick:
        parts.append("--quick")
    if a.episodes is not None:
        parts.append(f"--episodes {a.episodes}")
    if a.seed != DEFAULT_SEED:
        parts.append(f"--seed {a.seed}")
    if a.models is not None:
        parts.append(f"--models {path(a.models)}")
    if a.trust_models:
        parts.append("--trust-models")
    if not a.sb3:
        parts.append("--no-models")
    if a.results is not None:
        parts.append(f"--results {path(a.results)}")
    if a.curves is not None:
        parts.append(f"--curves {path(a.curves)}")
    if not a.classical:
        parts.append("--no-classical")
    if a.generalization is not None and a.generalization == a.quick:  # not the default
        parts.append("--generalization" if a.generalization else "--no-generalization")
    return " ".join(parts)


def results_root(a: argparse.Namespace) -> Path:
    """The folder whose ``benchmark/`` the run replaces (see the module docstring)."""
    if a.results is not None:
        return Path(a.results)
    if getattr(a, "update_reference", False):
        return default_results_dir(False)
    return default_results_dir(True) if a.quick else DEFAULT_BENCHMARK_RUNS


# ------------------------------------------------------------------ published tables
def _published() -> tuple[Path | None, dict[str, list[dict[str, str]]]]:
    """The published tables, read before the run (which may replace them: --update-reference)."""
    d = published_benchmark_dir()
    if d is None:
        return None, {}
    return d, {name: compare.read_csv(d / name) for name in COMPARED if (d / name).is_file()}


def _conditions_of(tables: dict[str, list[dict[str, str]]]) -> tuple[int, int, int] | None:
    """(episodes, steps per episode, base seed) of the published run, from its generalization
    table's in-distribution rows (the benchmark's episodes); ``None`` where it cannot tell."""
    ref = [r for r in tables.get(GENERALIZATION_FILE, []) if r.get("condition") == "in_distribution"]
    try:
        return int(ref[0]["episodes"]), int(ref[0]["steps"]), int(ref[0]["seed"])
    except (IndexError, KeyError, ValueError):
        return None


def comparison_lines(
    a: argparse.Namespace,
    out: Path,
    n: int,
    steps: int,
    generalization: bool,
    published_dir: Path | None,
    tables: dict[str, list[dict[str, str]]],
) -> list[str]:
    """What the end of the run says about the published tables (one paragraph per table)."""
    if published_dir is None or "benchmark.csv" not in tables:
        return [
            "not compared: no published benchmark table found (results/benchmark/ of the project, "
            "or the package data piezohyd_gym/published/ of a wheel)"
        ]
    cond = _conditions_of(tables)
    if cond is None:
        return [
            f"not compared: the published tables in {published_dir} do not say their episodes "
            f"(no in_distribution rows in its {GENERALIZATION_FILE})"
        ]
    pn, psteps, pseed = cond
    what = (
        f"{pn} episodes of {psteps} steps from seed {pseed}, the shipped models and the classical controllers "
        "(`piezohyd benchmark`)"
    )
    if (
        (n, steps, a.seed) != (pn, psteps, pseed)
        or a.quick
        or a.models is not None
        or a.retrain
        or not a.sb3
        or not a.classical
    ):
        return [f"not compared: the published table is for {what}"]
    lines = []
    for name in COMPARED:
        if name == GENERALIZATION_FILE and not generalization:
            continue
        if name not in tables:
            lines.append(f"{name}: not compared, the published set has none")
            continue
        res = compare.compare_tables(compare.read_csv(out / name), tables[name], compare.TABLE_KEYS[name], name=name)
        text = res.summary()
        if "oracle_mpc" in res.only_published:
            text += (
                " (oracle_mpc: no stored oracle run for this env in ./results/oracle/ of the working folder; "
                "run from the project folder, or make one with `piezohyd oracle`)"
            )
        lines.append(text)
    timing = ", ".join(compare.TIMING_COLUMNS)
    lines.append(
        f"compared with {published_dir} (timing columns not compared: {timing}); "
        "a difference is reported, not an error (exit code 0)"
    )
    return lines


# ------------------------------------------------------------------------------ run
#: the warnings of loading the models, each naming its model: printed as one ``warning: ...`` line
MODEL_WARNINGS = (ModelEnvWarning, TrustedModelWarning)


def build_controllers(
    a: argparse.Namespace, env_kwargs: dict, models: Path | None, classical: bool | None = None
) -> dict[str, Any]:
    """The controllers of the run (:func:`default_controllers` for the flags); the warnings of
    loading the models (an env-config mismatch, a zip unpickled under ``--trust-models``) are
    printed as one line each, ``warning: <message>``, on stderr; any other warning is re-issued."""
    with warnings.catch_warnings(record=True) as caught:
        for category in MODEL_WARNINGS:
            warnings.simplefilter("always", category)
        ctrls = default_controllers(
            env_kwargs,
            models,
            classical=a.classical if classical is None else classical,
            sb3=a.sb3,
            trust=a.trust_models,
        )
    for w in caught:
        if issubclass(w.category, MODEL_WARNINGS):
            print(f"warning: {' '.join(str(w.message).split())}", file=sys.stderr, flush=True)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return ctrls


def run_from_namespace(a: argparse.Namespace, argv: Sequence[str] | None = None) -> int:
    t0 = time.perf_counter()
    results = results_root(a)
    models = a.models
    if a.retrain:
        models = models if models is not None else results / "models"
        curves = a.curves or models.parent / "learning_curves"
        algos = a.algos or list(LEGACY_ALGOS)
        for algo in algos:
            shipped_config(f"{algo}.yml")  # a clear error before hours of training
        for algo in algos:
            for s in a.seeds:
                print(f"training {algo} seed {s} from scratch ...", flush=True)
                res = train(
                    TrainArgs(
                        algo=algo,
                        seed=s,
                        total_timesteps=a.retrain_timesteps,
                        resume=False,
                        log_dir=a.runs / f"{algo}_s{s}",
                        model_out=models / f"{algo}_s{s}.zip",
                        curve_out=curves / f"{algo}_s{s}.csv",
                        progress_bar=sys.stdout.isatty(),
                    )
                )
                print(f"  {res.num_timesteps} steps in {res.wall_s:.0f} s", flush=True)
    curves = a.curves or default_curves(models)
    env_kwargs = {"max_episode_steps": QUICK_STEPS} if a.quick else {}
    generalization = (not a.quick) if a.generalization is None else a.generalization
    n = a.episodes if a.episodes is not None else (QUICK_EPISODES if a.quick else DEFAULT_EPISODES)
    steps = EnvConfig.from_kwargs(env_kwargs).max_episode_steps
    models_dir = shipped_models_dir() if models is None else Path(models)
    n_models = len(model_files(models_dir)) if a.sb3 and models_dir.is_dir() else 0
    parts = ([f"{len(CLASSICAL_ROWS)} classical controllers"] if a.classical else []) + (
        [f"{n_models} SB3 models"] if a.sb3 else []
    )
    print(
        f"benchmark: {' + '.join(parts) or 'no controllers'} x {n} episodes of {steps} steps"
        + (f", then {len(CONDITIONS)} generalization conditions" if generalization else "")
        + f" -> {results / 'benchmark'}/; building the controllers (the first run of an install compiles "
        "the kernels, ~2 min)",
        flush=True,
    )
    published_dir, published = _published()
    ctrls = build_controllers(a, env_kwargs, models)
    command = _command(a)
    print(
        f"benchmarking {len(ctrls)} controllers: {', '.join(ctrls)} (built in {time.perf_counter() - t0:.0f} s)",
        flush=True,
    )
    res = run_benchmark(
        ctrls,
        n_episodes=a.episodes,
        seed=a.seed,
        out_dir=results,
        quick=a.quick,
        env_kwargs=env_kwargs,
        curves_dir=curves,
        command=command,
        verbose=True,
        generalization=generalization,
    )
    print(f"wrote {results / 'benchmark'}/ ({', '.join(p.name for p in res.files.values())}) in {res.wall_s:.1f} s")
    for line in comparison_lines(a, results / "benchmark", n, steps, generalization, published_dir, published):
        print(line, flush=True)
    return 0


def check_benchmark_paths(a: argparse.Namespace) -> None:
    """The folders the run reads and writes, checked before any work (``InputError`` naming the flag):
    ``--models`` and ``--curves`` must be folders (unless ``--retrain`` writes them), ``--models`` one
    with models in it, the results
    folder and, with ``--retrain``, the models', curves' and runs' folders must be writable."""
    check_output_dir(results_root(a), "--results")
    if a.retrain:
        models = Path(a.models) if a.models is not None else results_root(a) / "models"
        check_output_dir(models, "--models")
        check_output_dir(Path(a.curves) if a.curves is not None else models.parent / "learning_curves", "--curves")
        check_output_dir(a.runs, "--runs")
        return
    if a.sb3 and a.models is not None:
        check_input_dir(a.models, "--models")
        if not model_files(a.models):  # refused now, not after building the controllers (~2 min cold)
            raise InputError(
                f"--models {a.models}: no models in the folder (<algo>_s<seed> models as piezohyd train writes "
                "them); --no-models runs the benchmark without any"
            )
    if a.curves is not None:
        check_input_dir(a.curves, "--curves")


def run(a: argparse.Namespace) -> int:
    tracks = [load_track(t) for t in (a.track or V1_TRACKS)]
    legacy = [t for t in tracks if t.name == "legacy_v0"]
    if legacy and len(tracks) > 1:
        raise InputError("--track legacy_v0 runs the first rounds' benchmark on its own; name it alone")
    if not legacy:
        return run_tracks(a, tracks)
    if a.update_reference and (a.results is not None or a.quick):
        flag = "--results" if a.results is not None else "--quick"
        print(
            f"piezohyd benchmark: error: --update-reference writes ./results/benchmark/ (the published tables); "
            f"it takes no {flag}",
            file=sys.stderr,
        )
        return 2
    if a.sb3 or a.retrain:  # the classical controllers alone need no [rl]
        code = require_rl("benchmark")
        if code is not None:
            return code
    check_benchmark_paths(a)
    try:
        return run_from_namespace(a, getattr(a, "argv", None))
    except KeyboardInterrupt:
        return interrupted(
            "benchmark",
            f"nothing was replaced in {results_root(a) / 'benchmark'} "
            "(results are written as one set at the end): rerun the same command",
        )


#: the tracks of ``piezohyd benchmark`` without ``--track``
V1_TRACKS = ("ideal", "deploy")


def tracks_root(a: argparse.Namespace) -> Path:
    """The folder the track tables, scorecards and leaderboard go into (as :func:`results_root`)."""
    return results_root(a)


def published_tracks_dir() -> Path | None:
    """``results/tracks/`` of a source checkout (the published track tables), else ``None``."""
    repo = Path(__file__).resolve().parents[2]
    d = repo / "results" / "tracks"
    return d if (repo / "pyproject.toml").is_file() and d.is_dir() else None


def track_comparison(a: argparse.Namespace, track: Any, csv_path: Path) -> str:
    """One line: how this run's ``track.csv`` compares with the published one (a difference is
    information, the exit code stays 0), or why it is not compared."""
    name = f"{track.name}/track.csv"
    published = published_tracks_dir()
    if a.update_reference:
        return f"{name}: published (--update-reference)"
    if published is None or not (published / track.name / "track.csv").is_file():
        return f"{name}: not compared, no published table (results/tracks/{track.name}/track.csv)"
    if a.quick or a.episodes is not None or a.test_set != "test" or a.models is not None or not a.classical:
        return f"{name}: not compared, the published table is for the default run (piezohyd benchmark)"
    res = compare.compare_tables(
        compare.read_csv(csv_path), compare.read_csv(published / track.name / "track.csv"), ("controller",), name=name
    )
    return res.summary()


def run_tracks(a: argparse.Namespace, tracks: Sequence[Any]) -> int:
    """The v1 tracks' tables (:func:`~piezohyd_gym.agents.benchmark.track_run.run_track`), their
    scorecards and the leaderboard."""
    from piezohyd_gym.agents.benchmark.scorecard import write_leaderboard
    from piezohyd_gym.agents.benchmark.track_run import (
        PENDING_RL,
        pending_approaches,
        run_track,
        track_controllers,
        track_models_dir,
    )

    if a.update_reference and (a.results is not None or a.quick):
        flag = "--results" if a.results is not None else "--quick"
        raise InputError(f"--update-reference writes ./results/tracks/ (the published tables); it takes no {flag}")
    unsupported = [f for f, on in (("--retrain", a.retrain), ("--generalization", a.generalization)) if on]
    if unsupported:
        raise InputError(f"{', '.join(unsupported)}: only with --track legacy_v0 (the v1 tracks do not have it yet)")
    if a.sb3 and a.models is not None:
        code = require_rl("benchmark")
        if code is not None:
            return code
    check_benchmark_paths(a)
    root = tracks_root(a)
    check_output_dir(root, "--results")
    cards = root / "scorecards"
    for tr in tracks:
        steps = QUICK_STEPS if a.quick else tr.config().max_episode_steps
        ctrls = track_controllers(tr, max_episode_steps=steps) if a.classical else {}
        pending = PENDING_RL
        models_dir = a.models if a.models is not None else track_models_dir(tr.name)
        if a.sb3 and a.models is None and models_dir is not None and missing_rl_modules():
            print(
                f"warning: track {tr.name}: the shipped learned controllers in {models_dir} need the [rl] extra "
                f"({RL_INSTALL}); their rows are left out",
                file=sys.stderr,
                flush=True,
            )
            models_dir = None
        if a.sb3 and models_dir is not None:
            models = build_controllers(a, dict(tr.make_kwargs, max_episode_steps=steps), models_dir, classical=False)
            for name, m in models.items():  # scored where it was not trained: said, not refused
                trained = (getattr(m, "metadata", None) or {}).get("track") or {}
                if trained.get("name") != tr.name:
                    print(
                        f"warning: {name}: trained on track {trained.get('name', 'none (PiezoHydraulic-v0)')}, "
                        f"scored on {tr.name}",
                        file=sys.stderr,
                        flush=True,
                    )
            ctrls.update(models)
            pending = () if a.models is not None else pending_approaches(models)
        argv = ["piezohyd benchmark", f"--track {tr.name}"]
        argv += [f"--test-set {a.test_set}"] if a.test_set != "test" else []
        argv += ["--quick"] if a.quick else []
        argv += [f"--episodes {a.episodes}"] if a.episodes is not None else []
        argv += ["--update-reference"] if a.update_reference else []
        argv += ["--no-oracle"] if not a.oracle else []
        print(f"track {tr.name}: {len(ctrls)} controllers + oracle on {a.test_set} ...", flush=True)
        res = run_track(
            tr,
            ctrls,
            test_set=a.test_set,
            out_dir=root / "tracks",
            scorecard_dir=cards,
            quick=a.quick,
            n_episodes=a.episodes,
            oracle=a.oracle,
            oracle_cache=root / "oracle",
            oracle_read=(Path("results") / "oracle",),  # the published runs of the oracle
            pending=pending,
            command=" ".join(argv),
            verbose=True,
        )
        print(f"wrote {res.files['markdown']} in {res.wall_s:.0f} s", flush=True)
        print(track_comparison(a, tr, res.files["csv"]), flush=True)
    board = write_leaderboard(
        cards,
        root / "leaderboard.md",
        command=f"piezohyd leaderboard --scorecards {cards.as_posix()} --out {(root / 'leaderboard.md').as_posix()}",
    )
    print(f"wrote {board}", flush=True)
    return 0


def register(sub: Any) -> None:
    """Add the ``benchmark`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    b = sub.add_parser(
        "benchmark",
        help="benchmark the shipped models and the classical controllers",
        description="Evaluate every controller (the shipped SB3 models or --models DIR, and the "
        "classical ones) on the same seeded held-out episodes; writes ./runs/benchmark/ (tables and "
        "plots, replaced as one set; --update-reference: ./results/benchmark/, the published tables) "
        "and compares its tables with the published ones (relative tolerance "
        + ", ".join(f"{k} {v:g}" for k, v in compare.TABLE_RTOL.items())
        + f", absolute {compare.ATOL:g}; a difference is reported, the exit code stays 0). SB3 models need the [rl] extra: {RL_INSTALL}",
    )
    add_benchmark_arguments(b)
    b.set_defaults(func=run)
