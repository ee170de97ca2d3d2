"""Checked dataclass fields: one field factory and one check for every frozen parameter class.

A field carries its check in ``metadata["spec"]`` (a :class:`Spec`: kind and range) next to
its default, and its documentation where the class keeps one (``unit``, ``doc``).
:func:`check` returns the checked, normalised value (float, int, bool, tuple of floats, or a
choice's value) or raises ``ValueError`` naming the field by the key it is given: the
parameter sets name ``[section] key``, the seat ``SeatParams.key``, the env config the
keyword.  :func:`check_fields` runs it over every field of a dataclass that has a spec, in
field order, and stores the normalised values (frozen-safe).

Used by :mod:`piezohyd_gym.physics.params`, :class:`piezohyd_gym.physics.valve.SeatParams`
and :class:`piezohyd_gym.envs.config.EnvConfig`.  Nothing here imports the project.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

__all__ = ["Spec", "spec_field", "check", "check_fields", "is_number"]


@dataclass(frozen=True)
class Spec:
    """How one field is checked: ``kind`` and its range ``lo``/``hi``.

    ``kind``: ``"number"`` (a finite real), ``"fraction"`` (a number in ``[lo, hi]``),
    ``"integer"``, ``"numbers"`` (a non-empty list of numbers, at most ``max_len``),
    ``"choice"`` (one value of ``choice``, a :class:`~piezohyd_gym.physics.choices.Choice`)
    or ``"bool"``.  ``hi_note`` follows an upper-bound error (``" (sanity bound)"`` where
    ``hi`` is one); ``int_range``: an integer's error says ``must be an integer in [lo, hi]``."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo itself excluded ("> lo")
    choice: Any = None
    max_len: int = 0
    hi_note: str = " (sanity bound)"
    int_range: bool = False


def spec_field(default: Any, spec: Spec, **metadata: Any) -> Any:
    """A dataclass field with its check (``metadata["spec"]``) and any further metadata."""
    return field(default=default, metadata={"spec": spec, **metadata})


def is_number(v: Any) -> bool:
    """A real number and not a bool (NumPy scalars included)."""
    return isinstance(v, (numbers.Real, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _bounds(key: str, v: float, s: Spec) -> None:
    if s.kind == "fraction":
        if not s.lo <= v <= s.hi:
            raise ValueError(f"{key} must be in [{s.lo:g}, {s.hi:g}], got {v!r}")
        return
    if s.lo is not None:
        if s.lo_open and not v > s.lo:
            raise ValueError(f"{key} must be > {s.lo:g}, got {v!r}")
        if not s.lo_open and not v >= s.lo:
            raise ValueError(f"{key} must be >= {s.lo:g}, got {v!r}")
    if s.hi is not None and not v <= s.hi:
        raise ValueError(f"{key} must be <= {s.hi:g}{s.hi_note}, got {v!r}")


def check(key: str, s: Spec, v: Any) -> Any:
    """The checked (and normalised: float, int, bool, tuple of floats) value of one field;
    ``ValueError`` naming ``key`` otherwise."""
    if s.kind == "choice":
        return s.choice.check(v, key)
    if s.kind == "bool":
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{key} must be a bool, got {v!r}")
        return bool(v)
    if s.kind == "integer":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)):
            if s.int_range:
                raise ValueError(f"{key} must be an integer in [{s.lo:g}, {s.hi:g}], got {v!r}")
            raise ValueError(f"{key} must be an integer, got {v!r}")
        v = int(v)
        if s.int_range and not s.lo <= v <= s.hi:
            raise ValueError(f"{key} must be an integer in [{s.lo:g}, {s.hi:g}], got {v!r}")
        _bounds(key, v, s)
        return v
    if s.kind in ("number", "fraction"):
        if not is_number(v):
            raise ValueError(f"{key} must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"{key} must be finite, got {v!r}")
        _bounds(key, v, s)
        return v
    if s.kind == "numbers":
        seq = v.tolist() if hasattr(v, "tolist") and getattr(v, "ndim", None) == 1 else v
        if not isinstance(seq, (list, tuple)) or not all(is_number(x) for x in seq):
            raise ValueError(f"{key} must be a list of numbers, got {v!r}")
        out = tuple(float(x) for x in seq)
        if not 1 <= len(out) <= s.max_len:
            raise ValueError(f"{key} must have 1 to {s.max_len} entries, got {len(out)}")
        if not all(math.isfinite(x) for x in out):
            raise ValueError(f"{key} must hold finite numbers, got {list(out)!r}")
        if not all(s.lo <= x <= s.hi for x in out):
            raise ValueError(f"{key} entries must be in [{s.lo:g}, {s.hi:g}]{s.hi_note}, got {list(out)!r}")
        return out
    raise AssertionError(f"unknown spec kind {s.kind!r}")  # pragma: no cover


def check_fields(obj: Any, key: Callable[[str], str]) -> None:
    """Check and normalise every field of the dataclass ``obj`` that has a spec, in field
    order, in place (frozen-safe setattr); ``key(name)`` names a field in the errors."""
    for f in fields(obj):
        s = f.metadata.get("spec")
        if s is not None:
            object.__setattr__(obj, f.name, check(key(f.name), s, getattr(obj, f.name)))
