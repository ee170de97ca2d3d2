"""What the subcommands share: the [rl] extra check, the results folder, the Ctrl-C message."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from piezohyd_gym.package_data import default_results_dir

#: modules of the [rl] extra that train / benchmark import
RL_MODULES = ("stable_baselines3", "torch", "yaml")
#: and the ones tune / train --seeds import
TUNE_MODULES = ("optuna",)
RL_INSTALL = 'pip install "piezohyd-gym[rl]"'


def results_dir(a: argparse.Namespace) -> Path:
    """``--results`` or the default: ``./results`` (``./results/quick`` with ``--quick``)."""
    return Path(a.results) if a.results is not None else default_results_dir(getattr(a, "quick", False))


def missing_rl_modules() -> list[str]:
    """The [rl] extra's modules that are not installed."""
    return [m for m in RL_MODULES if importlib.util.find_spec(m) is None]


def require_rl(command: str, extra: tuple[str, ...] = ()) -> int | None:
    """Exit code 2 with a one-line message when the [rl] extra is missing, else ``None``."""
    missing = missing_rl_modules() + [m for m in extra if importlib.util.find_spec(m) is None]
    if missing:
        print(f"piezohyd {command} needs the [rl] extra (missing: {', '.join(missing)}): {RL_INSTALL}", file=sys.stderr)
        return 2
    return None


def interrupted(command: str, what: str = "") -> int:
    """Report a Ctrl-C of ``piezohyd <command>``: one line on stderr, no traceback; returns 130.

    ``what`` says what was saved and how to go on, e.g. ``"12288 steps done; last checkpoint
    (10240 steps) in runs/ppo_s0/checkpoints: rerun the same command to resume from it"``; the
    line is ``piezohyd <command>: interrupted; <what>`` (``piezohyd <command>: interrupted``
    without it).  Use it in the subcommand's ``run``::

        try:
            out = work(...)
        except KeyboardInterrupt:
            return interrupted("benchmark", "nothing was written: rerun the same command")

    (:func:`piezohyd_gym.cli.main.main` catches a KeyboardInterrupt that no subcommand caught
    the same way, with no ``what``).
    """
    print(f"piezohyd {command}: interrupted" + (f"; {what}" if what else ""), file=sys.stderr, flush=True)
    return 130
