"""The ``piezohyd`` console script: one entry point, one subcommand per job.

    piezohyd reproduce   regenerate the paper's table and figures (results/fig_*, reproduce.*)
    piezohyd calibrate   fit the open parameters to Table 2 (results/calibration/, table2_comparison.*)
    piezohyd accuracy    integrator accuracy against a tight Radau reference (results/accuracy.*)
    piezohyd perf        speed vs Gymnasium's own environments, accuracy at the default step (results/perf.*)
    piezohyd train       train PPO / SAC / TD3 (shipped configs/<algo>.yml), resumable (results/models/);
                         --seeds 0-9 trains several seeds as the trials of an Optuna study
    piezohyd tune        Optuna hyperparameter search (configs/<algo>_search.yml), resumable, shareable
                         across machines (results/tuning/)
    piezohyd benchmark   every controller on the same held-out episodes (results/benchmark/)

Every command writes under ./results of the current folder (--results DIR to change it);
--quick runs write under ./results/quick.  train, tune and benchmark need the [rl] extra.
Each subcommand has --help.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from piezohyd_gym.cli import benchmark as _benchmark
from piezohyd_gym.cli import gains as _gains, oracle as _oracle
from piezohyd_gym.cli._common import RL_INSTALL, TUNE_MODULES, missing_rl_modules, require_rl
from piezohyd_gym.cli._common import results_dir as _results

#: subcommands in their own modules, each with register(subparsers)
COMMANDS = (_benchmark, _oracle, _gains)

__all__ = ["build_parser", "main", "missing_rl_modules"]


def _cmd_calibrate(a: argparse.Namespace) -> int:
    from piezohyd_gym.studies.calibration import calibrate, calibration_check

    t0 = time.perf_counter()
    results = _results(a)
    if a.check:
        calibration_check(results, loop_target=a.loop_target, chamber2_fraction=a.chamber2_fraction)
        print(f"wrote {results}/calibration_check.(json|md) in {time.perf_counter() - t0:.1f} s")
        return 0
    out_config = a.out or results / "calibration" / "actuator_calibrated.toml"
    out = calibrate(out_config=out_config, results_dir=results, loop_target=a.loop_target,
                    chamber2_fraction=a.chamber2_fraction)
    print(f"wrote {out_config} (and actuator_paper_refit.toml beside it) and {results}/table2_comparison.(csv|md) "
          f"in {time.perf_counter() - t0:.1f} s; worst error {out['worst_error_pct']:.2f} %")
    return 0


def _cmd_reproduce(a: argparse.Namespace) -> int:
    from piezohyd_gym.studies.reproduce import reproduce

    reproduce(_results(a), quick=a.quick)
    return 0


def _cmd_accuracy(a: argparse.Namespace) -> int:
    from piezohyd_gym.studies.accuracy import accuracy_study

    cases = None if a.cases is None else [c.strip() for c in a.cases.split(",") if c.strip()]
    try:
        accuracy_study(_results(a), quick=a.quick, cases=cases)
    except ValueError as e:
        print(f"piezohyd accuracy: error: {e}", file=sys.stderr)
        return 2
    return 0


def _cmd_perf(a: argparse.Namespace) -> int:
    import json

    from piezohyd_gym.studies.perf import run_perf

    d = run_perf(_results(a), quick=a.quick)
    print(json.dumps(d["summary"], indent=2, default=float))
    return 0


def _cmd_train(a: argparse.Namespace) -> int:
    if a.seeds is None:
        from piezohyd_gym.agents.hpo.tune import seeds_option_defaults

        given = [k for k, v in seeds_option_defaults().items() if getattr(a, k) != v]
        if given:
            print(f"piezohyd train: error: --{given[0].replace('_', '-')} needs --seeds", file=sys.stderr)
            return 2
    code = require_rl("train", TUNE_MODULES if a.seeds is not None else ())
    if code is not None:
        return code
    if a.seeds is not None:
        from piezohyd_gym.agents.hpo.tune import run_seeds_from_namespace

        return run_seeds_from_namespace(a)
    from piezohyd_gym.agents.rl.train import run_from_namespace

    return run_from_namespace(a)


def _cmd_tune(a: argparse.Namespace) -> int:
    code = require_rl("tune", TUNE_MODULES)
    if code is not None:
        return code
    from piezohyd_gym.agents.hpo.tune import run_tune_from_namespace

    return run_tune_from_namespace(a)


def _add_rl_commands(sub) -> None:
    # agents.train / agents.hpo / agents.benchmark import torch, SB3 and Optuna only inside their functions
    from piezohyd_gym.agents.hpo.tune import add_seeds_arguments, add_tune_arguments
    from piezohyd_gym.agents.rl.train import add_train_arguments

    t = sub.add_parser("train", help="train PPO / SAC / TD3 on PiezoHydraulic-v0 (resumes an interrupted run)",
                       description="Train an SB3 agent; hyperparameters from the shipped configs/<algo>.yml "
                       "(rl-baselines3-zoo style) or --config. Logs, TensorBoard and checkpoints in "
                       "./runs/<algo>_s<seed>; the model goes to ./results/models/<algo>_s<seed>.zip. Rerun the "
                       f"same command to resume. With --seeds, several seeds run as the trials of an Optuna study "
                       f"(--jobs local workers; the same command on other machines with a shared --storage adds "
                       f"workers). Needs the [rl] extra: {RL_INSTALL}")
    add_train_arguments(t)
    add_seeds_arguments(t)
    t.set_defaults(func=_cmd_train)

    u = sub.add_parser("tune", help="Optuna hyperparameter search for PPO / SAC / TD3 (resumable, multi-worker)",
                       description="Optuna study over the hyperparameters of configs/<algo>_search.yml: each trial "
                       "trains through piezohyd train's engine and is scored by the settled RMSE on the training-time "
                       "evaluation episodes (reported during training, so the pruner stops bad trials; with "
                       "--trial-seeds K, the mean over K seeds trained in lockstep). Storage: "
                       "./results/tuning/<algo>.db (SQLite) or any SQLAlchemy URL; rerun the command, or run it on "
                       "more machines, to continue or add workers. Writes results/tuning/<study>.csv, _best.yml "
                       f"(for train --config) and .png. Needs the [rl] extra: {RL_INSTALL}")
    add_tune_arguments(u)
    u.set_defaults(func=_cmd_tune)



def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="piezohyd", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    c = sub.add_parser("calibrate", help="fit the model to the paper's Table 2")
    c.add_argument("--out", type=Path, default=None,
                   help="parameter file to write (default <results>/calibration/actuator_calibrated.toml; "
                   "in the project, --out configs/actuator_calibrated.toml updates the shipped set)")
    c.add_argument("--results", type=Path, default=None, help="folder for table2_comparison.* (default ./results)")
    c.add_argument("--loop-target", type=float, default=0.12,
                   help="assumed stack minor-loop width, fraction of the 1000 V stroke (default 0.12)")
    c.add_argument("--chamber2-fraction", type=float, default=0.25, help="V20 / (V1 + V20) (default 0.25)")
    c.add_argument("--check", action="store_true",
                   help="instead of fitting, check the fit is falsifiable: leave-one-out, fake tables, "
                   "identifiability; writes <results>/calibration_check.(json|md) (a few minutes)")
    c.set_defaults(func=_cmd_calibrate)

    r = sub.add_parser("reproduce", help="regenerate the paper's table and figures into ./results")
    r.add_argument("--results", type=Path, default=None, help="output folder (default ./results, quick: ./results/quick)")
    r.add_argument("--quick", action="store_true", help="coarser runs (for tests)")
    r.set_defaults(func=_cmd_reproduce)

    s = sub.add_parser("accuracy", help="integrator accuracy vs scipy Radau, convergence order")
    s.add_argument("--results", type=Path, default=None, help="output folder (default ./results, quick: ./results/quick)")
    s.add_argument("--quick", action="store_true", help="fewer step sizes, shorter horizon (for tests)")
    s.add_argument("--cases", default=None, metavar="NAME[,NAME]",
                   help="run only these cases (sine_1hz, pulse_500hz, contact); the others are kept from "
                        "the existing accuracy.json")
    s.set_defaults(func=_cmd_accuracy)

    f = sub.add_parser("perf", help="speed and accuracy vs Gymnasium's Pendulum-v1 / CartPoleVectorEnv (results/perf.*)")
    f.add_argument("--results", type=Path, default=None, help="output folder (default ./results, quick: ./results/quick)")
    f.add_argument("--quick", action="store_true", help="fewer repeats and sizes (for tests)")
    f.set_defaults(func=_cmd_perf)

    _add_rl_commands(sub)
    for command in COMMANDS:
        command.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    a.argv = argv[1:]  # the subcommand's own arguments (the benchmark records its command line)
    return int(a.func(a) or 0)


if __name__ == "__main__":
    sys.exit(main())
