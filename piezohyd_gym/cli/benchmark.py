"""``piezohyd benchmark``: every controller on the same held-out episodes."""

from __future__ import annotations

import argparse

from piezohyd_gym.cli._common import RL_INSTALL, require_rl


def run(a: argparse.Namespace) -> int:
    if a.sb3 or a.retrain:  # the classical controllers alone need no [rl]
        code = require_rl("benchmark")
        if code is not None:
            return code
    from piezohyd_gym.agents.benchmark.run import run_from_namespace

    return run_from_namespace(a, a.argv)


def register(sub) -> None:
    """Add the ``benchmark`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    from piezohyd_gym.agents.benchmark.run import add_benchmark_arguments

    b = sub.add_parser("benchmark", help="benchmark the shipped models and the classical controllers",
                       description="Evaluate every controller (the shipped SB3 models or --models DIR, and the "
                       "classical ones) on the same seeded held-out episodes; writes ./results/benchmark/ "
                       f"(tables and plots, replaced as one set). SB3 models need the [rl] extra: {RL_INSTALL}")
    add_benchmark_arguments(b)
    b.set_defaults(func=run)
