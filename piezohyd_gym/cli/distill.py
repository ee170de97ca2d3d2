"""``piezohyd distill``: distil the oracle into a sensor-only policy on a track (DAgger), resumable.

The flags are the fields of :class:`~piezohyd_gym.agents.rl.dagger.DaggerArgs`; ``--seeds``
runs several seeds, ``--jobs`` of them at once (one process each).  The model goes to
``<models>/<track>/td3_dagger_s<seed>.safetensors`` with its ``.json`` (rounds, labels,
the oracle's labelling time, the wall and CPU time); the rounds' data and students go to
``runs/dagger/<track>/<name>/``, so the same command again goes on where it stopped.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from piezohyd_gym._number_readers import positive_int
from piezohyd_gym.agents.hpo.seeds import parse_seeds
from piezohyd_gym.agents.rl.dagger import DaggerArgs
from piezohyd_gym.cli._common import RL_INSTALL, interrupted, require_rl
from piezohyd_gym.cli._dataclass_args import add_arguments, from_namespace

__all__ = ["register", "run"]


def _one(a) -> str:
    from piezohyd_gym.agents.rl.dagger import run_dagger

    tag = f"[{a.track} seed {a.seed}]"
    res = run_dagger(a, log=lambda line: print(f"{tag}{line}", flush=True))
    best = res.rounds[res.best_round]
    return (
        f"{tag} {res.meta['labels']} labels, {res.meta['oracle_label_wall_s']:.0f} s labelling; "
        f"round {res.best_round} kept (validation settled RMSE {best['validation_rmse']:.4f}); model {res.model_path}"
    )


def run(ns: argparse.Namespace) -> int:
    code = require_rl("distill")
    if code is not None:
        return code
    from piezohyd_gym.errors import InputError

    seeds = ns.seeds
    if seeds is not None and ns.name is not None and len(seeds) > 1:
        raise InputError("--name names one model; with several --seeds leave it out")
    if ns.jobs > 1 and seeds is None:
        print("piezohyd distill: error: --jobs needs --seeds", file=sys.stderr)
        return 2
    base = from_namespace(DaggerArgs, ns)
    runs = [base] if seeds is None else [dataclasses.replace(base, seed=s) for s in seeds]
    try:
        if ns.jobs == 1 or len(runs) == 1:
            lines = [_one(a) for a in runs]
        else:
            with ProcessPoolExecutor(min(ns.jobs, len(runs)), mp_context=get_context("spawn")) as pool:
                lines = list(pool.map(_one, runs))
    except KeyboardInterrupt:
        return interrupted("distill", "rerun the same command to go on from the last finished round")
    for line in lines:
        print(line)
    return 0


def register(sub) -> None:
    """Add the ``distill`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    p = sub.add_parser(
        "distill",
        help="distil the oracle into a sensor-only policy on a track (DAgger), resumable",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1]
        + f" Labels every visited state with the oracle MPC (about 4-5 ms each). Needs the [rl] extra: {RL_INSTALL}",
    )
    add_arguments(p, DaggerArgs)
    p.add_argument(
        "--seeds", type=parse_seeds, default=None, metavar="SEEDS", help="several seeds (0-4, 0,3,5); replaces --seed"
    )
    p.add_argument("--jobs", type=positive_int, default=1, help="seeds at once, one process each (default %(default)s)")
    p.set_defaults(func=run)
