"""``piezohyd sensitivity``: which parameter of a randomization preset costs a classical controller what
(:mod:`piezohyd_gym.studies.sensitivity`; results/robust_sensitivity.{md,json})."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from piezohyd_gym._number_readers import positive_int
from piezohyd_gym.cli._common import check_output_dir, results_dir
from piezohyd_gym.studies import sensitivity as study

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    res = check_output_dir(results_dir(a), "--results")  # before the study's minutes
    try:
        out = study.sensitivity(a.controller, a.episodes, a.preset)
    except ValueError as exc:  # an unknown controller or preset
        print(f"piezohyd sensitivity: error: {exc}", file=sys.stderr)
        return 2
    res.mkdir(parents=True, exist_ok=True)
    cmd = " ".join(["piezohyd sensitivity", *getattr(a, "argv", [])])
    (res / "robust_sensitivity.json").write_text(json.dumps(out, indent=2) + "\n")
    (res / "robust_sensitivity.md").write_text(study.to_markdown(out, cmd))
    print(study.to_markdown(out, cmd))
    return 0


def register(sub) -> None:
    """Add the ``sensitivity`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    p = sub.add_parser(
        "sensitivity",
        help="settled RMSE of a classical controller with each randomization "
        "parameter alone at either end of its range (results/robust_sensitivity.*)",
        description=study.__doc__.split("\n\n")[0],
    )
    p.add_argument("--controller", default="inverse_ff_dob", help="classical controller name (default inverse_ff_dob)")
    p.add_argument("--episodes", type=positive_int, default=16, help="episodes per plant (default 16)")
    p.add_argument("--preset", default="robust", help="randomization preset (default robust)")
    p.add_argument("--results", type=Path, default=None, help="output folder (default ./results)")
    p.set_defaults(func=run)
