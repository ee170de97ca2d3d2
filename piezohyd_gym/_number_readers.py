"""Numbers read from text, each with its range: the readers of the numeric flags and fields.

One :class:`Number` per kind of value (``positive_int``, ``seed_int``, ``open_fraction``, ...)
names its range once.  The CLI passes it as argparse's ``type=`` (a bad value is then
argparse's one-line usage error, exit 2); an argument dataclass of the API (``TrainArgs``,
``TuneSpec``, ``SeedsSpec``) puts it in its fields' metadata (``"type"``), from which
``piezohyd_gym.cli._dataclass_args`` makes the flags and :func:`check_values` checks an
instance made in code.  It lives outside ``cli/`` because those dataclasses (in ``agents/``)
use it: the core does not import the shell.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
from typing import Any

from piezohyd_gym.errors import InputError

__all__ = [
    "Number",
    "NumberError",
    "check_values",
    "nonnegative_int",
    "nonnegative_steps",
    "open_fraction",
    "positive_float",
    "positive_int",
    "positive_steps",
    "sb3_verbosity",
    "seed_int",
]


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
nonnegative_float = Number(float, 0)
#: a fraction strictly between 0 and 1
open_fraction = Number(float, 0, 1, open_lo=True, open_hi=True)
#: SB3's verbosity: 0 (quiet), 1 (info), 2 (debug)
sb3_verbosity = Number(int, 0, 2)


def check_values(obj: Any) -> None:
    """Check each field of the dataclass instance ``obj`` whose flag reads a number against the
    flag's range (its ``"type"`` has a ``check``, as :class:`Number`);
    ``None`` (a default left to the config) passes.  ``InputError``:
    ``TrainArgs.total_timesteps must be a whole number of steps >= 1, got 0``."""
    for f in dataclasses.fields(obj):
        check = getattr(f.metadata.get("type"), "check", None)
        value = getattr(obj, f.name)
        if check is not None and value is not None:
            check(value, f"{type(obj).__name__}.{f.name}")
