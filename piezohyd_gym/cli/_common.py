"""What the subcommands share: the [rl] extra check and the results folder."""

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
        print(f"piezohyd {command} needs the [rl] extra (missing: {', '.join(missing)}): {RL_INSTALL}",
              file=sys.stderr)
        return 2
    return None
