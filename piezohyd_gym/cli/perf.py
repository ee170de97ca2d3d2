"""``piezohyd perf``: speed vs Gymnasium's own environments, accuracy at the default step (results/perf.*)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from piezohyd_gym.cli._common import check_output_dir, results_dir
from piezohyd_gym.studies.perf import run_perf

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    d = run_perf(check_output_dir(results_dir(a), "--results"), quick=a.quick)
    print(json.dumps(d["summary"], indent=2, default=float))
    return 0


def register(sub) -> None:
    """Add the ``perf`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    f = sub.add_parser(
        "perf", help="speed and accuracy vs Gymnasium's Pendulum-v1 / CartPoleVectorEnv (results/perf.*)"
    )
    f.add_argument(
        "--results", type=Path, default=None, help="output folder (default ./results, quick: ./results/quick)"
    )
    f.add_argument("--quick", action="store_true", help="fewer repeats and sizes (for tests)")
    f.set_defaults(func=run)
