"""Command-line flags generated from an argument dataclass: each flag is declared once, on its field.

A field is a flag when its ``metadata`` has a ``"help"`` (argparse's help text; it may use
``%(default)s``); the other keys, all optional:

``"flag"``
    the option string (default ``--<name with dashes>``); the value lands in the field's name
``"type"``
    the function that reads the text (default from the annotation: ``int``, ``float``,
    ``Path``, else the text); a ``ValueError`` it raises is reported by argparse with its
    message: ``piezohyd <cmd>: error: argument --flag: <message>``.  A numeric flag's is a
    :class:`~piezohyd_gym._number_readers.Number` (its range):
    :func:`~piezohyd_gym._number_readers.check_values` applies
    the same range to an instance made through the API
``"choices"``, ``"metavar"``, ``"required"``
    as for ``add_argument``
``"append"``
    a repeatable flag; for a ``dict`` field the values are ``(key, value)`` pairs, collected
    into the dict

A ``bool`` field is a switch: the flag sets it to the opposite of its default (name it
``--no-...`` when the default is true).  The flag's default is the field's default.

    add_arguments(parser, TrainArgs)          # --algo, --seed, ...
    args = from_namespace(TrainArgs, ns)      # back into the dataclass
    check_values(args)                        # the ranges, for an instance made in code
                                              # (piezohyd_gym._number_readers)
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "flags", "from_namespace"]

#: annotations read without a "type" in the metadata
_READERS = {int: int, float: float, Path: Path, str: None}


def flags(cls: type) -> list[dataclasses.Field]:
    """The fields of ``cls`` that are flags (those with a ``help``), in order."""
    return [f for f in dataclasses.fields(cls) if "help" in f.metadata]


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _annotation(cls: type, f: dataclasses.Field) -> Any:
    """The field's type, ``X`` of ``X | None``."""
    hint = typing.get_type_hints(cls)[f.name]
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        hint = args[0] if len(args) == 1 else hint
    return typing.get_origin(hint) or hint


def _reader(fn: Callable[[str], Any]) -> Callable[[str], Any]:
    """``fn`` with its ``ValueError`` turned into argparse's error, message kept."""

    def read(text: str) -> Any:
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    read.__name__ = getattr(fn, "__name__", "value")
    read.__wrapped__ = fn  # the reader itself (a Number: its range), for the parser's readers
    return read


def add_arguments(p: argparse.ArgumentParser, cls: type) -> None:
    """Add a flag to ``p`` for each field of ``cls`` with a ``help`` (see the module docstring)."""
    for f in flags(cls):
        m = f.metadata
        kind = _annotation(cls, f)
        default = _default(f)
        kw: dict[str, Any] = {"dest": f.name, "help": m["help"]}
        if kind is bool:
            kw["action"] = "store_false" if default else "store_true"
            kw["default"] = bool(default)
        else:
            reader = _reader(m["type"]) if "type" in m else _READERS.get(kind)
            if reader is not None:
                kw["type"] = reader
            if m.get("append"):
                kw["action"] = "append"
                kw["default"] = []  # argparse copies it before appending
            else:
                kw["default"] = default
            for key in ("choices", "metavar", "required"):
                if key in m:
                    kw[key] = m[key]
        p.add_argument(m.get("flag", "--" + f.name.replace("_", "-")), **kw)


def from_namespace(cls: type, ns: argparse.Namespace, **given: Any) -> Any:
    """An instance of ``cls`` from the flags of ``ns`` (those :func:`add_arguments` added) and ``given``."""
    kw: dict[str, Any] = {}
    for f in flags(cls):
        if not hasattr(ns, f.name):
            continue
        value = getattr(ns, f.name)
        if f.metadata.get("append") and isinstance(_default(f), dict):
            value = dict(value or [])
        kw[f.name] = value
    return cls(**{**kw, **given})
