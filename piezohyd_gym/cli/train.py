"""``piezohyd train``: train PPO / SAC / TD3 (resumable); ``--seeds`` trains several seeds as an Optuna study.

The flags are the fields of :class:`~piezohyd_gym.agents.rl.train.TrainArgs` and, for
``--seeds``, of :class:`~piezohyd_gym.agents.hpo.seeds.SeedsSpec`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from piezohyd_gym.agents.hpo.seeds import SeedsSpec, train_seeds
from piezohyd_gym.agents.rl import train as rl_train
from piezohyd_gym.agents.rl.train import TrainArgs, TrainingInterrupted, check_device, load_config
from piezohyd_gym.cli._common import (
    RL_INSTALL,
    TUNE_MODULES,
    check_output_dir,
    check_output_file,
    interrupted,
    require_rl,
)
from piezohyd_gym.cli._dataclass_args import add_arguments, flags, from_namespace

__all__ = ["register", "run", "args_from_namespace", "seeds_option_defaults"]


def args_from_namespace(ns: argparse.Namespace) -> TrainArgs:
    """The :class:`TrainArgs` of a parsed ``piezohyd train`` command line."""
    return from_namespace(TrainArgs, ns)


def seeds_option_defaults() -> dict[str, Any]:
    """The ``train`` options that only mean something with ``--seeds``, and their defaults."""
    return {f.name: f.default for f in flags(SeedsSpec) if f.name != "seeds"}


def _interrupt_note(exc: KeyboardInterrupt, a: TrainArgs) -> str:
    """What a Ctrl-C of one run left behind, and how to go on."""
    if not isinstance(exc, TrainingInterrupted):
        return "before training started: rerun the same command"
    if exc.checkpoint_steps is None:
        return f"{exc.num_timesteps} steps done, before the first checkpoint: a rerun starts from scratch"
    how = "rerun the same command" if a.resume else "rerun it without --no-resume"
    return (
        f"{exc.num_timesteps} steps done; last checkpoint ({exc.checkpoint_steps} steps) in "
        f"{exc.log_dir / 'checkpoints'}: {how} to resume from it"
    )


def check_train_args(a: TrainArgs, seeds: bool = False) -> None:
    """What a run would refuse after minutes or hours, refused now (``InputError`` naming the flag):
    the ranges of the flags given through the API, the config (a missing file, bad YAML, an unknown
    key), the device, and the folders and files it writes (a file where a folder goes, a folder that
    cannot be written).  ``seeds``: the per-seed run folders under ./runs."""
    r = a.resolved()
    load_config(r.config, r.algo)
    check_device(r.device)
    check_output_dir(r.results, "--results")
    if seeds:
        check_output_dir(Path("runs"), "--log-dir")  # runs/<algo>_s<seed>
        return
    check_output_dir(r.log_dir, "--log-dir")
    check_output_file(r.model_out, "--model-out")
    check_output_file(r.curve_out, "--curve-out")


def _run_one(a: TrainArgs) -> int:
    def on_resume(folder, steps: int) -> None:
        print(f"piezohyd train: resuming from checkpoint {folder} at {steps} steps", flush=True)

    check_train_args(a)
    try:
        res = rl_train.train(a, on_resume=on_resume)
    except KeyboardInterrupt as exc:
        return interrupted("train", _interrupt_note(exc, a))
    src = f" (resumed from {res.resumed_from})" if res.resumed_from is not None else ""
    last = res.curve[-1] if res.curve else None
    ev = f"; last eval: return {last['mean_reward']:.2f}, rmse {last['rmse']:.4f}" if last else ""
    print(
        f"{a.algo} seed {a.seed}: {res.num_timesteps} steps{src} in {res.wall_s:.1f} s "
        f"({res.steps_per_s:.0f} steps/s){ev}; model {res.model_path}"
    )
    return 0


def _run_seeds(ns: argparse.Namespace) -> int:
    spec = from_namespace(SeedsSpec, ns, train=args_from_namespace(ns))
    check_train_args(spec.train, seeds=True)
    try:
        rows = train_seeds(spec)  # an InputError: main() reports it in one line (a traceback with --debug)
    except KeyboardInterrupt:
        return interrupted("train", "rerun the same command to continue (each seed resumes from its checkpoint)")
    print("seed  trial  steps     settled RMSE  resumed from  worker                model")
    for r in rows:
        rm = f"{r['rmse_settled']:.4f}" if r["rmse_settled"] is not None else "-"
        print(
            f"{r['seed']:<5} {r['trial'] if r['trial'] is not None else '-':<6} {r['num_timesteps'] or '-':<9} "
            f"{rm:<13} {r['resumed_from'] if r['resumed_from'] is not None else '-':<13} "
            f"{r['worker'] or '-':<21} {r['model'] or '-'}"
        )
    return 0 if all(r["trial"] is not None for r in rows) else 1


def run(a: argparse.Namespace) -> int:
    if a.seeds is None:
        given = [k for k, v in seeds_option_defaults().items() if getattr(a, k) != v]
        if given:
            print(f"piezohyd train: error: --{given[0].replace('_', '-')} needs --seeds", file=sys.stderr)
            return 2
    code = require_rl("train", TUNE_MODULES if a.seeds is not None else ())
    if code is not None:
        return code
    if a.seeds is not None:
        return _run_seeds(a)
    return _run_one(args_from_namespace(a))


def register(sub) -> None:
    """Add the ``train`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    t = sub.add_parser(
        "train",
        help="train PPO / SAC / TD3 on PiezoHydraulic-v0 (resumes an interrupted run)",
        description="Train an SB3 agent; hyperparameters from the shipped configs/<algo>.yml "
        "(rl-baselines3-zoo style) or --config. Logs, TensorBoard and checkpoints in "
        "./runs/<algo>_s<seed>; the model goes to ./results/models/<algo>_s<seed>.zip. Rerun the "
        f"same command to resume. With --seeds, several seeds run as the trials of an Optuna study "
        f"(--jobs local workers; the same command on other machines with a shared --storage adds "
        f"workers). Needs the [rl] extra: {RL_INSTALL}",
    )
    add_arguments(t, TrainArgs)
    add_arguments(t, SeedsSpec)
    t.set_defaults(func=run)
