"""``piezohyd convert``: write the safe ``<model>.safetensors`` of SB3 model zips you trust."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

from piezohyd_gym.cli._common import require_rl

DESCRIPTION = (
    "Write <stem>.safetensors, the project's model file that loads without unpickling, next to each SB3 "
    "model <stem>.zip (with its _vecnormalize.pkl and .json) named, or every zip of a folder named; the zip "
    "and pickle stay (training and resume use them). Converting unpickles the zip and the pickle, which runs "
    "any code in them: convert only models from a source you trust, and say so with --trust-models (without "
    "it nothing is converted). Each converted policy is loaded back and must act as the zip does, bit for "
    "bit. See docs/safety.md."
)


def _sources(paths: list[Path]) -> list[Path]:
    from piezohyd_gym.errors import InputError

    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            zips = sorted(p.glob("*.zip"))
            if not zips:
                raise InputError(f"{p}: a folder without SB3 model zips <algo>_s<seed>.zip")
            out += zips
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: no such model file or folder")
    return out


def run(a: argparse.Namespace) -> int:
    code = require_rl("convert")
    if code is not None:
        return code
    from piezohyd_gym.agents.rl.models import convert_model

    sources = _sources(a.models)  # an InputError: main prints it as one line (a traceback with --debug)
    for src in sources:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            safe = convert_model(src, trust=a.trust_models)
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr, flush=True)
        print(f"{src} -> {safe}", flush=True)
    return 0


def register(sub: Any) -> None:
    """Add the ``convert`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    p = sub.add_parser(
        "convert",
        help="write the safe <model>.safetensors of SB3 model zips you trust",
        description=DESCRIPTION,
    )
    p.add_argument("models", nargs="+", type=Path, metavar="MODEL", help="an SB3 model <stem>.zip, or a folder of them")
    p.add_argument(
        "--trust-models",
        action="store_true",
        help="I trust the source of these models: unpickle them (which runs any code in them) to convert them; "
        "required (docs/safety.md)",
    )
    p.set_defaults(func=run)
