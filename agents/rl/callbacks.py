"""Training callbacks: periodic evaluation (learning curve) and resumable checkpoints.

Both act at the *start of a rollout* (``_on_rollout_start``): at that point the last
collected data has been trained on (PPO) or stored in the replay buffer and trained on
(SAC/TD3), so model, optimizer, replay buffer and ``num_timesteps`` are consistent and a
run resumed from the checkpoint redoes no finished work.  Both act once more at the end
of training.

Evaluation runs :func:`piezohyd_gym.agents.evaluation.rollout.rollout` on ``n_eval_episodes`` fixed held-out
episodes (seed ``eval_seed``, stratified ambient pressures; the same at every
evaluation and disjoint from the benchmark's), deterministic actions, observations
normalized with the training VecNormalize statistics when there are any.  It appends a
row to ``learning_curve.csv`` (``timesteps, mean_reward, std_reward, rmse, mean_length,
violations, wall_time_s``), rewrites ``evaluations.npz`` (SB3 ``EvalCallback`` layout:
``timesteps``, ``results``, ``ep_lengths``, plus ``rmse``) and logs ``eval/*`` to
TensorBoard.

Checkpoints live in ``<log_dir>/checkpoints/step_<n>/`` (``model.zip``, off-policy
``replay_buffer.pkl``, ``vecnormalize.pkl``, ``state.json``); ``checkpoints/latest.json``
is replaced atomically once a checkpoint folder is complete, then older folders are
deleted.  :func:`latest_checkpoint` reads it.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from piezohyd_gym._atomic import atomic_open, atomic_write_text
from piezohyd_gym.agents.evaluation.rollout import make_eval_env, rollout
from piezohyd_gym.agents.rl.models import NormalizedPolicy

__all__ = [
    "CURVE_COLUMNS",
    "EvalCheckpointCallback",
    "latest_checkpoint",
    "read_curve",
    "write_curve",
    "write_evaluations",
]

CURVE_COLUMNS = ("timesteps", "mean_reward", "std_reward", "rmse", "mean_length", "violations", "wall_time_s")


def read_curve(path: Path) -> list[dict[str, float]]:
    """Rows of a ``learning_curve.csv`` (empty if missing)."""
    if not Path(path).exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_curve(path: Path, rows: list[dict[str, float]]) -> None:
    """Write ``rows`` as ``learning_curve.csv`` atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CURVE_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (int(r[k]) if k in ("timesteps", "violations") else f"{r[k]:.6g}") for k in CURVE_COLUMNS})
    atomic_write_text(path, buf.getvalue())


def write_evaluations(log_dir: Path, rows: list[dict[str, float]]) -> None:
    """``<log_dir>/evaluations.npz`` (SB3 ``EvalCallback`` layout, plus ``rmse``) from the curve rows."""
    with atomic_open(Path(log_dir) / "evaluations.npz", "wb") as f:
        np.savez(
            f,
            timesteps=np.array([r["timesteps"] for r in rows], np.int64),
            results=np.array([[r["mean_reward"]] for r in rows]).reshape(len(rows), 1),
            ep_lengths=np.array([[r["mean_length"]] for r in rows]).reshape(len(rows), 1),
            rmse=np.array([r["rmse"] for r in rows]),
        )


def latest_checkpoint(log_dir: Path) -> tuple[Path, dict[str, Any]] | None:
    """``(folder, state)`` of the newest complete checkpoint in ``log_dir``, or ``None``."""
    ptr = Path(log_dir) / "checkpoints" / "latest.json"
    if not ptr.exists():
        return None
    info = json.loads(ptr.read_text(encoding="utf-8"))
    folder = ptr.parent / info["folder"]
    if not (folder / "model.zip").exists():
        return None
    state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
    return folder, state


class EvalCheckpointCallback(BaseCallback):
    """Periodic evaluation and checkpointing (see the module docstring).

    ``eval_freq`` / ``checkpoint_freq`` are in environment steps (summed over the
    sub-envs, like ``num_timesteps``): act at the first rollout start past each multiple
    (so runs of different seeds evaluate at the same steps); 0 disables.  ``elapsed_s`` is the training wall
    time of earlier (resumed) sessions, so ``wall_time_s`` counts the whole run (``elapsed_cpu_s`` the same for
    :meth:`cpu_time`, the process's CPU time, which a checkpoint records as ``cpu_time_s``).
    ``on_eval(row, rollout)``, if given, is called after each evaluation with its curve row
    and its :class:`~piezohyd_gym.agents.evaluation.rollout.Rollout` (the hyperparameter search reports
    the settled RMSE from it; an exception it raises, e.g. ``optuna.TrialPruned``, ends the
    training there).  The time spent in ``on_eval`` is not counted in ``wall_time_s``.
    """

    def __init__(
        self,
        log_dir: Path,
        *,
        eval_freq: int,
        n_eval_episodes: int,
        eval_seed: int,
        checkpoint_freq: int,
        env_kwargs: dict | None = None,
        run_info: dict | None = None,
        elapsed_s: float = 0.0,
        elapsed_cpu_s: float = 0.0,
        verbose: int = 0,
        on_eval: Callable[[dict[str, float], Any], None] | None = None,
    ):
        super().__init__(verbose)
        self.log_dir = Path(log_dir)
        self.eval_freq = int(eval_freq)
        self.n_eval_episodes = int(n_eval_episodes)
        self.eval_seed = int(eval_seed)
        self.checkpoint_freq = int(checkpoint_freq)
        self.env_kwargs = dict(env_kwargs or {})
        self.run_info = dict(run_info or {})
        self.elapsed_s = float(elapsed_s)
        self.elapsed_cpu_s = float(elapsed_cpu_s)
        self.on_eval = on_eval
        self.curve_path = self.log_dir / "learning_curve.csv"
        self.rows = read_curve(self.curve_path)
        self._eval_env = None
        self._t_start = time.perf_counter()
        self._cpu_start = time.process_time()
        self._last_eval = self.rows[-1]["timesteps"] if self.rows else None
        self._last_ckpt: int | None = None

    # ------------------------------------------------------------------ helpers
    def wall_time(self) -> float:
        return self.elapsed_s + (time.perf_counter() - self._t_start)

    def cpu_time(self) -> float:
        """The run's CPU time (this process, all its threads; earlier sessions' from ``elapsed_cpu_s``).
        Under ``piezohyd tune --trial-seeds K`` a trial's seeds train as threads of one process:
        each seed's figure then counts all of them (about K times its own)."""
        return self.elapsed_cpu_s + (time.process_time() - self._cpu_start)

    def _vecnormalize(self):
        return self.model.get_vec_normalize_env()

    def evaluate(self) -> dict[str, float]:
        if self._eval_env is None:
            self._eval_env = make_eval_env(self.n_eval_episodes, self.env_kwargs)
        policy = NormalizedPolicy(self.model, self._vecnormalize(), env_wrapper=self.run_info.get("env_wrapper"))
        ro = rollout(policy, self.n_eval_episodes, self.eval_seed, env=self._eval_env)
        ret = ro.returns
        row = {
            "timesteps": float(self.num_timesteps),
            "mean_reward": float(ret.mean()),
            "std_reward": float(ret.std()),
            "rmse": ro.rmse(),
            "mean_length": float(ro.length.mean()),
            "violations": float(ro.terminated.sum()),
            "wall_time_s": self.wall_time(),
        }
        self.rows.append(row)
        write_curve(self.curve_path, self.rows)
        write_evaluations(self.log_dir, self.rows)
        for k in ("mean_reward", "rmse", "mean_length", "violations"):
            self.logger.record(f"eval/{k}", row[k])
        self._last_eval = self.num_timesteps
        if self.verbose:
            print(
                f"eval @ {self.num_timesteps}: return {row['mean_reward']:.2f} +- {row['std_reward']:.2f}, "
                f"rmse {row['rmse']:.4f}, violations {int(row['violations'])}"
            )
        if self.on_eval is not None:
            self._call_hook(row, ro)
        return row

    def _call_hook(self, row: dict[str, float], ro: Any) -> None:
        """``on_eval``, its time left out of ``wall_time_s``: a seed of a multi-seed trial waits in
        it for the other seeds (:class:`~piezohyd_gym.agents.hpo.lockstep.Lockstep`), and that wait is not this run's training time."""
        t0 = time.perf_counter()
        try:
            self.on_eval(row, ro)
        finally:
            self._t_start += time.perf_counter() - t0

    def checkpoint(self) -> Path:
        n = int(self.num_timesteps)
        root = self.log_dir / "checkpoints"
        folder = root / f"step_{n:010d}"
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        with open(folder / "model.zip", "wb") as f:
            self.model.save(f)
        if hasattr(self.model, "replay_buffer") and self.model.replay_buffer is not None:
            with open(folder / "replay_buffer.pkl", "wb") as f:
                self.model.save_replay_buffer(f)
        vn = self._vecnormalize()
        if vn is not None:
            vn.save(str(folder / "vecnormalize.pkl"))
        state = dict(
            self.run_info, num_timesteps=n, wall_time_s=self.wall_time(), cpu_time_s=self.cpu_time(), time=time.time()
        )
        (folder / "state.json").write_text(json.dumps(state, indent=2, default=str), encoding="utf-8")
        atomic_write_text(root / "latest.json", json.dumps({"folder": folder.name, "num_timesteps": n}))
        for old in root.glob("step_*"):
            if old != folder and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
        self._last_ckpt = n
        if self.verbose:
            print(f"checkpoint @ {n}: {folder}")
        return folder

    # ---------------------------------------------------------------- callbacks
    def _on_training_start(self) -> None:
        self._t_start = time.perf_counter()
        self._cpu_start = time.process_time()
        found = latest_checkpoint(self.log_dir)
        if found is not None:
            self._last_ckpt = int(found[1]["num_timesteps"])

    def _due(self, last: float | None, freq: int) -> bool:
        """Whether ``num_timesteps`` passed a multiple of ``freq`` since ``last``."""
        if freq <= 0:
            return False
        if last is None:
            return True
        return self.num_timesteps // freq > int(last) // freq

    def _on_rollout_start(self) -> None:
        if self.n_eval_episodes and self._due(self._last_eval, self.eval_freq):
            self.evaluate()
        if self.num_timesteps > 0 and self._due(self._last_ckpt or 0, self.checkpoint_freq):
            self.checkpoint()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.n_eval_episodes and self.eval_freq > 0 and self._last_eval != self.num_timesteps:
            self.evaluate()
        if self._last_ckpt != self.num_timesteps:
            self.checkpoint()
        if self._eval_env is not None:
            self._eval_env.close()
            self._eval_env = None
