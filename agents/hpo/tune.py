"""Hyperparameter search as an Optuna study (``piezohyd tune``; :func:`tune`).

::

    piezohyd tune --algo ppo --n-trials 50                     # study "ppo" in results/tuning/ppo.db
    piezohyd tune --algo ppo --n-trials 50 --jobs 2            # two local worker processes
    piezohyd tune --algo ppo --n-trials 50 --storage postgresql://user:pw@host/optuna  # on every machine
    piezohyd train --algo ppo --seeds 0-9 --jobs 2             # ten seeds, each trained once (hpo.seeds)

An Optuna study over the hyperparameters of one algorithm; the search space is a YAML
file (``configs/<algo>_search.yml``, :mod:`piezohyd_gym.agents.hpo.space`): a base config, a
per-trial budget and zoo-style distributions.  Each trial writes its config (base +
sampled values) as an rl-baselines3-zoo file and trains it with
:func:`piezohyd_gym.agents.rl.train.train` on the native vector env, in its own run folder
``runs/tune/<study>/trial_<k>``.  Its periodic evaluations (on the training-time evaluation
episodes, base seed 1 000 000, never the benchmark's 10 000+) are scored by the settled RMSE
(:mod:`piezohyd_gym.agents.hpo.metric`) and reported to the trial, so the pruner (median or
successive halving) stops bad trials early; the value of a trial is the settled RMSE of its
final evaluation (minimized), or the mean over its seeds with ``--trial-seeds K``
(:mod:`piezohyd_gym.agents.hpo.lockstep`).  Sampler: TPE (multivariate, constant liar) or
random.  Like rl-baselines3-zoo, a trial whose training raises ``ValueError`` /
``AssertionError`` (NaNs from a bad configuration) is pruned.

The workers, the storage and the claim on a trial: :mod:`piezohyd_gym.agents.hpo.workers`;
the outputs (CSV, best config, plot): :mod:`piezohyd_gym.agents.hpo.report`.

(About 500 lines: the study's spec, with the help text of every flag of ``piezohyd tune``
in its field metadata, the trial objective and the driver that opens and runs the study.)
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezohyd_gym._atomic import atomic_write_text
from piezohyd_gym._number_readers import (
    check_values,
    nonnegative_float,
    nonnegative_int,
    nonnegative_steps,
    positive_int,
    positive_steps,
    sb3_verbosity,
    seed_int,
)
from piezohyd_gym.agents.evaluation.tracks import check_not_test_seeds, load_track
from piezohyd_gym.agents.hpo.lockstep import Lockstep, Reporter, report_means
from piezohyd_gym.agents.hpo.metric import evaluate_model, settle_steps
from piezohyd_gym.agents.hpo.report import write_report
from piezohyd_gym.agents.hpo.space import (
    SearchSpace,
    config_yaml,
    enqueue_trials,
    load_search_space,
    suggest,
)
from piezohyd_gym.agents.hpo.workers import (
    check_study_attrs,
    claim,
    default_storage,
    is_retry,
    make_storage,
    mark_worker,
    root_number,
    skip,
    spawn,
    states,
    trial_of,
    work,
)
from piezohyd_gym.agents.rl import train as rl_train
from piezohyd_gym.agents.rl.train import (
    TrainArgs,
    check_env_kwargs,
    parse_env_kwarg,
)
from piezohyd_gym.agents.rl.zoo_config import ALGOS
from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import default_results_dir, shipped_config

__all__ = ["SAMPLERS", "PRUNERS", "TuneSpec", "tune", "tune_worker"]

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")


@dataclass
class TuneSpec:
    """Everything a search worker needs (picklable: the ``--jobs`` processes get a copy).

    The fields with a ``help`` are the flags of ``piezohyd tune``
    (:mod:`piezohyd_gym.cli._dataclass_args`).
    """

    algo: str = field(default="ppo", metadata={"help": "algorithm (default %(default)s)", "choices": ALGOS})
    n_trials: int = field(
        default=20,
        metadata={
            "help": "the study's target: run until it holds this many COMPLETE or PRUNED trials (all workers together)",
            "required": True,
            "type": positive_int,
        },
    )
    study_name: str | None = field(
        default=None,
        metadata={  # default: the algo
            "help": "study name (default: the algo); the same on every worker"
        },
    )
    storage: str | None = field(
        default=None,
        repr=False,  # it may hold a password
        metadata={  # default: sqlite:///<results>/tuning/<algo>.db
            "help": "Optuna storage URL (default sqlite:///<results>/tuning/<algo>.db); e.g. "
            "postgresql+psycopg2://user:pw@host:5432/optuna (pip install psycopg2-binary) to share the study "
            "across machines"
        },
    )
    search: Path | None = field(
        default=None,
        metadata={  # default: the shipped configs/<algo>_search.yml
            "help": "search-space YAML (default: the shipped configs/<algo>_search.yml)"
        },
    )
    config: Path | None = field(default=None, metadata={"help": "base config replacing the search file's base"})
    total_timesteps: int | None = field(
        default=None,
        metadata={  # per trial; default the search file's n_timesteps
            "help": "training steps per trial (default: n_timesteps of the search file)",
            "type": positive_steps,
        },
    )
    n_envs: int | None = field(
        default=None, metadata={"help": "sub-envs (default: the config's)", "type": positive_int}
    )
    env_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata={
            "help": "keyword argument of PiezoHydraulic-v0, repeatable (as for train)",
            "flag": "--env-kwarg",
            "type": parse_env_kwarg,
            "append": True,
            "metavar": "KEY=VALUE",
        },
    )
    track: str | None = field(
        default=None,
        metadata={"help": "search on a benchmark track's env (as piezohyd train --track; default: PiezoHydraulic-v0)"},
    )
    n_evaluations: int = field(
        default=5,
        metadata={"help": "evaluations (reports to the pruner) per trial (default %(default)s)", "type": positive_int},
    )
    n_eval_episodes: int = field(
        default=16,
        metadata={
            "help": "evaluation episodes (default %(default)s; seeds 1000000+, never the benchmark's)",
            "type": positive_int,
        },
    )
    eval_seed: int = 1_000_000
    checkpoint_freq: int | None = field(
        default=None,
        metadata={  # default: every evaluation
            "help": "checkpoint every N steps within a trial (default: at every evaluation)",
            "type": positive_steps,
        },
    )
    seed: int = field(
        default=0, metadata={"help": "training seed of every trial (default %(default)s)", "type": seed_int}
    )
    #: RL fine-tuning trials (``piezohyd train --init-policy``): each trial seed starts from this
    #: file, ``{seed}`` in its name replaced by the seed, with the warm-up and anchor below
    init_policy: Path | None = field(
        default=None,
        metadata={
            "help": "fine-tune: every trial starts its actor from this safe model file, as piezohyd train "
            "--init-policy; {seed} in the name is the trial seed (each seed its own student)"
        },
    )
    actor_warmup_steps: int = field(
        default=0,
        metadata={
            "help": "with --init-policy: hold the actor fixed for the first N env steps of each trial "
            "(default %(default)s)",
            "type": nonnegative_steps,
        },
    )
    anchor_alpha: float = field(
        default=0.0,
        metadata={
            "help": "with --init-policy: TD3+BC's anchor to the file's actor, as piezohyd train "
            "(default %(default)s: none)",
            "type": nonnegative_float,
        },
    )
    #: seeds trained per trial, with the same hyperparameters: ``seed``, ``seed + 1``, ...,
    #: ``seed + trial_seeds - 1``, the same in every trial; the trial's reports and value are
    #: their mean settled RMSE (1: one seed, ``seed``)
    trial_seeds: int = field(
        default=1,
        metadata={
            "help": "seeds trained per trial, --seed to --seed + K - 1, the same in every trial, in lockstep: the "
            "trial's reports (to the pruner) and its value are their mean settled RMSE (default 1; K times "
            "the training of a trial)",
            "metavar": "K",
            "type": positive_int,
        },
    )
    sampler: str = field(default="tpe", metadata={"help": "Optuna sampler (default %(default)s)", "choices": SAMPLERS})
    pruner: str = field(default="median", metadata={"help": "Optuna pruner (default %(default)s)", "choices": PRUNERS})
    n_startup_trials: int = field(
        default=5,
        metadata={
            "help": "random trials before TPE, and trials before the median pruner prunes (default %(default)s)",
            "type": nonnegative_int,
        },
    )
    jobs: int = field(
        default=1, metadata={"help": "local worker processes (default %(default)s)", "type": positive_int}
    )
    heartbeat: int = field(
        default=30,
        metadata={
            "help": "seconds between a running trial's heartbeats (default %(default)s); a trial silent for twice "
            "that is taken to be dead, marked FAIL and queued again",
            "type": positive_int,
        },
    )
    max_retry: int = field(
        default=3,
        metadata={"help": "times a dead worker's trial is queued again (default %(default)s)", "type": nonnegative_int},
    )
    results: Path | None = field(
        default=None, metadata={"help": "output folder (default ./results): <results>/tuning/"}
    )
    runs: Path | None = field(
        default=None,
        metadata={  # default: ./runs/tune/<study>
            "help": "trial run folders (default ./runs/tune/<study>)"
        },
    )
    verbose: int = field(
        default=0, metadata={"help": "SB3 verbosity: 0, 1 or 2 (default %(default)s)", "type": sb3_verbosity}
    )
    #: a bar over the study's trials on stderr (:class:`_TrialsBar`: only on a terminal, with tqdm)
    progress: bool = field(
        default=True,
        metadata={
            "help": "no progress bar over the trials (there is none when stderr is not a terminal)",
            "flag": "--no-progress",
        },
    )

    def resolved(self) -> TuneSpec:
        """A copy with the defaults filled in; ``InputError`` for a value out of its flag's range."""
        algo = self.algo.lower()
        if algo not in ALGOS:
            raise InputError(f"unknown algo {self.algo!r}; expected one of {ALGOS}")
        check_values(self)
        results = Path(self.results) if self.results else default_results_dir()
        name = self.study_name or algo
        for s in range(self.seed, self.seed + self.trial_seeds):  # each trial seed's student, checked once here
            self.train_args(algo, s).resolved()
        return dataclasses.replace(
            self,
            algo=algo,
            study_name=name,
            results=results,
            storage=self.storage or default_storage(results, "tuning", algo),
            search=Path(self.search) if self.search else shipped_config(f"{algo}_search.yml"),
            runs=Path(self.runs) if self.runs else Path("runs") / "tune" / name,
        )

    def train_args(self, algo: str, seed: int, **kwargs: Any) -> TrainArgs:
        """The :class:`TrainArgs` of one trial seed (the fine-tuning start as given, ``{seed}`` and all)."""
        return TrainArgs(
            algo=algo,
            seed=seed,
            init_policy=self.init_policy,
            actor_warmup_steps=self.actor_warmup_steps,
            anchor_alpha=self.anchor_alpha,
            **kwargs,
        )

    def init_identity(self) -> dict | None:
        """What a study records of its fine-tuning start: each trial seed's file content (SHA-256),
        the warm-up and the anchor; ``None`` without ``init_policy``."""
        if self.init_policy is None:
            return None
        from piezohyd_gym.agents.rl.finetune import init_record
        from piezohyd_gym.agents.rl.train import seed_path

        seeds = range(self.seed, self.seed + self.trial_seeds)
        return {
            "sha256": [init_record(seed_path(self.init_policy, s))["sha256"] for s in seeds],
            "actor_warmup_steps": self.actor_warmup_steps,
            "anchor_alpha": self.anchor_alpha,
        }


def _make_sampler(name: str, n_startup: int):
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if name == "tpe":
            return optuna.samplers.TPESampler(n_startup_trials=n_startup, multivariate=True, constant_liar=True)
        if name == "random":
            return optuna.samplers.RandomSampler()
    raise InputError(f"--sampler {name!r}: expected one of {', '.join(SAMPLERS)}")


def _make_pruner(name: str, n_startup: int, total: int, eval_freq: int):
    import optuna

    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup, n_warmup_steps=total // 3)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=eval_freq, reduction_factor=4)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise InputError(f"--pruner {name!r}: expected one of {', '.join(PRUNERS)}")


def _drop_checkpoints(run_dir: Path) -> None:
    """A trial's checkpoints (replay buffers): kept only while it may be resumed."""
    for d in [run_dir, *sorted(run_dir.glob("seed_*"))]:
        shutil.rmtree(d / "checkpoints", ignore_errors=True)


class _TuneObjective:
    def __init__(self, spec: TuneSpec, space: SearchSpace, total: int, eval_freq: int, settle: int):
        self.spec, self.space, self.total, self.eval_freq, self.settle = spec, space, total, eval_freq, settle

    def __call__(self, trial: Any) -> float:
        import optuna

        S = states()
        spec, space = self.spec, self.space
        params = suggest(trial, space)
        frozen = trial_of(trial.study, trial.number)
        reason = claim(trial.study, trial.number, n_target=spec.n_trials, done_states=(S.COMPLETE, S.PRUNED))
        if reason:
            skip(trial, reason)
        mark_worker(trial)
        retry = is_retry(frozen)
        run_dir = Path(spec.runs) / f"trial_{root_number(frozen):04d}"
        run_dir.mkdir(parents=True, exist_ok=True)
        trial.set_user_attr("run_dir", str(run_dir))
        cfg_path = run_dir / "config.yml"
        atomic_write_text(
            cfg_path, config_yaml(space.mapping(params, self.total), f"trial {trial.number} of study {spec.study_name}")
        )
        args = spec.train_args(
            spec.algo,
            spec.seed,
            config=cfg_path,
            total_timesteps=self.total,
            n_envs=spec.n_envs,
            env_kwargs=dict(spec.env_kwargs),
            track=spec.track,
            eval_freq=self.eval_freq,
            n_eval_episodes=spec.n_eval_episodes,
            eval_seed=spec.eval_seed,
            checkpoint_freq=spec.checkpoint_freq or self.eval_freq,
            results=spec.results,
            log_dir=run_dir,
            model_out=run_dir / f"{spec.algo}_trial_{root_number(frozen):04d}.zip",
            curve_out=run_dir / "learning_curve.csv",
            progress_bar=False,
            resume=retry,  # a first attempt never picks up a stale folder of an older study
            verbose=spec.verbose,
        )
        env_kwargs = {**_track_kwargs(spec), **space.mapping(params).get("env_kwargs", {}), **spec.env_kwargs}
        train_trial = self._train_one if spec.trial_seeds == 1 else self._train_seeds
        try:
            value = train_trial(trial, args, env_kwargs)
        except optuna.TrialPruned:
            _drop_checkpoints(run_dir)
            raise
        except InputError:  # a refusal (a ValueError too) is the user's to read, not a pruned trial
            _drop_checkpoints(run_dir)
            raise
        except (AssertionError, ValueError) as exc:  # as rl-baselines3-zoo: a configuration that gives NaNs
            trial.set_user_attr("error", f"{type(exc).__name__}: {exc}"[:500])
            _drop_checkpoints(run_dir)
            raise optuna.TrialPruned(f"training failed: {type(exc).__name__}: {exc}") from exc
        if not math.isfinite(value):
            raise optuna.TrialPruned("non-finite final settled RMSE")
        # the models, their curves and reports stay; the checkpoints (replay buffers) go
        _drop_checkpoints(run_dir)
        return float(value)

    def _reporter(self, trial: Any, run_dir: Path, resumed_from: int | None) -> Reporter:
        rep = Reporter(trial, run_dir / "reports.csv", self.total, self.eval_freq, self.settle)
        rep.replay(resumed_from)
        return rep

    def _final(self, rep: Reporter, model_path: Path, env_kwargs: dict) -> float:
        """The settled RMSE of a run's final evaluation (a run with nothing left to train: of its model)."""
        if rep.final is not None:
            return rep.final
        return evaluate_model(model_path, self.spec.n_eval_episodes, self.spec.eval_seed, env_kwargs, self.settle)

    def _train_one(self, trial: Any, args: Any, env_kwargs: dict) -> float:
        """One seed (``spec.seed``): ``train()`` reports each evaluation to the trial."""
        from piezohyd_gym.agents.rl.callbacks import latest_checkpoint  # imports SB3

        found = latest_checkpoint(args.log_dir) if args.resume else None
        resumed_from = int(found[1]["num_timesteps"]) if found else None
        trial.set_user_attr("resumed_from", resumed_from)
        rep = self._reporter(trial, args.log_dir, resumed_from)
        res = rl_train.train(args, on_eval=rep)
        trial.set_user_attr("num_timesteps", int(res.num_timesteps))
        trial.set_user_attr("steps_per_s", round(float(res.steps_per_s), 1) if math.isfinite(res.steps_per_s) else None)
        return self._final(rep, res.model_path, env_kwargs)

    def _train_seeds(self, trial: Any, args: Any, env_kwargs: dict) -> float:
        """``spec.trial_seeds`` seeds in lockstep (:class:`Lockstep`), each in ``<run>/seed_<s>/``; the
        trial gets their mean at each evaluation step and as its value."""
        from piezohyd_gym.agents.rl.callbacks import latest_checkpoint  # imports SB3

        spec = self.spec
        runs, reps, resumed = [], [], []
        for s in range(spec.seed, spec.seed + spec.trial_seeds):
            d = args.log_dir / f"seed_{s}"
            d.mkdir(parents=True, exist_ok=True)
            found = latest_checkpoint(d) if args.resume else None
            resumed.append(int(found[1]["num_timesteps"]) if found else None)
            reps.append(self._reporter(None, d, resumed[-1]))
            runs.append(
                dataclasses.replace(
                    args,
                    seed=s,
                    log_dir=d,
                    model_out=d / f"{args.model_out.stem}_s{s}.zip",
                    curve_out=d / "learning_curve.csv",
                )
            )
        trial.set_user_attr("seeds", [a.seed for a in runs])
        trial.set_user_attr("resumed_from", resumed)
        mean = self._reporter(trial, args.log_dir, None)
        report_means(mean, reps, prune=False)  # a retry's replayed values
        lock = Lockstep(list(zip(runs, reps)), start=[r.rows[-1][0] if r.rows else -1 for r in reps])
        t0 = time.perf_counter()
        results = lock.run(lambda: report_means(mean, reps, prune=True))
        wall = time.perf_counter() - t0
        trained = sum(r.num_timesteps - (f or 0) for r, f in zip(results, resumed))
        trial.set_user_attr("num_timesteps", [int(r.num_timesteps) for r in results])
        trial.set_user_attr("steps_per_s", round(trained / wall, 1) if trained > 0 and wall > 0 else None)
        values = [self._final(rep, r.model_path, env_kwargs) for rep, r in zip(reps, results)]
        trial.set_user_attr("seed_values", values)
        return statistics.fmean(values)


def _tune_setup(spec: TuneSpec):
    """Search space, per-trial budget, evaluation interval, settle steps (checked before any trial;
    ``InputError`` naming the flag, ``--search`` or ``--config``, and the file)."""
    space = load_search_space(spec.search, spec.algo, spec.config)
    total = int(spec.total_timesteps if spec.total_timesteps is not None else space.n_timesteps)
    if total < 1:
        raise InputError(f"--search {spec.search}: n_timesteps (the per-trial budget) must be >= 1 step, got {total}")
    eval_freq = max(1, total // spec.n_evaluations)
    base_env = {**_track_kwargs(spec), **(space.mapping({}).get("env_kwargs") or {})}
    check_env_kwargs(base_env, spec.env_kwargs, str(space.base))
    settle = settle_steps({**base_env, **spec.env_kwargs})
    if spec.init_policy is not None:  # each trial seed's student fits the base config: before any trial
        from piezohyd_gym.agents.rl.finetune import check_start
        from piezohyd_gym.agents.rl.train import seed_path
        from piezohyd_gym.agents.rl.zoo_config import config_from_mapping

        try:
            cfg = config_from_mapping(space.mapping({}, total), spec.algo, space.base)
        except ValueError as exc:
            raise InputError(f"--search {spec.search}: {exc}") from None
        cfg = rl_train.residual_on_track(cfg, spec.track, space.base)
        for s in range(spec.seed, spec.seed + spec.trial_seeds):
            check_start(cfg, seed_path(spec.init_policy, s), f"--search {spec.search} (base {space.base})")
    return space, total, eval_freq, settle


def _track_kwargs(spec: TuneSpec) -> dict[str, Any]:
    """The env keywords of ``spec.track`` (``{}`` without one): the trials train and are scored on them."""
    return {} if spec.track is None else dict(load_track(spec.track).make_kwargs)


def _open_tune_study(
    spec: TuneSpec, space: SearchSpace, total: int, eval_freq: int, pruner: Any = None, sampler: Any = None
):
    import optuna

    default = spec.storage == default_storage(spec.results, "tuning", spec.algo)
    storage = make_storage(spec.storage, spec.heartbeat, max_retry=spec.max_retry, make_folder=default)
    study = optuna.create_study(
        study_name=spec.study_name,
        storage=storage,
        sampler=sampler or _make_sampler(spec.sampler, spec.n_startup_trials),
        pruner=pruner or _make_pruner(spec.pruner, spec.n_startup_trials, total, eval_freq),
        direction="minimize",
        load_if_exists=True,
    )
    check_study_attrs(
        study,
        {
            "kind": "tune",
            "algo": spec.algo,
            "metric": "settled RMSE on the training-time evaluation episodes (minimize)",
            "search_space": space.identity(),
            "trial_timesteps": total,
            "n_envs": spec.n_envs,
            "env_kwargs": spec.env_kwargs,
            "track": None if spec.track is None else load_track(spec.track).digest,
            "n_eval_episodes": spec.n_eval_episodes,
            "eval_seed": spec.eval_seed,
            "n_evaluations": spec.n_evaluations,
            "seed": spec.seed,
            "trial_seeds": spec.trial_seeds,
            "init_policy": spec.init_identity(),
        },
        older={"trial_seeds": 1, "track": None, "init_policy": None},
    )
    return study, storage


def _tune_status(n_trials: int) -> Callable[[list], tuple[bool, bool]]:
    S = states()

    def status(trials: list) -> tuple[bool, bool]:
        done = sum(t.state in (S.COMPLETE, S.PRUNED) for t in trials)
        running = sum(t.state == S.RUNNING and "skipped" not in t.user_attrs for t in trials)
        waiting = sum(t.state == S.WAITING for t in trials)
        return done >= n_trials, waiting > 0 or done + running < n_trials

    return status


def tune_worker(
    spec: TuneSpec, pruner: Any = None, sampler: Any = None, progress: Callable[[list], None] | None = None
) -> None:
    """One search worker: claim trials of the study until it has ``n_trials`` finished ones.

    ``progress(trials)``: called with the study's trials before each trial (a progress bar).
    """
    spec = spec.resolved()
    space, total, eval_freq, settle = _tune_setup(spec)
    study, storage = _open_tune_study(spec, space, total, eval_freq, pruner, sampler)
    work(
        study,
        _TuneObjective(spec, space, total, eval_freq, settle),
        _tune_status(spec.n_trials),
        poll_s=min(5.0, spec.heartbeat),
        retry=storage.get_heartbeat_stale_trial_callback(),
        after_each=progress,
    )


class _TrialsBar:
    """A tqdm bar on stderr over the study's finished (COMPLETE or PRUNED) trials, toward ``n_trials``,
    with the best value so far; none when ``on`` is false, stderr is not a terminal or tqdm is missing."""

    def __init__(self, n_trials: int, name: str, on: bool):
        self.bar = None
        if not (on and sys.stderr.isatty()):
            return
        try:
            from tqdm import tqdm  # the [rl] extra has it (SB3's progress bar)
        except ImportError:
            return
        self.bar = tqdm(total=int(n_trials), desc=f"study {name}", unit="trial", file=sys.stderr, dynamic_ncols=True)

    def update(self, trials: list) -> None:
        if self.bar is None:
            return
        S = states()
        self.bar.n = sum(t.state in (S.COMPLETE, S.PRUNED) for t in trials)
        best = min((t.value for t in trials if t.state == S.COMPLETE and t.value is not None), default=None)
        if best is not None:
            self.bar.set_postfix_str(f"best {best:.4g}", refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def tune(spec: TuneSpec, pruner: Any = None, sampler: Any = None) -> dict[str, Any]:
    """Run the search (``spec.jobs`` local workers) and write its report; returns :func:`write_report`'s dict.

    ``pruner`` / ``sampler``: Optuna objects replacing ``spec.pruner`` / ``spec.sampler``
    (in-process only: with ``jobs > 1`` each process builds its own from the names).
    """
    spec = spec.resolved()
    # the trials are selected on their evaluation episodes: never a track's frozen test block
    check_not_test_seeds(spec.eval_seed, spec.n_eval_episodes, "the trials' evaluation episodes (eval_seed)")
    space, total, eval_freq, _ = _tune_setup(spec)  # errors here, once, before any process starts
    study, _ = _open_tune_study(spec, space, total, eval_freq)  # created once, before the workers race
    enqueue_trials(study, space)
    if spec.jobs > 1 and (pruner is not None or sampler is not None):
        raise ValueError("pruner / sampler objects need jobs=1 (the worker processes build theirs from the names)")
    bar = _TrialsBar(spec.n_trials, spec.study_name, spec.progress)
    try:
        if spec.jobs > 1:
            spawn(
                tune_worker,
                spec,
                spec.jobs,
                on_poll=None if bar.bar is None else lambda: bar.update(study.get_trials(deepcopy=False)),
            )
        else:
            tune_worker(spec, pruner, sampler, progress=None if bar.bar is None else bar.update)
        bar.update(study.get_trials(deepcopy=False))
    finally:
        bar.close()
    return write_report(study, space, Path(spec.results) / "tuning", spec.study_name, _train_flags(spec))


def _train_flags(spec: TuneSpec) -> str:
    """The flags of ``piezohyd train`` that train the best config as the trials ran: ``--track``,
    the fine-tuning's start (on the trial seeds, whose students exist), ``--seeds``."""
    import shlex

    flags = [] if spec.track is None else ["--track", str(spec.track)]
    seeds = "0-2"
    if spec.init_policy is not None:
        flags += ["--init-policy", str(spec.init_policy)]
        flags += ["--actor-warmup-steps", str(spec.actor_warmup_steps), "--anchor-alpha", str(spec.anchor_alpha)]
        seeds = f"{spec.seed}-{spec.seed + spec.trial_seeds - 1}"  # the seeds with a student ({seed})
    return "".join(f" {shlex.quote(f)}" for f in [*flags, "--seeds", seeds])
