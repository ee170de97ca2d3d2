"""``piezohyd reproduce``: regenerate the paper's table and figures (results/fig_*, reproduce.*)."""

from __future__ import annotations

import argparse
from pathlib import Path

from piezohyd_gym.cli._common import check_output_dir, results_dir
from piezohyd_gym.studies.reproduce import reproduce

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    reproduce(check_output_dir(results_dir(a), "--results"), quick=a.quick)
    return 0


def register(sub) -> None:
    """Add the ``reproduce`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    r = sub.add_parser("reproduce", help="regenerate the paper's table and figures into ./results")
    r.add_argument(
        "--results", type=Path, default=None, help="output folder (default ./results, quick: ./results/quick)"
    )
    r.add_argument("--quick", action="store_true", help="coarser runs (for tests)")
    r.set_defaults(func=run)
