"""``piezohyd oracle``: run the oracle MPC on the benchmark's episodes and store its run for the benchmark."""

from __future__ import annotations

import argparse
from pathlib import Path

from piezohyd_gym._number_readers import positive_int, seed_int
from piezohyd_gym.agents.controllers.oracle import DEFAULT_DIR, run_oracle
from piezohyd_gym.agents.evaluation.metrics import DEFAULT_EPISODES, DEFAULT_SEED
from piezohyd_gym.cli._common import check_output_dir, interrupted

DESCRIPTION = (
    "Run the oracle MPC (true plant, true ambient, full target preview) on the benchmark's episodes "
    f"and store its actions and metrics for the benchmark ({DEFAULT_DIR}/; minutes: ~2 ms per env-step)."
)


def add_oracle_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--episodes", type=positive_int, default=DEFAULT_EPISODES, help=f"episodes (default {DEFAULT_EPISODES})"
    )
    p.add_argument(
        "--seed", type=seed_int, default=DEFAULT_SEED, help=f"base seed of the episodes (default {DEFAULT_SEED})"
    )
    p.add_argument("--steps", type=positive_int, default=None, help="max_episode_steps (default: the env's, 1000)")
    p.add_argument("--out", type=Path, default=DEFAULT_DIR, help=f"folder of the cache (default {DEFAULT_DIR})")
    p.add_argument(
        "--horizon", type=positive_int, default=None, help="planning horizon [steps] (default: OracleMPC's, 20)"
    )
    p.add_argument(
        "--iterations",
        type=positive_int,
        default=None,
        help="Gauss-Newton iterations per step (default: OracleMPC's, 3)",
    )


def run(a: argparse.Namespace) -> int:
    env_kwargs = {} if a.steps is None else {"max_episode_steps": a.steps}
    kw = {k: v for k, v in (("horizon", a.horizon), ("iterations", a.iterations)) if v is not None}
    check_output_dir(a.out, "--out")
    try:
        run_oracle(a.episodes, a.seed, env_kwargs, a.out, verbose=True, **kw)
    except KeyboardInterrupt:
        return interrupted("oracle", f"nothing was written to {a.out}")
    return 0


def register(sub) -> None:
    """Add the ``oracle`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    p = sub.add_parser(
        "oracle",
        help="run the oracle MPC on the benchmark's episodes (the benchmark replays it)",
        description=DESCRIPTION,
    )
    add_oracle_arguments(p)
    p.set_defaults(func=run)
