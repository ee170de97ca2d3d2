"""Teacher-student distillation of the oracle into a sensor-only policy: DAgger.

The **teacher** is :class:`~piezohyd_gym.agents.controllers.oracle.OracleMPC`: it reads the
true plant state, the ambient pressure and the whole target sequence.  The **student** is a
policy of the observation alone -- the track's sensors, with their noise and delay -- through
observation wrappers that give it memory (:class:`~piezohyd_gym.wrappers.ObservationHistory`,
:class:`~piezohyd_gym.wrappers.TrackingErrorFilter`).  DAgger (Ross, Gordon & Bagnell 2011,
"A reduction of imitation learning and structured prediction to no-regret online learning")
in rounds ``r = 0 .. R - 1``:

1. roll out ``episodes`` training episodes (one batch) with the mixture that takes the
   oracle's action with probability ``beta^r`` per env and step and the student's otherwise
   (round 0: the oracle alone, i.e. behaviour cloning's data);
2. label every visited state with the oracle's action there (the oracle plans alongside the
   rollout from each true state, warm-started from its previous plan, whoever acted);
3. aggregate the labelled observations of all rounds and refit the student (mean squared
   error of its action, Adam, warm-started from the previous round's weights).

The student commands **absolute voltages** (:class:`~piezohyd_gym.wrappers.AbsoluteVoltage`;
``--increments``: the env's increments), labelled with the voltage the oracle's increment
applies: an imitated increment's error integrates into the voltage, an imitated voltage's
does not (a judgement; the one comparison made is in docs/design/learned-controllers.md).

The student is the actor of an SB3 TD3 ``MlpPolicy`` (deterministic, ``tanh`` output in the
action box), so it is written in the project's safe model format
(:mod:`~piezohyd_gym.agents.rl.policy_file`), scored by ``piezohyd benchmark --models`` and
``piezohyd evaluate`` like any trained model, and can be fine-tuned with TD3.  The
observation statistics of round 0's data are its normalization (held fixed afterwards).

**Seeds.**  Round ``r`` of seed ``s`` runs episodes ``SEED_BLOCK + 10000 s + 1000 r + i``;
after each round the student alone is scored on ``validation`` episodes from
``SEED_BLOCK + 10000 s + 9000`` (training-side, never a test block), and the round with the
lowest settled RMSE there is the model kept.

**Resumable.**  Each round's labelled data (``round_<r>.npz``, arrays only) and the student
after it (``student_<r>.safetensors``) are written to the run folder as the round ends; the
same command again loads the finished rounds and goes on, and with a larger ``--rounds`` it
adds rounds to a finished run.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_write_text
from piezohyd_gym._number_readers import Number, check_values, nonnegative_int, open_fraction, positive_int, seed_int
from piezohyd_gym.envs.config import observation_names
from piezohyd_gym.envs.functional import action_to_voltage
from piezohyd_gym.errors import InputError

__all__ = ["DaggerArgs", "DaggerResult", "SEED_BLOCK", "round_seed", "validation_seed", "run_dagger", "student_wrapper"]

#: first episode seed of the DAgger rounds and validations (10000 per training seed)
SEED_BLOCK = 2_000_000
#: the most seeds, rounds and episodes per round the seed layout holds
MAX_SEEDS, MAX_ROUNDS, MAX_EPISODES = 100, 9, 1000


def round_seed(seed: int, rnd: int) -> int:
    """The first episode seed of round ``rnd`` of training seed ``seed``."""
    return SEED_BLOCK + 10_000 * int(seed) + 1_000 * int(rnd)


def validation_seed(seed: int) -> int:
    """The first episode seed of the validation episodes of training seed ``seed``."""
    return SEED_BLOCK + 10_000 * int(seed) + 9_000


RESIDUAL = "piezohyd_gym.agents.rl.residual.ResidualOnClassical"


def student_wrapper(
    history: int, error_filter: bool, absolute: bool = True, residual_bound: float = 0.0, track: str = "deploy"
) -> list:
    """The ``env_wrapper`` value of a student: its action mode and its memory (empty: none)."""
    if residual_bound > 0:  # a correction of the inverse FF + DOB's increment; it reads the env's own observation
        out: list = [{RESIDUAL: {"track": track, "bound": float(residual_bound)}}]
    else:
        out = ["piezohyd_gym.wrappers.AbsoluteVoltage"] if absolute else []
    if history > 1:
        out.append({"piezohyd_gym.wrappers.ObservationHistory": {"length": int(history)}})
    if error_filter:
        out.append("piezohyd_gym.wrappers.TrackingErrorFilter")
    return out


@dataclass(frozen=True)
class DaggerArgs:
    """Arguments of a distillation run; each field with a ``help`` is a flag of ``piezohyd distill``."""

    track: str = field(default="deploy", metadata={"help": "track to distil on: ideal, deploy (default %(default)s)"})
    seed: int = field(default=0, metadata={"help": "training seed (default %(default)s)", "type": seed_int})
    rounds: int = field(
        default=4,
        metadata={"help": "DAgger rounds, the first the oracle's alone (default %(default)s)", "type": positive_int},
    )
    episodes: int = field(
        default=64, metadata={"help": "episodes per round, one batch (default %(default)s)", "type": positive_int}
    )
    steps: int = field(
        default=500, metadata={"help": "steps per training episode (default %(default)s)", "type": positive_int}
    )
    beta: float = field(
        default=0.5,
        metadata={"help": "the oracle acts with probability beta^round (default %(default)s)", "type": open_fraction},
    )
    history: int = field(
        default=4,
        metadata={
            "help": "sensor samples the student sees, 1 = only the present (default %(default)s)",
            "type": positive_int,
        },
    )
    no_error_filter: bool = field(
        default=False, metadata={"help": "no TrackingErrorFilter in the student's observation"}
    )
    increments: bool = field(
        default=False,
        metadata={"help": "the student commands voltage increments, as the env (default: absolute voltages)"},
    )
    residual_bound: float = field(
        default=0.0,
        metadata={
            "help": "> 0: the student corrects the inverse FF + DOB's increment by at most this (env action "
            "units, ResidualOnClassical); default %(default)s: no base controller",
            "type": Number(float, 0, 2),
        },
    )
    net_arch: tuple[int, ...] = (256, 256)
    """hidden layers of the student (TD3's actor)"""
    epochs: int = field(
        default=30, metadata={"help": "passes over the aggregate per round (default %(default)s)", "type": positive_int}
    )
    batch_size: int = 512
    learning_rate: float = 1e-3
    validation: int = field(
        default=32, metadata={"help": "validation episodes per round (default %(default)s)", "type": nonnegative_int}
    )
    name: str | None = field(default=None, metadata={"help": "model name (default td3_dagger_s<seed>)"})
    models: Path = field(
        default=Path("results/models"), metadata={"help": "models folder; the model goes to <models>/<track>/"}
    )
    run_dir: Path | None = field(default=None, metadata={"help": "run folder (default runs/dagger/<track>/<name>)"})
    torch_threads: int = field(
        default=1, metadata={"help": "torch threads (default %(default)s)", "type": positive_int}
    )

    def __post_init__(self):
        check_values(self)
        if self.seed >= MAX_SEEDS:
            raise InputError(f"--seed: at most {MAX_SEEDS - 1} (the seed layout's block), got {self.seed}")
        if self.rounds > MAX_ROUNDS:
            raise InputError(f"--rounds: at most {MAX_ROUNDS}, got {self.rounds}")
        if self.episodes > MAX_EPISODES or self.validation > MAX_EPISODES:
            raise InputError(f"--episodes and --validation: at most {MAX_EPISODES} each")

    @property
    def mode(self) -> str:
        """How the student acts: ``residual``, ``increments`` or ``absolute``."""
        return "residual" if self.residual_bound > 0 else "increments" if self.increments else "absolute"

    @property
    def model_name(self) -> str:
        return self.name or f"td3_dagger_s{self.seed}"

    @property
    def model_path(self) -> Path:
        return Path(self.models) / self.track / f"{self.model_name}.safetensors"

    @property
    def folder(self) -> Path:
        return (
            Path(self.run_dir) if self.run_dir is not None else Path("runs") / "dagger" / self.track / self.model_name
        )


@dataclass
class DaggerResult:
    model_path: Path
    rounds: list[dict[str, Any]]
    best_round: int
    meta: dict[str, Any]


# ------------------------------------------------------------------------------ student
class _Student:
    """The student: TD3's actor with the fixed observation statistics; ``act`` on wrapped observations."""

    def __init__(self, obs_space, act_space, a: DaggerArgs, normalizer):
        import gymnasium as gym
        from stable_baselines3 import TD3

        class _Spaces(gym.Env):  # only the spaces: TD3 builds its policy from them
            observation_space, action_space = obs_space, act_space

            def reset(self, *, seed=None, options=None):  # pragma: no cover - never stepped
                raise RuntimeError("a space holder")

            def step(self, action):  # pragma: no cover
                raise RuntimeError("a space holder")

        self.model = TD3(
            "MlpPolicy",
            _Spaces(),
            buffer_size=1,
            learning_starts=0,
            policy_kwargs={"net_arch": list(a.net_arch)},
            seed=a.seed,
            device="cpu",
        )
        self.normalizer = normalizer
        self.actor = self.model.policy.actor

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            x = torch.as_tensor(self.normalizer.normalize_obs(np.asarray(obs)))
            return self.actor(x).numpy().astype(np.float32)

    def fit(self, x: np.ndarray, y: np.ndarray, a: DaggerArgs, rng: np.random.Generator) -> float:
        """Refit on the aggregate ``(x, y)`` for ``a.epochs`` passes; the last pass's mean loss."""
        import torch

        xs = torch.as_tensor(self.normalizer.normalize_obs(x))
        ys = torch.as_tensor(y, dtype=torch.float32)
        opt = torch.optim.Adam(self.actor.parameters(), lr=a.learning_rate)
        n = len(xs)
        self.actor.train()
        loss_sum = 0.0
        for _ in range(a.epochs):
            order = torch.as_tensor(rng.permutation(n))
            loss_sum = 0.0
            for k in range(0, n, a.batch_size):
                idx = order[k : k + a.batch_size]
                loss = torch.nn.functional.mse_loss(self.actor(xs[idx]), ys[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                loss_sum += loss.item() * len(idx)
        self.actor.eval()
        self.model.policy.actor_target.load_state_dict(self.actor.state_dict())
        return loss_sum / n

    def save(self, path: Path, env_wrapper: list) -> None:
        from piezohyd_gym.agents.rl.policy_file import export_policy

        path.parent.mkdir(parents=True, exist_ok=True)
        export_policy(self.model, self.normalizer, env_wrapper, path)

    def load(self, path: Path) -> None:
        from piezohyd_gym.agents.rl.policy_file import load_policy

        loaded = load_policy(path)
        self.model.policy.load_state_dict(loaded.policy.state_dict())
        self.actor = self.model.policy.actor
        self.actor.eval()


class _Mixture:
    """The rollout controller of a round: the oracle labels every state; the oracle (probability
    ``p_oracle``) or the student acts.  Records the wrapped observations and the labels."""

    def __init__(self, student, p_oracle: float, rng: np.random.Generator, wrap, mode: str, bound: float, n_obs: int):
        self.student, self.p_oracle, self.rng, self._wrap = student, p_oracle, rng, wrap
        self.mode, self.bound, self.i_base = mode, bound, n_obs  # the base action follows the env's entries
        self.obs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.live: list[np.ndarray] = []
        self.oracle = None
        self._done = None

    def wrap_vector_env(self, env):
        from piezohyd_gym.agents.controllers.oracle import OracleMPC

        self.oracle = OracleMPC(env)  # reads the true state under any observation wrapper
        self._done = np.zeros(env.num_envs, bool)
        return self._wrap(env) if self._wrap is not None else env

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        label, plans = self.oracle.predict(obs, state=state, episode_start=episode_start)
        if self.mode == "absolute":  # the voltage the oracle's increment applies, as an AbsoluteVoltage command
            cfg = self.oracle.config
            v = action_to_voltage(cfg, self.oracle.batch.core.voltage_v, np.asarray(label, float)[:, 0])[0]
            span = cfg.max_voltage_v - cfg.min_voltage_v
            label = (2.0 * (v - cfg.min_voltage_v) / span - 1.0).astype(np.float32)[:, None]
        elif self.mode == "residual":  # the correction of the base's increment that gives the oracle's
            base = obs[:, self.i_base : self.i_base + 1].astype(np.float64)
            label = np.clip((np.asarray(label, np.float64) - base) / self.bound, -1.0, 1.0).astype(np.float32)
        start = np.asarray(episode_start, bool) if episode_start is not None else np.zeros(len(obs), bool)
        if self.obs:  # after the first step a restarted row is an autoreset: its episode is over
            self._done |= start
        self.obs.append(obs.copy())
        self.labels.append(np.asarray(label, np.float32).copy())
        self.live.append(~self._done)
        if self.student is None or self.p_oracle >= 1.0:
            return label, plans
        own = self.student.act(obs)
        take = self.rng.random(len(obs)) < self.p_oracle
        return np.where(take[:, None], label, own), plans

    def data(self) -> tuple[np.ndarray, np.ndarray]:
        live = np.stack(self.live)  # (T, n)
        x = np.stack(self.obs)[live]
        y = np.stack(self.labels)[live]
        return x, y


class _StudentController:
    """The student alone, as a rollout controller (its wrappers applied to the env)."""

    def __init__(self, student: _Student, wrap):
        self.student, self._wrap = student, wrap

    def wrap_vector_env(self, env):
        return self._wrap(env) if self._wrap is not None else env

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.student.act(observation), None


def _settled(ro) -> float:
    from piezohyd_gym.agents.evaluation.metrics import SETTLE_STEPS
    from piezohyd_gym.agents.evaluation.stats import window_rmse

    return float(window_rmse(ro.error, ro.active, SETTLE_STEPS)[1])


def _normalizer(x: np.ndarray):
    from piezohyd_gym.agents.rl.policy_file import ObservationNormalizer

    x = x.astype(np.float64)
    return ObservationNormalizer(x.mean(axis=0), x.var(axis=0), float(len(x)), clip_obs=10.0, epsilon=1e-8)


def _spec(a: DaggerArgs) -> dict[str, Any]:
    """The arguments that define a run, as its ``args.json`` holds them (JSON values; not the thread count)."""
    spec = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(a).items() if k != "torch_threads"}
    return json.loads(json.dumps(spec))


def _check_seeds(a: DaggerArgs) -> None:
    from piezohyd_gym.agents.evaluation.tracks import check_not_test_seeds

    for r in range(a.rounds):
        check_not_test_seeds(round_seed(a.seed, r), a.episodes, f"DAgger round {r}")
    if a.validation:
        check_not_test_seeds(validation_seed(a.seed), a.validation, "DAgger validation")


# ------------------------------------------------------------------------------ the run
def run_dagger(a: DaggerArgs, log=print) -> DaggerResult:
    """Distil the oracle into a student on ``a.track`` (see the module docstring); resumable."""
    import torch

    from piezohyd_gym.agents.evaluation.rollout import rollout
    from piezohyd_gym.agents.evaluation.tracks import load_track
    from piezohyd_gym.agents.rl.provenance import training_record
    from piezohyd_gym.agents.rl.zoo_config import vector_env_wrapper

    track = load_track(a.track)
    if track.env_id != "PiezoHydraulic-v1":
        raise InputError(f"--track {a.track}: the oracle's distillation is built for PiezoHydraulic-v1 tracks")
    _check_seeds(a)
    torch.set_num_threads(a.torch_threads)
    folder = a.folder
    folder.mkdir(parents=True, exist_ok=True)
    spec_file = folder / "args.json"
    spec = _spec(a)
    if spec_file.exists():  # the same run: every argument equal but the number of rounds (more extend it)
        old = json.loads(spec_file.read_text(encoding="utf-8"))
        defaults = _spec(DaggerArgs())
        old = {**{k: defaults[k] for k in spec if k not in old}, **old}  # a field added since: its default then
        if {**old, "rounds": a.rounds} != spec:
            raise InputError(f"{folder}: holds a run with other arguments ({spec_file}); name another --run-dir")
    atomic_write_text(spec_file, json.dumps(spec, indent=2) + "\n")
    from piezohyd_gym.agents.rl.residual import track_reference  # a track file: its absolute path

    env_wrapper = student_wrapper(
        a.history, not a.no_error_filter, not a.increments, a.residual_bound, track_reference(a.track)
    )
    wrap = vector_env_wrapper(env_wrapper) if env_wrapper else None
    rng = np.random.default_rng([a.seed, 26])
    torch.manual_seed(a.seed)

    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    rounds: list[dict[str, Any]] = []
    student: _Student | None = None
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    for r in range(a.rounds):
        data_file, student_file = folder / f"round_{r}.npz", folder / f"student_{r}.safetensors"
        info_file = folder / f"round_{r}.json"
        if data_file.exists() and student_file.exists() and info_file.exists():
            with np.load(data_file, allow_pickle=False) as z:
                xs.append(z["x"])
                ys.append(z["y"])
            info = json.loads(info_file.read_text(encoding="utf-8"))
            if student is None:
                student = _make_student(track, a, wrap, xs[0])
            student.load(student_file)
            rounds.append(info)
            rng = np.random.default_rng([a.seed, 26, r + 1])
            log(f"  round {r}: loaded ({len(xs[-1])} labels, validation {info.get('validation_rmse')})")
            continue
        p_oracle = float(a.beta**r) if r > 0 else 1.0
        env = track.make_vec(a.episodes, max_episode_steps=a.steps)
        mix = _Mixture(student, p_oracle, rng, wrap, a.mode, a.residual_bound, len(observation_names(track.config())))
        t0, c0 = time.perf_counter(), time.process_time()
        ro = rollout(mix, a.episodes, round_seed(a.seed, r), env=env)
        label_s, label_cpu = time.perf_counter() - t0, time.process_time() - c0
        env.close()
        x, y = mix.data()
        xs.append(x.astype(np.float32))
        ys.append(y.astype(np.float32))
        if student is None:
            student = _make_student(track, a, wrap, xs[0])
        t1 = time.perf_counter()
        loss = student.fit(np.concatenate(xs), np.concatenate(ys), a, rng)
        fit_s = time.perf_counter() - t1
        val = float("nan")
        if a.validation:
            venv = track.make_vec(a.validation)
            val = _settled(rollout(_StudentController(student, wrap), a.validation, validation_seed(a.seed), env=venv))
            venv.close()
        info = {
            "round": r,
            "p_oracle": p_oracle,
            "labels": int(len(x)),
            "aggregate": int(sum(len(v) for v in xs)),
            "rollout_rmse_settled": _settled(ro),
            "label_wall_s": label_s,
            "label_cpu_s": label_cpu,
            "oracle_ms_per_label": 1e3 * mix.oracle.plan_s / max(1, len(x)),
            "fit_wall_s": fit_s,
            "fit_loss": loss,
            "validation_rmse": val,
        }
        np.savez_compressed(data_file, x=xs[-1], y=ys[-1])
        student.save(student_file, env_wrapper)
        atomic_write_text(info_file, json.dumps(info, indent=2) + "\n")
        rounds.append(info)
        log(
            f"  round {r}: oracle p={p_oracle:.3g}, {len(x)} labels in {label_s:.0f} s "
            f"({info['oracle_ms_per_label']:.2f} ms each), rollout settled RMSE {info['rollout_rmse_settled']:.4f}; "
            f"fit {fit_s:.0f} s, loss {loss:.3g}; validation settled RMSE {val:.4f}"
        )
    vals = [rd["validation_rmse"] for rd in rounds]
    best = int(np.nanargmin(vals)) if a.validation and np.isfinite(vals).any() else len(rounds) - 1
    student.load(folder / f"student_{best}.safetensors")
    out = a.model_path
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)  # the loaders prefer the safe file: no earlier model's beside the new .json
    env_kwargs = dict(track.make_kwargs)
    meta = {
        "algo": "td3",
        "approach": "dagger",
        "seed": a.seed,
        "track": {"name": track.name, "digest": track.digest},
        "env_kwargs": env_kwargs,
        "env_wrapper": env_wrapper,
        "dagger": spec,
        "rounds": rounds,
        "best_round": best,
        "selection": f"lowest validation settled RMSE (episodes {validation_seed(a.seed)}+, training side)",
        "labels": int(sum(rd["labels"] for rd in rounds)),
        "oracle_label_wall_s": float(sum(rd["label_wall_s"] for rd in rounds)),
        "wall_time_s": float(sum(rd["label_wall_s"] + rd["fit_wall_s"] for rd in rounds)),
        "session_wall_s": time.perf_counter() - t_start,
        "session_cpu_s": time.process_time() - cpu_start,
        "final_eval": {"rmse_settled": vals[best]} if a.validation else None,
        **training_record(env_kwargs),
    }
    atomic_write_text(out.with_suffix(".json"), json.dumps(meta, indent=2, default=str) + "\n")
    student.save(out, env_wrapper)
    return DaggerResult(out, rounds, best, meta)


def _make_student(track, a: DaggerArgs, wrap, x0: np.ndarray) -> _Student:
    env = track.make_vec(1)
    wenv = wrap(env) if wrap is not None else env
    obs_space, act_space = wenv.single_observation_space, wenv.single_action_space
    env.close()
    return _Student(obs_space, act_space, a, _normalizer(x0))
