"""The ``piezohyd`` console script: one entry point, one subcommand per job.

    piezohyd reproduce   regenerate the paper's table and figures (results/fig_*, reproduce.*)
    piezohyd calibrate   fit the open parameters to Table 2 (results/calibration/, table2_comparison.*)
    piezohyd accuracy    integrator accuracy against a tight Radau reference (results/accuracy.*)
    piezohyd perf        speed vs Gymnasium's own environments, accuracy at the default step (results/perf.*)
    piezohyd train       train PPO / SAC / TD3 (shipped configs/<algo>.yml), resumable (results/models/);
                         --seeds 0-9 trains several seeds as the trials of an Optuna study
    piezohyd tune        Optuna hyperparameter search (configs/<algo>_search.yml), resumable, shareable
                         across machines (results/tuning/)
    piezohyd distill     distil the oracle into a sensor-only policy on a track (DAgger), resumable
    piezohyd benchmark   every controller on the same held-out episodes (./runs/benchmark/, compared with
                         the published results/benchmark/; --update-reference rewrites those)
    piezohyd oracle      run the oracle MPC on the benchmark's episodes and store it (results/oracle/)
    piezohyd gains       tune the classical controllers' gains on training seeds (configs/classical.toml)
    piezohyd sensitivity what each randomization parameter alone costs a classical controller
                         (results/robust_sensitivity.*)

Every command writes under ./results of the current folder (--results DIR to change it), except
benchmark, which writes ./runs/benchmark/ unless --update-reference; --quick runs write under
./results/quick.  train, tune and benchmark with SB3 models need the [rl] extra.
Each subcommand has --help.

A user error (a flag out of range, a file that is missing or not what it should be, a folder
that cannot be written) is one line, `piezohyd <command>: error: ...`, and exit code 2;
`piezohyd --debug <command> ...` shows its traceback instead.  Any other error is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys

from piezohyd_gym.cli import (
    accuracy,
    benchmark,
    calibrate,
    convert,
    distill,
    evaluate,
    gains,
    leaderboard,
    oracle,
    perf,
    reproduce,
    sensitivity,
    train,
    tune,
)
from piezohyd_gym.cli._common import interrupted, os_error_line
from piezohyd_gym.errors import InputError

#: the subcommands, each a module with register(subparsers) (which sets func=run), in --help order
COMMANDS = (
    calibrate,
    reproduce,
    accuracy,
    perf,
    train,
    tune,
    distill,
    benchmark,
    evaluate,
    leaderboard,
    oracle,
    gains,
    sensitivity,
    convert,
)

__all__ = ["COMMANDS", "USER_ERRORS", "build_parser", "main"]

#: what a subcommand raises for the user's input (a flag, a file or folder they named): one line, exit 2
#: (the OS errors only when they name a path)
USER_ERRORS = (InputError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError, FileExistsError)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="piezohyd", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--debug", action="store_true", help="show the traceback of a user error (a bad flag or file) as well"
    )
    sub = ap.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    at = argv.index(a.command) if a.command in argv else 0
    a.argv = argv[at + 1 :]  # the subcommand's own arguments (the benchmark records its command line)
    try:
        return int(a.func(a) or 0)
    except KeyboardInterrupt:  # one the subcommand did not report itself
        return interrupted(a.command)
    except USER_ERRORS as exc:
        if a.debug or (isinstance(exc, OSError) and exc.filename is None and not isinstance(exc, FileNotFoundError)):
            raise
        text = os_error_line(exc) if isinstance(exc, OSError) else str(exc)
        print(f"piezohyd {a.command}: error: {' '.join(text.split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
