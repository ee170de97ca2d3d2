"""What the subcommands share: the readers of numeric flags, the checks of the folders they write, the
[rl] extra check, the results folder, the Ctrl-C message."""

from __future__ import annotations

import argparse
import importlib.util
import math
import numbers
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


# ----------------------------------------------------------------- numeric flags
class NumberError(InputError, argparse.ArgumentTypeError):
    """A flag's number out of its range: argparse reports its message (``ArgumentTypeError``), the
    API's callers catch a ``ValueError`` (:class:`~piezohyd_gym.errors.InputError`)."""


class Number:
    """The reader of a numeric flag and its range, for ``add_argument(type=...)`` and field metadata.

    ``Number(int, 1)`` reads an integer >= 1; ``Number(float, 0, 1, open_lo=True, open_hi=True)``
    a finite number in (0, 1); ``Number(int, 1, steps=True)`` a number of steps, also written
    ``2e4`` or ``1.5e5`` (a whole number: ``2.5`` is refused, not truncated).  Called with the
    text of the flag, it returns the value or raises :class:`NumberError`, which argparse
    reports as ``piezohyd <cmd>: error: argument --flag: expected ..., got '...'``
    (exit 2).  :meth:`check` applies the same range to a value given through the API.
    NaN and infinity are never in range.
    """

    def __init__(
        self,
        kind: type,
        lo: float | None = None,
        hi: float | None = None,
        *,
        open_lo: bool = False,
        open_hi: bool = False,
        steps: bool = False,
    ):
        self.kind, self.lo, self.hi, self.open_lo, self.open_hi, self.steps = kind, lo, hi, open_lo, open_hi, steps
        self.__name__ = kind.__name__  # argparse names the type by it

    def accepted(self) -> str:
        """What is accepted, in words: ``an integer >= 1``, ``a number in (0, 1)``."""
        what = "a whole number of steps" if self.steps else "an integer" if self.kind is int else "a number"
        if self.kind is float and (self.lo is None or self.hi is None):
            what = "a finite number"  # (an interval says it)
        lo, hi = _text(self.lo), _text(self.hi)
        if lo is not None and hi is not None:
            return f"{what} in {'(' if self.open_lo else '['}{lo}, {hi}{')' if self.open_hi else ']'}"
        if lo is not None:
            return f"{what} {'>' if self.open_lo else '>='} {lo}"
        if hi is not None:
            return f"{what} {'<' if self.open_hi else '<='} {hi}"
        return what

    def in_range(self, value: float) -> bool:
        if self.kind is float and not math.isfinite(value):
            return False
        if self.lo is not None and (value <= self.lo if self.open_lo else value < self.lo):
            return False
        if self.hi is not None and (value >= self.hi if self.open_hi else value > self.hi):
            return False
        return True

    def _read(self, text: str) -> float | int | None:
        text = text.strip()
        if self.kind is int:
            try:
                return int(text, 10)
            except ValueError:
                pass
            if not self.steps:
                return None
        try:
            value = float(text)
        except ValueError:
            return None
        if self.kind is float:
            return value
        if not math.isfinite(value) or not value.is_integer():
            return None
        return int(value)

    def __call__(self, text: str) -> float | int:
        value = self._read(text)
        if value is None or not self.in_range(value):
            extra = " (20000, 2e4)" if self.steps else ""
            raise NumberError(f"expected {self.accepted()}{extra}, got {text!r}")
        return value

    def check(self, value: object, name: str) -> None:
        """``InputError`` (``<name> must be <accepted>, got <value>``) unless ``value`` is in range."""
        kind = numbers.Integral if self.kind is int else numbers.Real  # numpy's numbers too
        if isinstance(value, bool) or not isinstance(value, kind) or not self.in_range(value):
            raise InputError(f"{name} must be {self.accepted()}, got {value!r}")

    def __repr__(self) -> str:
        return f"Number({self.accepted()})"


def _text(bound: float | None) -> str | None:
    """A range's end as written: ``1``, ``0.5``, ``4294967295``."""
    if bound is None:
        return None
    return str(int(bound)) if float(bound).is_integer() else f"{bound:g}"


#: the readers of the numeric flags (each flag's range named once, here or at its flag)
positive_int = Number(int, 1)
nonnegative_int = Number(int, 0)
#: a number of environment steps >= 1 (``20000``, ``2e4``); ``nonnegative_steps``: 0 allowed (0 = never)
positive_steps = Number(int, 1, steps=True)
nonnegative_steps = Number(int, 0, steps=True)
#: a seed of numpy's and torch's generators (``np.random.seed`` takes 0 .. 2**32 - 1)
seed_int = Number(int, 0, 2**32 - 1)
positive_float = Number(float, 0, open_lo=True)
#: a fraction strictly between 0 and 1
open_fraction = Number(float, 0, 1, open_lo=True, open_hi=True)
#: SB3's verbosity: 0 (quiet), 1 (info), 2 (debug)
sb3_verbosity = Number(int, 0, 2)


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
