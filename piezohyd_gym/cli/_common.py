"""What the subcommands share: the checks of the folders they read and write, the [rl] extra check,
the results folder, the Ctrl-C message (the numeric flags' readers: :mod:`piezohyd_gym._number_readers`)."""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from piezohyd_gym.errors import InputError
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


# ---------------------------------------------------------------- output paths
def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_dir(path: Path | str, flag: str) -> Path:
    """Refuse, before any work, a folder ``flag`` names that cannot be written.

    ``InputError`` naming the flag: ``path`` (or a folder above it) is a file, or the first
    existing folder on the way is not writable.  The folder is not created.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path}: is a file, not a folder")
    p = _first_existing(path)
    if not p.is_dir():
        raise InputError(f"{flag} {path}: {p} is a file, not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {path}: the folder {p} is not writable")
    return path


def check_output_file(path: Path | str, flag: str) -> Path:
    """Refuse, before any work, a file ``flag`` names that cannot be written (a folder, or in an unwritable one)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{flag} {path}: the file is not writable")
    check_output_dir(path.parent, flag)
    return path


def check_input_dir(path: Path | str, flag: str) -> Path:
    """``InputError`` naming the flag unless ``path`` is an existing folder."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{flag} {path}: no such folder")
    if not path.is_dir():
        raise InputError(f"{flag} {path}: is a file, not a folder")
    return path


def check_input_file(path: Path | str, flag: str) -> Path:
    """``InputError`` naming the flag unless ``path`` is an existing, readable file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{flag} {path}: no such file")
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, not a file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{flag} {path}: the file is not readable")
    return path


def os_error_line(exc: OSError) -> str:
    """An ``OSError`` about a path in one line: ``<path>: <reason>`` (``<path> -> <path2>: <reason>``)."""
    reason = exc.strerror or str(exc)
    if exc.filename is None:
        return reason
    where = str(exc.filename) + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
    return f"{where}: {reason}"
