"""Train PPO / SAC / TD3 on ``PiezoHydraulic-v0`` (native vector env through the SB3 adapter).

::

    piezohyd train --algo ppo --seed 0                      # configs/ppo.yml, resumes if interrupted
    piezohyd train --algo sac --seed 1 --total-timesteps 200000
    python -m agents.train --algo td3 --seed 0 --no-resume  # from scratch

The hyperparameters come from ``configs/<algo>.yml`` (rl-baselines3-zoo's format, which
``python -m rl_zoo3.train`` reads as well; see :mod:`agents.hyperparams`); the arguments of
:class:`TrainArgs` override the file's ``n_timesteps``, ``n_envs`` and ``env_kwargs``.  The
file's ``env_wrapper`` (e.g. :class:`piezohyd_gym.wrappers.AbsoluteVoltage`) is applied in
its vector form to the native vector env, which the training keeps.

A run writes into ``log_dir`` (default ``runs/<algo>_s<seed>``, git-ignored):
TensorBoard events (``tensorboard --logdir runs``), ``learning_curve.csv`` and
``evaluations.npz`` (periodic evaluation on fixed held-out episodes), and
``checkpoints/`` (see :mod:`agents.callbacks`).  Run again with the same arguments and
it resumes from the newest checkpoint with ``reset_num_timesteps=False`` for the
remaining steps (replay buffer and VecNormalize statistics included); the learning
curve is continued from the checkpoint (rows past its step count, evaluations of lost
work, are dropped) and so is its ``wall_time_s`` (from the checkpoint's recorded wall
time).  Without a checkpoint (a run killed before its first one) it starts from scratch
with a fresh curve.  At the end the model goes to ``model_out`` (default
``results/models/<algo>_s<seed>.zip``), its VecNormalize statistics (if ``normalize``)
to ``<model>_vecnormalize.pkl``, a ``<model>.json`` with the run's metadata (config,
budget, wall time, and :func:`piezohyd_gym.agents.rl.provenance.training_record`: the resolved
env config and its fingerprint, the machine, torch threads, package version and commit), and the
learning curve to ``results/learning_curves/<algo>_s<seed>.csv``; all atomically.

Heavy imports (torch, SB3) happen inside the functions, so importing this module (the
``piezohyd`` CLI does, to build its parser) is cheap.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = [
    "TrainArgs",
    "TrainResult",
    "EnvKwargError",
    "train",
    "parse_env_kwarg",
    "check_env_kwargs",
    "add_train_arguments",
    "args_from_namespace",
    "main",
]

ALGOS = ("ppo", "sac", "td3")


@dataclass
class TrainArgs:
    """Arguments of a training run (CleanRL ``Args`` style; every field is a CLI flag)."""

    algo: str = "ppo"
    """the algorithm: ``ppo``, ``sac`` or ``td3``"""
    seed: int = 0
    """seed of the algorithm (torch, action sampling) and of the training envs (sub-env ``i`` gets ``seed + i``)"""
    config: Path | None = None
    """hyperparameter file (rl-baselines3-zoo style YAML); default the shipped ``configs/<algo>.yml``"""
    total_timesteps: int | None = None
    """total environment steps (over all sub-envs); default ``n_timesteps`` of the config"""
    n_envs: int | None = None
    """number of sub-envs of the native vector env; default ``n_envs`` of the config"""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """keyword arguments of ``PiezoHydraulic-v0``, merged over the config's ``env_kwargs``"""
    eval_freq: int = 20_000
    """evaluate every this many environment steps (0: never)"""
    n_eval_episodes: int = 16
    """held-out episodes per evaluation (run as one batch)"""
    eval_seed: int = 1_000_000
    """base seed of the evaluation episodes (fixed: every evaluation sees the same episodes)"""
    checkpoint_freq: int = 50_000
    """write a resumable checkpoint every this many environment steps (0: only at the end)"""
    results: Path | None = None
    """output folder of the model and its curve; default ``./results`` (of the working directory)"""
    log_dir: Path | None = None
    """run folder (TensorBoard, learning curve, checkpoints); default ``./runs/<algo>_s<seed>``"""
    model_out: Path | None = None
    """where the final model goes; default ``<results>/models/<algo>_s<seed>.zip``"""
    curve_out: Path | None = None
    """copy of the learning curve; default ``<results>/learning_curves/<algo>_s<seed>.csv``"""
    progress_bar: bool = True
    """show SB3's progress bar (needs tqdm and rich; silently off without them)"""
    resume: bool = True
    """resume from the newest checkpoint in ``log_dir``; off: start from scratch (old checkpoints and curve are deleted)"""
    device: str = "cpu"
    """torch device"""
    torch_threads: int = 1
    """torch intra-op threads (small MLPs: 1 is fastest next to the simulator)"""
    verbose: int = 0
    """SB3 verbosity (1: print the training statistics)"""

    def resolved(self) -> "TrainArgs":
        """A copy with the defaults that depend on ``algo``/``seed`` filled in."""
        algo = self.algo.lower()
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; expected one of {ALGOS}")
        from piezohyd_gym.package_data import default_results_dir, shipped_config

        tag = f"{algo}_s{self.seed}"
        results = Path(self.results) if self.results else default_results_dir()
        return dataclasses.replace(
            self,
            algo=algo,
            config=Path(self.config) if self.config else shipped_config(f"{algo}.yml"),
            results=results,
            log_dir=Path(self.log_dir) if self.log_dir else Path("runs") / tag,
            model_out=Path(self.model_out) if self.model_out else results / "models" / f"{tag}.zip",
            curve_out=Path(self.curve_out) if self.curve_out else results / "learning_curves" / f"{tag}.csv",
        )


@dataclass
class TrainResult:
    model: Any
    model_path: Path
    num_timesteps: int
    resumed_from: int | None
    wall_s: float
    steps_per_s: float
    curve: list[dict[str, float]]


def _set_threads(n: int) -> None:
    import torch

    if n and n > 0:
        torch.set_num_threads(int(n))


class EnvKwargError(ValueError):
    """An env keyword argument (``--env-kwarg`` or the config's ``env_kwargs``) the env refuses."""


def _probe_env(env_kwargs: dict) -> None:
    """Build and reset one scalar env with ``env_kwargs``: raises what the env raises."""
    from piezohyd_gym.envs.piezo_env import PiezoHydraulicEnv

    env = PiezoHydraulicEnv(**env_kwargs)
    try:
        env.reset(seed=0)
    finally:
        env.close()


def _reason(exc: Exception) -> str:
    return str(exc) if isinstance(exc, (ValueError, TypeError)) else f"{type(exc).__name__}: {exc}"


def check_env_kwargs(config_kwargs: dict, cli_kwargs: dict, config_where: str = "config") -> None:
    """Check the env keyword arguments before training; the error names the one at fault.

    The config's ``env_kwargs`` first (``<config>: env_kwargs: <reason>``), then each
    ``--env-kwarg`` in order on top of those before it (``--env-kwarg KEY=VALUE: <reason>``,
    the value as it was read): an unknown keyword, a value of the wrong type or out of
    range, or one the env refuses at reset.  Raises :class:`EnvKwargError`.
    """
    merged = dict(config_kwargs)
    try:
        _probe_env(merged)
    except Exception as exc:  # noqa: BLE001 - reported, with the keyword, as the env's refusal
        raise EnvKwargError(f"{config_where}: env_kwargs: {_reason(exc)}") from None
    for key, value in cli_kwargs.items():
        merged[key] = value
        try:
            _probe_env(merged)
        except Exception as exc:  # noqa: BLE001
            raise EnvKwargError(f"--env-kwarg {key}={value!r}: {_reason(exc)}") from None


def _make_train_env(n_envs: int, env_kwargs: dict, seed: int, wrap_vector_env=None):
    """The native vector env, wrapped by the config's ``env_wrapper`` (vector form), as an SB3 VecEnv."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecMonitor

    import piezohyd_gym  # noqa: F401
    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter

    vec = gym.make_vec("PiezoHydraulic-v0", num_envs=n_envs, **env_kwargs)
    if wrap_vector_env is not None:
        vec = wrap_vector_env(vec)
    venv = SB3VecEnvAdapter(vec)
    venv.seed(seed)
    return VecMonitor(venv)


def _save_model_outputs(model, a: TrainArgs, meta: dict, curve: list[dict]) -> None:
    from piezohyd_gym._atomic import atomic_open, atomic_write_text
    from piezohyd_gym.agents.rl.callbacks import write_curve
    from piezohyd_gym.agents.rl.models import vecnormalize_path

    with atomic_open(a.model_out, "wb") as f:
        model.save(f)
    vn = model.get_vec_normalize_env()
    vpath = vecnormalize_path(a.model_out)
    if vn is not None:
        import pickle

        with atomic_open(vpath, "wb") as f:
            pickle.dump(vn, f)
    elif vpath.exists():
        vpath.unlink()  # stale statistics of an earlier normalized model
    atomic_write_text(a.model_out.with_suffix(".json"), json.dumps(meta, indent=2, default=str) + "\n")
    write_curve(a.curve_out, curve)


def train(args: TrainArgs, extra_callbacks: Sequence[Any] = (), on_eval: Callable | None = None) -> TrainResult:
    """Run (or resume) one training; see the module docstring.

    ``on_eval(row, rollout)`` is called after each periodic evaluation (see
    :class:`~piezohyd_gym.agents.rl.callbacks.EvalCheckpointCallback`); ``piezohyd tune``
    reports its trials' intermediate values through it.
    """
    a = args.resolved()
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    from piezohyd_gym.agents.rl.callbacks import EvalCheckpointCallback, latest_checkpoint, read_curve, write_curve, write_evaluations
    from piezohyd_gym.agents.rl.zoo_config import load_algo_config
    from piezohyd_gym.agents.rl.provenance import display_path, training_record
    from piezohyd_gym.agents.rl.models import algo_class

    cfg = load_algo_config(a.config, a.algo)
    total = int(a.total_timesteps if a.total_timesteps is not None else cfg.n_timesteps)
    n_envs = int(a.n_envs if a.n_envs is not None else cfg.n_envs)
    check_env_kwargs(cfg.env_kwargs, a.env_kwargs, str(a.config))
    env_kwargs = {**cfg.env_kwargs, **a.env_kwargs}
    _set_threads(a.torch_threads)
    log_dir = a.log_dir
    log_dir.mkdir(parents=True, exist_ok=True)
    cls = algo_class(a.algo)

    found = latest_checkpoint(log_dir) if a.resume else None
    if not a.resume:
        shutil.rmtree(log_dir / "checkpoints", ignore_errors=True)
    if found is None:
        # from scratch: a fresh curve, also after a run killed before its first checkpoint
        # (its evaluations belong to lost work, and would make this run skip its own)
        for name in ("learning_curve.csv", "evaluations.npz"):
            (log_dir / name).unlink(missing_ok=True)

    # a resumed run reseeds its envs past the first session's streams (new episodes, still reproducible)
    env_seed = a.seed if found is None else a.seed + 7919 * (1 + int(found[1]["num_timesteps"]))
    env = _make_train_env(n_envs, env_kwargs, env_seed, cfg.wrap_vector_env)
    if cfg.normalize is not None:
        env = VecNormalize(env, **cfg.normalize)

    resumed_from = None
    elapsed = 0.0
    if found is not None:
        folder, state = found
        if state.get("algo", a.algo) != a.algo:
            raise ValueError(
                f"{folder} is a checkpoint of {state['algo']!r}, not {a.algo!r}: use another --log-dir or --no-resume"
            )
        resumed_from = int(state["num_timesteps"])
        elapsed = float(state.get("wall_time_s", 0.0))
        if cfg.normalize is not None:
            vpath = folder / "vecnormalize.pkl"
            env = VecNormalize.load(str(vpath), env.venv)
            env.training = True
        model = cls.load(folder / "model.zip", env=env, device=a.device, tensorboard_log=str(log_dir))
        if (folder / "replay_buffer.pkl").exists():
            model.load_replay_buffer(folder / "replay_buffer.pkl")
        # evaluations after the checkpoint belonged to lost work: drop them, then continue the curve
        # (and its wall time, from the checkpoint's)
        curve_path = log_dir / "learning_curve.csv"
        rows = [r for r in read_curve(curve_path) if r["timesteps"] <= resumed_from]
        write_curve(curve_path, rows)
        if rows or (log_dir / "evaluations.npz").exists():
            write_evaluations(log_dir, rows)
    else:
        model = cls(
            cfg.policy,
            env,
            seed=a.seed,
            device=a.device,
            verbose=a.verbose,
            tensorboard_log=str(log_dir),
            **cfg.hyperparams,
        )

    run_info = {
        "algo": a.algo,
        "seed": a.seed,
        "config": display_path(a.config),  # configs/<name> or relative: no machine's path
        "total_timesteps": total,
        "n_envs": n_envs,
        "env_kwargs": env_kwargs,
        "normalize": cfg.normalize,
        "env_wrapper": cfg.env_wrapper,
        "hyperparams": cfg.raw,
    }
    cb = EvalCheckpointCallback(
        log_dir,
        eval_freq=a.eval_freq,
        n_eval_episodes=a.n_eval_episodes,
        eval_seed=a.eval_seed,
        checkpoint_freq=a.checkpoint_freq,
        env_kwargs=env_kwargs,
        run_info=run_info,
        elapsed_s=elapsed,
        verbose=a.verbose,
        on_eval=on_eval,
    )
    remaining = total - int(model.num_timesteps)
    progress = a.progress_bar and _progress_available()
    t0 = time.perf_counter()
    start_steps = int(model.num_timesteps)
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList([cb, *extra_callbacks]),
            reset_num_timesteps=found is None,
            tb_log_name=a.algo.upper(),
            progress_bar=progress,
        )
    wall = time.perf_counter() - t0
    done_steps = int(model.num_timesteps) - start_steps
    curve = read_curve(log_dir / "learning_curve.csv")
    meta = dict(
        run_info,
        num_timesteps=int(model.num_timesteps),
        wall_time_s=cb.wall_time() if remaining > 0 else elapsed,
        resumed_from=resumed_from,
        final_eval=curve[-1] if curve else None,
        sb3_version=_sb3_version(),
        # the resolved env config (checked against the current env by the benchmark and
        # tests/test_shipped_models.py), the machine, torch threads and the code version
        **training_record(env_kwargs),
    )
    _save_model_outputs(model, a, meta, curve)
    env.close()
    return TrainResult(
        model=model,
        model_path=a.model_out,
        num_timesteps=int(model.num_timesteps),
        resumed_from=resumed_from,
        wall_s=wall,
        steps_per_s=done_steps / wall if wall > 0 and done_steps > 0 else float("nan"),
        curve=curve,
    )


def _sb3_version() -> str:
    import stable_baselines3

    return stable_baselines3.__version__


def _progress_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


# ----------------------------------------------------------------------------- CLI
def parse_env_kwarg(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--env-kwarg``: the value as a Python literal, else the plain string.

    ``ast.literal_eval`` reads numbers (``1e5``, ``2.07e5``, ``-3``), ``True`` / ``False``,
    ``None``, strings in quotes, tuples and lists (``(0, 2.07e5)``); anything else
    (``trbdf2``, ``calibrated``) is taken as the string it is.
    """
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    key, value = key.strip(), value.strip()
    if not key.isidentifier():
        raise argparse.ArgumentTypeError(f"--env-kwarg {text}: {key!r} is not a keyword name")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return key, value


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The :class:`TrainArgs` flags (``--algo``, ``--seed``, ...), for ``piezohyd train``."""
    d = TrainArgs()
    p.add_argument("--algo", choices=ALGOS, default=d.algo, help="algorithm (default ppo)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed (default 0)")
    p.add_argument("--config", type=Path, default=None, help="hyperparameter YAML (default: the shipped configs/<algo>.yml)")
    p.add_argument("--total-timesteps", type=lambda s: int(float(s)), default=None,
                   help="total environment steps (default: n_timesteps of the config)")
    p.add_argument("--n-envs", type=int, default=None, help="sub-envs (default: n_envs of the config)")
    p.add_argument("--env-kwarg", dest="env_kwargs", type=parse_env_kwarg, action="append", default=[],
                   metavar="KEY=VALUE", help="keyword argument of PiezoHydraulic-v0, repeatable; VALUE as a Python "
                   "literal (1e5, True, None, (0, 2e5)), else a string")
    p.add_argument("--eval-freq", type=lambda s: int(float(s)), default=d.eval_freq,
                   help=f"evaluate every N env steps (default {d.eval_freq}; 0 = never)")
    p.add_argument("--n-eval-episodes", type=int, default=d.n_eval_episodes,
                   help=f"episodes per evaluation (default {d.n_eval_episodes})")
    p.add_argument("--checkpoint-freq", type=lambda s: int(float(s)), default=d.checkpoint_freq,
                   help=f"checkpoint every N env steps (default {d.checkpoint_freq})")
    p.add_argument("--results", type=Path, default=None,
                   help="output folder of the model and its learning curve (default ./results)")
    p.add_argument("--log-dir", type=Path, default=None, help="run folder (default ./runs/<algo>_s<seed>)")
    p.add_argument("--model-out", type=Path, default=None, help="final model (default <results>/models/<algo>_s<seed>.zip)")
    p.add_argument("--curve-out", type=Path, default=None,
                   help="learning-curve copy (default <results>/learning_curves/<algo>_s<seed>.csv)")
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--no-resume", dest="resume", action="store_false",
                   help="start from scratch even if a checkpoint exists (deletes it)")
    p.add_argument("--device", default=d.device, help="torch device (default cpu)")
    p.add_argument("--torch-threads", type=int, default=d.torch_threads, help="torch threads (default 1)")
    p.add_argument("--verbose", type=int, default=d.verbose, help="SB3 verbosity (default 0)")


def args_from_namespace(ns: argparse.Namespace) -> TrainArgs:
    names = {f.name for f in dataclasses.fields(TrainArgs)}
    kw = {k: v for k, v in vars(ns).items() if k in names}
    kw["env_kwargs"] = dict(kw.get("env_kwargs") or [])
    return TrainArgs(**kw)


def run_from_namespace(ns: argparse.Namespace) -> int:
    a = args_from_namespace(ns)
    try:
        res = train(a)
    except EnvKwargError as exc:  # a usage error: one line, before any training
        print(f"piezohyd train: error: {exc}", file=sys.stderr)
        return 2
    src = f" (resumed from {res.resumed_from})" if res.resumed_from is not None else ""
    last = res.curve[-1] if res.curve else None
    ev = f"; last eval: return {last['mean_reward']:.2f}, rmse {last['rmse']:.4f}" if last else ""
    print(
        f"{a.algo} seed {a.seed}: {res.num_timesteps} steps{src} in {res.wall_s:.1f} s "
        f"({res.steps_per_s:.0f} steps/s){ev}; model {res.model_path}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m piezohyd_gym.agents.rl.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(p)
    return run_from_namespace(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
