"""Train PPO / SAC / TD3 on ``PiezoHydraulic-v0`` (native vector env through the SB3 adapter).

::

    piezohyd train --algo ppo --seed 0                      # configs/ppo.yml, resumes if interrupted
    piezohyd train --algo sac --seed 1 --total-timesteps 200000
    piezohyd train --algo td3 --seed 0 --no-resume          # from scratch

The hyperparameters come from ``configs/<algo>.yml`` (rl-baselines3-zoo's format, which
``python -m rl_zoo3.train`` reads as well; see :mod:`piezohyd_gym.agents.rl.zoo_config`); the
arguments of :class:`TrainArgs` (the flags of ``piezohyd train``, :mod:`piezohyd_gym.cli.train`) override the file's ``n_timesteps``, ``n_envs`` and ``env_kwargs``.  The
file's ``env_wrapper`` (e.g. :class:`piezohyd_gym.wrappers.AbsoluteVoltage`) is applied in
its vector form to the native vector env, which the training keeps.

A run writes into ``log_dir`` (default ``runs/<algo>_s<seed>``, git-ignored):
TensorBoard events (``tensorboard --logdir runs``), ``learning_curve.csv`` and
``evaluations.npz`` (periodic evaluation on fixed held-out episodes), and
``checkpoints/`` (see :mod:`piezohyd_gym.agents.rl.callbacks`).  Run again with the same arguments and
it resumes from the newest checkpoint with ``reset_num_timesteps=False`` for the
remaining steps (replay buffer and VecNormalize statistics included); the learning
curve is continued from the checkpoint (rows past its step count, evaluations of lost
work, are dropped) and so is its ``wall_time_s`` (from the checkpoint's recorded wall
time).  Without a checkpoint (a run killed before its first one) it starts from scratch
with a fresh curve.  At the end the model goes to ``model_out`` (default
``results/models/<algo>_s<seed>.zip``), its VecNormalize statistics (if ``normalize``)
to ``<model>_vecnormalize.pkl``, the safe model file that the benchmark and the evaluation
load without unpickling to ``<model>.safetensors``
(:mod:`piezohyd_gym.agents.rl.policy_file`), a ``<model>.json`` with the run's metadata (config,
budget, wall time, and :func:`piezohyd_gym.agents.rl.provenance.training_record`: the resolved
env config and its fingerprint, the machine, torch threads, package version and commit), and the
learning curve to ``results/learning_curves/<algo>_s<seed>.csv``; all atomically.

A Ctrl-C during the training raises :class:`TrainingInterrupted` (a ``KeyboardInterrupt``
that says how far the run got and which checkpoint a rerun resumes from), after closing
the progress bar and the envs.

Heavy imports (torch, SB3) happen inside the functions, so importing this module (the
``piezohyd`` CLI does, to build its parser) is cheap.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import pickle
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from piezohyd_gym._atomic import atomic_open, atomic_write_text
from piezohyd_gym._number_readers import (
    check_values,
    nonnegative_float,
    nonnegative_steps,
    positive_int,
    positive_steps,
    sb3_verbosity,
    seed_int,
)
from piezohyd_gym.agents.evaluation.tracks import check_not_test_seeds, clear_of_test_blocks, load_track
from piezohyd_gym.agents.rl.models import vecnormalize_path
from piezohyd_gym.agents.rl.provenance import display_path, training_record
from piezohyd_gym.agents.rl.zoo_config import ALGOS, AlgoConfig, algo_class, load_algo_config
from piezohyd_gym.envs import ENV_ID, v0_on_purpose
from piezohyd_gym.envs.piezo_env import PiezoHydraulicEnv
from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import default_results_dir, shipped_config

__all__ = [
    "TrainArgs",
    "TrainResult",
    "EnvKwargError",
    "TrainingInterrupted",
    "train",
    "parse_env_kwarg",
    "parse_steps",
    "parse_device",
    "check_device",
    "load_config",
    "check_env_kwargs",
]


def parse_env_kwarg(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--env-kwarg``: the value as a Python literal, else the plain string.

    ``ast.literal_eval`` reads numbers (``1e5``, ``2.07e5``, ``-3``), ``True`` / ``False``,
    ``None``, strings in quotes, tuples and lists (``(0, 2.07e5)``); anything else
    (``trbdf2``, ``calibrated``) is taken as the string it is.  ``ValueError`` (with the
    message the CLI prints) for text that is not ``KEY=VALUE`` with a keyword name.
    """
    if "=" not in text:
        raise ValueError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    key, value = key.strip(), value.strip()
    if not key.isidentifier():
        raise ValueError(f"--env-kwarg {text}: {key!r} is not a keyword name")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return key, value


def parse_steps(text: str) -> int:
    """A number of environment steps >= 0: ``20000``, ``2e4``, ``1.5e5`` (a whole number; ``ValueError``
    otherwise).  The flags use the readers of :mod:`piezohyd_gym._number_readers`, which add the range."""
    return nonnegative_steps(text)


#: the torch devices ``--device`` accepts (SB3's ``get_device``: ``auto`` is CUDA where there is one)
DEVICES = ("cpu", "cuda", "cuda:N", "mps", "auto")


def parse_device(text: str) -> str:
    """``--device``: one of :data:`DEVICES` (``cuda:0``, ``cuda:1``, ...); ``InputError`` otherwise."""
    device = str(text).strip().lower()
    if device in ("cpu", "cuda", "mps", "auto") or re.fullmatch(r"cuda:\d+", device):
        return device
    raise InputError(f"expected one of {', '.join(DEVICES)}, got {text!r}")


def check_device(device: str, flag: str = "--device") -> None:
    """Refuse, before any work, a device this machine lacks (``InputError`` naming ``flag``).

    SB3 would run a missing CUDA on the CPU without a word, and fail on a missing ``cuda:N``
    or ``mps`` only when it builds the model.
    """
    import torch

    device = parse_device(device)
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError(
                f"{flag} {device}: CUDA is not available on this machine (torch {torch.__version__}); "
                "use --device cpu, or auto (CUDA where there is one)"
            )
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise InputError(f"{flag} {device}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device == "mps" and not torch.backends.mps.is_available():
        raise InputError(f"{flag} mps: the Apple MPS backend is not available on this machine; use --device cpu")


def load_config(path: Path, algo: str, flag: str = "--config") -> AlgoConfig:
    """:func:`~piezohyd_gym.agents.rl.zoo_config.load_algo_config`, its refusals as ``InputError`` naming
    ``flag`` and the file: a missing or unreadable file, bad YAML (in one line, with its line; the
    messages of :func:`~piezohyd_gym._yaml_files.read_yaml`), an unknown key."""
    try:
        return load_algo_config(path, algo, flag)
    except InputError:
        raise
    except ImportError as exc:  # an sb3-contrib algorithm without sb3-contrib
        raise InputError(str(exc)) from None
    except ValueError as exc:
        raise InputError(f"{flag} {exc}" if str(exc).startswith(str(path)) else f"{flag} {path}: {exc}") from None


def seed_path(path: str | Path, seed: int) -> Path:
    """``path`` with ``{seed}`` replaced by ``seed`` (one file per seed: ``td3_dagger_res_s{seed}.safetensors``)."""
    return Path(str(path).replace("{seed}", str(int(seed))))


def residual_on_track(cfg: AlgoConfig, track: str | None, config: Path) -> AlgoConfig:
    """``cfg`` whose residual wrapper's base takes ``track``'s gains
    (:func:`~piezohyd_gym.agents.rl.residual.base_gains_from`); a config naming another track is
    an ``InputError``."""
    from piezohyd_gym.agents.rl.residual import base_gains_from
    from piezohyd_gym.agents.rl.zoo_config import vector_env_wrapper

    where = f"--config {config}: env_wrapper"
    try:
        spec = base_gains_from(cfg.env_wrapper, track, where)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if spec == cfg.env_wrapper:
        return cfg
    return dataclasses.replace(cfg, env_wrapper=spec, wrap_vector_env=vector_env_wrapper(spec, where))


@dataclass
class TrainArgs:
    """Arguments of a training run (CleanRL ``Args`` style): each field with a ``help`` is a flag of
    ``piezohyd train``, generated from the field (:mod:`piezohyd_gym.cli._dataclass_args`)."""

    algo: str = field(default="ppo", metadata={"help": "algorithm (default %(default)s)", "choices": ALGOS})
    """the algorithm: ``ppo``, ``sac`` or ``td3``"""
    seed: int = field(default=0, metadata={"help": "seed (default %(default)s)", "type": seed_int})
    """seed of the algorithm (torch, action sampling) and of the training envs (sub-env ``i`` gets ``seed + i``)"""
    config: Path | None = field(
        default=None, metadata={"help": "hyperparameter YAML (default: the shipped configs/<algo>.yml)"}
    )
    """hyperparameter file (rl-baselines3-zoo style YAML); default the shipped ``configs/<algo>.yml``"""
    total_timesteps: int | None = field(
        default=None,
        metadata={"help": "total environment steps (default: n_timesteps of the config)", "type": positive_steps},
    )
    """total environment steps (over all sub-envs); default ``n_timesteps`` of the config"""
    n_envs: int | None = field(
        default=None, metadata={"help": "sub-envs (default: n_envs of the config)", "type": positive_int}
    )
    """number of sub-envs of the native vector env; default ``n_envs`` of the config"""
    env_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata={
            "help": "keyword argument of PiezoHydraulic-v0, repeatable; VALUE as a Python literal (1e5, True, None, "
            "(0, 2e5)), else a string",
            "flag": "--env-kwarg",
            "type": parse_env_kwarg,
            "append": True,
            "metavar": "KEY=VALUE",
        },
    )
    """keyword arguments of ``PiezoHydraulic-v0``, merged over the config's ``env_kwargs``"""
    track: str | None = field(
        default=None,
        metadata={
            "help": "train on a benchmark track's env: ideal, deploy, legacy_v0 or a track file (its keywords "
            "come first, then the config's env_kwargs and --env-kwarg; default: PiezoHydraulic-v0 as configured)"
        },
    )
    """a track (:func:`~piezohyd_gym.agents.evaluation.tracks.load_track`): its env's keywords
    (``PiezoHydraulic-v1``'s registration and the track's own) under the config's ``env_kwargs``"""
    eval_freq: int = field(
        default=20_000,
        metadata={"help": "evaluate every N env steps (default %(default)s; 0 = never)", "type": nonnegative_steps},
    )
    """evaluate every this many environment steps (0: never)"""
    n_eval_episodes: int = field(
        default=16, metadata={"help": "episodes per evaluation (default %(default)s)", "type": positive_int}
    )
    """held-out episodes per evaluation (run as one batch)"""
    eval_seed: int = 1_000_000
    """base seed of the evaluation episodes (fixed: every evaluation sees the same episodes)"""
    checkpoint_freq: int = field(
        default=50_000,
        metadata={
            "help": "checkpoint every N env steps (default %(default)s; 0 = only at the end)",
            "type": nonnegative_steps,
        },
    )
    """write a resumable checkpoint every this many environment steps (0: only at the end)"""
    results: Path | None = field(
        default=None, metadata={"help": "output folder of the model and its learning curve (default ./results)"}
    )
    """output folder of the model and its curve; default ``./results`` (of the working directory)"""
    log_dir: Path | None = field(default=None, metadata={"help": "run folder (default ./runs/<algo>_s<seed>)"})
    """run folder (TensorBoard, learning curve, checkpoints); default ``./runs/<algo>_s<seed>``"""
    model_out: Path | None = field(
        default=None, metadata={"help": "final model (default <results>/models/<algo>_s<seed>.zip)"}
    )
    """where the final model goes; default ``<results>/models/<algo>_s<seed>.zip``"""
    curve_out: Path | None = field(
        default=None, metadata={"help": "learning-curve copy (default <results>/learning_curves/<algo>_s<seed>.csv)"}
    )
    """copy of the learning curve; default ``<results>/learning_curves/<algo>_s<seed>.csv``"""
    init_policy: Path | None = field(
        default=None,
        metadata={
            "help": "start the actor from this safe model file (a TD3 actor of the config's env_wrapper, e.g. a "
            "distilled student of piezohyd distill); the critic starts fresh (RL fine-tuning); {seed} in the "
            "name is the run's seed (with --seeds or tune --trial-seeds: each seed its own student)"
        },
    )
    """a ``.safetensors`` model whose actor (and observation statistics) the run starts from
    (:mod:`piezohyd_gym.agents.rl.finetune`); ``{seed}`` in it is replaced by ``seed``"""
    actor_warmup_steps: int = field(
        default=0,
        metadata={
            "help": "hold the actor fixed for the first N env steps while the critic learns (default %(default)s)",
            "type": nonnegative_steps,
        },
    )
    """environment steps for which the actor is held fixed (:class:`~piezohyd_gym.agents.rl.finetune.ActorWarmup`)"""
    anchor_alpha: float = field(
        default=0.0,
        metadata={
            "help": "with --init-policy: keep the actor near the file's, TD3+BC's loss -lambda Q + (pi - pi_0)^2 "
            "with lambda = ALPHA / mean |Q| (2.5 in TD3+BC; default %(default)s: plain TD3)",
            "type": nonnegative_float,
        },
    )
    """TD3+BC's ``alpha`` for the anchor to the file's actor (:func:`~piezohyd_gym.agents.rl.finetune.anchor_actor`); 0: none"""
    progress_bar: bool = field(default=True, metadata={"help": "no progress bar", "flag": "--no-progress-bar"})
    """show SB3's progress bar (needs tqdm and rich; silently off without them)"""
    resume: bool = field(
        default=True,
        metadata={"help": "start from scratch even if a checkpoint exists (deletes it)", "flag": "--no-resume"},
    )
    """resume from the newest checkpoint in ``log_dir``; off: start from scratch (old checkpoints and curve are deleted)"""
    device: str = field(
        default="cpu",
        metadata={"help": f"torch device: {', '.join(DEVICES)} (default %(default)s)", "type": parse_device},
    )
    """torch device"""
    torch_threads: int = field(
        default=1, metadata={"help": "torch threads (default %(default)s)", "type": positive_int}
    )
    """torch intra-op threads (small MLPs: 1 is fastest next to the simulator)"""
    verbose: int = field(
        default=0, metadata={"help": "SB3 verbosity: 0, 1 or 2 (default %(default)s)", "type": sb3_verbosity}
    )
    """SB3 verbosity (1: print the training statistics)"""

    def resolved(self) -> TrainArgs:
        """A copy with the defaults that depend on ``algo``/``seed`` filled in; ``InputError`` for a
        value out of its flag's range (``TrainArgs.total_timesteps must be ... >= 1, got 0``)."""
        algo = self.algo.lower()
        if algo not in ALGOS:
            raise InputError(f"unknown algo {self.algo!r}; expected one of {ALGOS}")
        check_values(self)
        try:
            parse_device(self.device)
        except InputError as exc:
            raise InputError(f"TrainArgs.device: {exc}") from None
        init_policy = None if self.init_policy is None else seed_path(self.init_policy, self.seed)
        if init_policy is not None:
            from piezohyd_gym.agents.rl.finetune import FINETUNE_ALGOS

            if algo not in FINETUNE_ALGOS:
                raise InputError(
                    f"--init-policy starts a {' or '.join(x.upper() for x in FINETUNE_ALGOS)} actor, not {algo.upper()}"
                )
            if not init_policy.is_file():
                raise InputError(f"--init-policy {init_policy}: no such model file")
        elif self.actor_warmup_steps or self.anchor_alpha:
            flag = "--actor-warmup-steps" if self.actor_warmup_steps else "--anchor-alpha"
            raise InputError(f"{flag} acts on a given actor: it needs --init-policy")
        tag = f"{algo}_s{self.seed}"
        results = Path(self.results) if self.results else default_results_dir()
        return dataclasses.replace(
            self,
            algo=algo,
            config=Path(self.config) if self.config else shipped_config(f"{algo}.yml"),
            init_policy=init_policy,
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


class EnvKwargError(InputError):
    """An env keyword argument (``--env-kwarg`` or the config's ``env_kwargs``) the env refuses."""


class TrainingInterrupted(KeyboardInterrupt):
    """A Ctrl-C during :func:`train`: the steps done, the run folder and the newest checkpoint's steps
    (what a rerun resumes from; ``None``: none yet, a rerun starts from scratch)."""

    def __init__(self, num_timesteps: int, log_dir: Path, checkpoint_steps: int | None):
        super().__init__(num_timesteps, log_dir, checkpoint_steps)
        self.num_timesteps, self.log_dir, self.checkpoint_steps = int(num_timesteps), Path(log_dir), checkpoint_steps


def _probe_env(env_kwargs: dict) -> None:
    """Build and reset one scalar env with ``env_kwargs``: raises what the env raises."""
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
    from stable_baselines3.common.vec_env import VecMonitor

    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter  # imports SB3

    with v0_on_purpose():
        vec = gym.make_vec(ENV_ID, num_envs=n_envs, **env_kwargs)
    if wrap_vector_env is not None:
        vec = wrap_vector_env(vec)
    venv = SB3VecEnvAdapter(vec)
    venv.seed(seed)
    return VecMonitor(venv)


def _export_safe_model(model, vecnormalize, env_wrapper, model_out: Path) -> None:
    """``<model>.safetensors`` next to the zip (what the benchmark and the evaluation load, no
    unpickling); a model the safe format cannot hold (a custom policy class or argument) gets
    none, with a warning saying so, and a stale one of an earlier model is removed."""
    import warnings

    from piezohyd_gym.agents.rl.policy_file import export_policy, policy_path
    from piezohyd_gym.errors import InputError

    safe = policy_path(model_out)
    try:
        export_policy(model, vecnormalize, env_wrapper, safe)
    except InputError as exc:
        safe.unlink(missing_ok=True)
        warnings.warn(
            f"{safe.name} not written ({exc}): {model_out.name} loads only with --trust-models (trust=True); "
            "piezohyd tune and train --seeds score such a model from its zip, which this run wrote",
            UserWarning,
            stacklevel=3,
        )


def _save_model_outputs(model, a: TrainArgs, meta: dict, curve: list[dict]) -> None:
    """The model's files, each written atomically, in an order that a kill at any point leaves
    no stale safe file: the earlier model's ``.safetensors`` (which the loaders prefer to the
    zip) is removed first and the new one written last, after the zip, the pickle and the
    ``.json``; a save cut short leaves a model without its safe file, refused as such (or
    loaded from its zip with ``--trust-models``), never the earlier model's weights."""
    from piezohyd_gym.agents.rl.callbacks import write_curve  # imports SB3
    from piezohyd_gym.agents.rl.policy_file import policy_path

    policy_path(a.model_out).unlink(missing_ok=True)
    with atomic_open(a.model_out, "wb") as f:
        model.save(f)
    vn = model.get_vec_normalize_env()
    vpath = vecnormalize_path(a.model_out)
    if vn is not None:
        with atomic_open(vpath, "wb") as f:
            pickle.dump(vn, f)
    elif vpath.exists():
        vpath.unlink()  # stale statistics of an earlier normalized model
    atomic_write_text(a.model_out.with_suffix(".json"), json.dumps(meta, indent=2, default=str) + "\n")
    _export_safe_model(model, vn, meta.get("env_wrapper"), a.model_out)
    write_curve(a.curve_out, curve)


def _init_policy_record(a: TrainArgs) -> dict | None:
    """What a run records of its ``--init-policy`` start (file, SHA-256, warm-up, anchor), or ``None``."""
    if a.init_policy is None:
        return None
    from piezohyd_gym.agents.rl.finetune import init_record

    return dict(init_record(a.init_policy), actor_warmup_steps=a.actor_warmup_steps, anchor_alpha=a.anchor_alpha)


def _check_same_start(folder: Path, recorded: dict | None, a: TrainArgs) -> None:
    """A resumed run must start as its checkpoint's did: the same ``--init-policy`` content (its
    file may have moved), warm-up and anchor, or none of them; ``InputError`` naming the difference."""
    wanted = _init_policy_record(a)
    recorded = recorded or None
    keys = ("sha256", "actor_warmup_steps", "anchor_alpha")
    if wanted is None and recorded is None:
        return
    if wanted is None or recorded is None:
        said = "without --init-policy" if wanted is None else f"with --init-policy {a.init_policy}"
        was = "from no --init-policy" if recorded is None else f"from --init-policy {recorded.get('file')!r}"
        raise InputError(
            f"{folder} is a checkpoint of a run started {was}; this one is {said}: use another --log-dir or --no-resume"
        )
    diff = [k for k in keys if recorded.get(k) != wanted[k]]
    if not diff:
        return
    shown = ", ".join(f"{k} {recorded.get(k)!r} there, {wanted[k]!r} here" for k in diff if k != "sha256")
    if "sha256" in diff:
        shown = f"{recorded.get('file')!r} with another content than --init-policy {a.init_policy}" + (
            f"; {shown}" if shown else ""
        )
    raise InputError(
        f"{folder} is a checkpoint of a run that started from {shown}: use another --log-dir or --no-resume"
    )


def train(
    args: TrainArgs,
    extra_callbacks: Sequence[Any] = (),
    on_eval: Callable | None = None,
    on_resume: Callable[[Path, int], None] | None = None,
) -> TrainResult:
    """Run (or resume) one training; see the module docstring.

    ``on_eval(row, rollout)`` is called after each periodic evaluation (see
    :class:`~piezohyd_gym.agents.rl.callbacks.EvalCheckpointCallback`); ``piezohyd tune``
    reports its trials' intermediate values through it.  ``on_resume(folder, steps)`` is
    called before the envs are built when the run resumes from the checkpoint ``folder``
    (``piezohyd train`` says so).  A Ctrl-C raises :class:`TrainingInterrupted`.
    """
    a = args.resolved()
    from stable_baselines3.common.callbacks import CallbackList, ProgressBarCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from piezohyd_gym.agents.rl.callbacks import (  # imports SB3
        EvalCheckpointCallback,
        latest_checkpoint,
        read_curve,
        write_curve,
        write_evaluations,
    )

    cfg = residual_on_track(load_config(a.config, a.algo), a.track, a.config)
    total = int(a.total_timesteps if a.total_timesteps is not None else cfg.n_timesteps)
    if total < 1:  # (--total-timesteps is >= 1 by its flag) an untrained model would replace the last one
        raise InputError(f"--config {a.config}: n_timesteps must be >= 1, got {total}")
    n_envs = int(a.n_envs if a.n_envs is not None else cfg.n_envs)
    if a.init_policy is not None:
        from piezohyd_gym.agents.rl.finetune import check_start

        check_start(cfg, a.init_policy, f"--config {a.config}")
    # training and its model selection never see a track's frozen test episodes
    check_not_test_seeds(a.seed, n_envs, f"--seed {a.seed} (the {n_envs} training envs are seeded seed + i)")
    check_not_test_seeds(a.eval_seed, a.n_eval_episodes, "the evaluation episodes (eval_seed)")
    track = load_track(a.track) if a.track is not None else None
    base_kwargs = {**(dict(track.make_kwargs) if track is not None else {}), **cfg.env_kwargs}
    check_env_kwargs(base_kwargs, a.env_kwargs, str(a.config))
    env_kwargs = {**base_kwargs, **a.env_kwargs}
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
    elif on_resume is not None:
        on_resume(found[0], int(found[1]["num_timesteps"]))

    # a resumed run reseeds its envs past the first session's streams (new episodes, still reproducible)
    env_seed = (
        a.seed if found is None else clear_of_test_blocks(a.seed + 7919 * (1 + int(found[1]["num_timesteps"])), n_envs)
    )
    env = _make_train_env(n_envs, env_kwargs, env_seed, cfg.wrap_vector_env)
    if cfg.normalize is not None:
        env = VecNormalize(env, **cfg.normalize)

    resumed_from = None
    elapsed = elapsed_cpu = 0.0
    if found is not None:
        folder, state = found
        if state.get("algo", a.algo) != a.algo:
            raise InputError(
                f"{folder} is a checkpoint of {state['algo']!r}, not {a.algo!r}: use another --log-dir or --no-resume"
            )
        _check_same_start(folder, state.get("init_policy"), a)
        resumed_from = int(state["num_timesteps"])
        elapsed = float(state.get("wall_time_s", 0.0))
        elapsed_cpu = float(state.get("cpu_time_s", 0.0))  # 0 for a checkpoint of before it was recorded
        if cfg.normalize is not None:
            vpath = folder / "vecnormalize.pkl"
            env = VecNormalize.load(str(vpath), env.venv)
            env.training = a.init_policy is None  # a fine-tuned actor's statistics stay fixed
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
        if a.init_policy is not None:
            from piezohyd_gym.agents.rl.finetune import init_actor

            init_actor(model, env, a.init_policy, a.algo, cfg.env_wrapper, f"--config {a.config}: env_wrapper")

    run_info = {
        "algo": a.algo,
        "seed": a.seed,
        "config": display_path(a.config),  # configs/<name> or relative: no machine's path
        "total_timesteps": total,
        "n_envs": n_envs,
        "env_kwargs": env_kwargs,
        "track": None if track is None else {"name": track.name, "digest": track.digest},
        "normalize": cfg.normalize,
        "env_wrapper": cfg.env_wrapper,
        "hyperparams": cfg.raw,
    }
    if a.init_policy is not None:
        from piezohyd_gym.agents.rl.finetune import ActorWarmup, anchor_actor

        if a.anchor_alpha > 0:  # on the loaded model too: the anchor is not part of its zip
            anchor_actor(model, a.init_policy, a.anchor_alpha)
        run_info["init_policy"] = _init_policy_record(a)
        extra_callbacks = [ActorWarmup(a.actor_warmup_steps), *extra_callbacks]
    cb = EvalCheckpointCallback(
        log_dir,
        eval_freq=a.eval_freq,
        n_eval_episodes=a.n_eval_episodes,
        eval_seed=a.eval_seed,
        checkpoint_freq=a.checkpoint_freq,
        env_kwargs=env_kwargs,
        run_info=run_info,
        elapsed_s=elapsed,
        elapsed_cpu_s=elapsed_cpu,
        verbose=a.verbose,
        on_eval=on_eval,
    )
    remaining = total - int(model.num_timesteps)
    progress = a.progress_bar and _progress_available()
    t0 = time.perf_counter()
    start_steps = int(model.num_timesteps)
    if remaining > 0:
        callback = CallbackList([cb, *extra_callbacks])
        # SB3's progress bar, added as ``learn(progress_bar=True)`` adds it, but held here to close it on a Ctrl-C
        bar = ProgressBarCallback() if progress else None
        try:
            model.learn(
                remaining,
                callback=callback if bar is None else CallbackList([callback, bar]),
                reset_num_timesteps=found is None,
                tb_log_name=a.algo.upper(),
                progress_bar=False,
            )
        except BaseException as exc:
            if bar is not None and hasattr(bar, "pbar"):
                bar.pbar.close()
            if not isinstance(exc, KeyboardInterrupt) or isinstance(exc, TrainingInterrupted):
                raise
            env.close()
            ckpt = latest_checkpoint(log_dir)
            raise TrainingInterrupted(
                int(model.num_timesteps), log_dir, int(ckpt[1]["num_timesteps"]) if ckpt else None
            ) from None
    wall = time.perf_counter() - t0
    done_steps = int(model.num_timesteps) - start_steps
    curve = read_curve(log_dir / "learning_curve.csv")
    meta = dict(
        run_info,
        num_timesteps=int(model.num_timesteps),
        wall_time_s=cb.wall_time() if remaining > 0 else elapsed,
        cpu_time_s=cb.cpu_time() if remaining > 0 else elapsed_cpu,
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
