"""``piezohyd tune``: Optuna hyperparameter search; the flags are the fields of
:class:`~piezohyd_gym.agents.hpo.tune.TuneSpec`."""

from __future__ import annotations

import argparse

from piezohyd_gym.agents.hpo import tune as hpo_tune
from piezohyd_gym.agents.hpo.report import seeds_note
from piezohyd_gym.agents.hpo.tune import TuneSpec
from piezohyd_gym.cli._common import (
    RL_INSTALL,
    TUNE_MODULES,
    check_output_dir,
    interrupted,
    require_rl,
)
from piezohyd_gym.cli._dataclass_args import add_arguments, from_namespace

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    code = require_rl("tune", TUNE_MODULES)
    if code is not None:
        return code
    spec = from_namespace(TuneSpec, a)
    r = spec.resolved()  # the ranges of the flags; the folders it writes, before any trial:
    check_output_dir(r.results, "--results")
    check_output_dir(r.runs, "--runs")
    try:
        out = hpo_tune.tune(spec)  # an InputError (a bad space or study name): main() reports it in one line
    except KeyboardInterrupt:
        return interrupted("tune", "the trial was queued again: rerun the same command to continue")
    c = out["counts"]
    print(
        f"study {spec.study_name or spec.algo}: {c['COMPLETE']} complete, {c['PRUNED']} pruned, {c['FAIL']} failed "
        f"or skipped, {c['RUNNING']} running elsewhere"
    )
    if out["best"] is not None:
        b = out["best"]
        print(
            f"best: trial {b.number}, settled RMSE {b.value:.5g}{seeds_note(b)}; "
            f"{', '.join(f'{k}={v}' for k, v in b.params.items())}"
        )
    print(f"{out['importances_note']}")
    print("wrote " + ", ".join(str(p) for p in out["files"].values()))
    return 0


def register(sub) -> None:
    """Add the ``tune`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    u = sub.add_parser(
        "tune",
        help="Optuna hyperparameter search for PPO / SAC / TD3 (resumable, multi-worker)",
        description="Optuna study over the hyperparameters of configs/<algo>_search.yml: each trial "
        "trains through piezohyd train's engine and is scored by the settled RMSE on the training-time "
        "evaluation episodes (reported during training, so the pruner stops bad trials; with "
        "--trial-seeds K, the mean over K seeds trained in lockstep). Storage: "
        "./results/tuning/<algo>.db (SQLite) or any SQLAlchemy URL; rerun the command, or run it on "
        "more machines, to continue or add workers. Writes results/tuning/<study>.csv, _best.yml "
        f"(for train --config) and .png. Needs the [rl] extra: {RL_INSTALL}",
    )
    add_arguments(u, TuneSpec)
    u.set_defaults(func=run)
