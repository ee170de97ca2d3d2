"""Residual RL: the learned policy corrects a classical controller by a bounded amount.

:class:`ResidualOnClassical` (scalar env) and :class:`ResidualOnClassicalVector` (the native
vector env) make the agent's action ``a`` in [-1, 1] a correction of a classical controller's
action (default the inverse feedforward + disturbance observer, with a track's gains)::

    env action = clip(base(observation) + bound * a, -1, 1)

so a policy that outputs 0 is the classical controller, bit for bit, and no policy moves the
command further than ``bound`` (in env action units, ``bound x max_voltage_step_v`` volts per
step) from the classical one.  The base controller reads the observation, as every controller
does; its memory (the hysteron copy, the observer, the integrator) restarts with each episode,
an autoreset row included.  With ``observe_base`` (default) the agent's observation is the
env's plus one entry, the base action, so it knows what it is correcting.  ``info`` reports
``base_action`` and ``residual_clipped`` (rows whose sum left [-1, 1] and was clipped).

As an ``env_wrapper`` of ``piezohyd train`` (and in a model's record: the benchmark and
``piezohyd evaluate`` apply it; its arguments are plain values, nothing is imported from the
model file)::

    env_wrapper:
      - piezohyd_gym.agents.rl.residual.ResidualOnClassical: {track: deploy, bound: 0.25}

It must be the first wrapper (the base controller reads the env's own observation).  A config
may leave ``track`` out: ``piezohyd train --track T`` fills in ``T`` (:func:`base_gains_from`),
so one config serves both tracks, and a config naming another track than ``--track`` is refused.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

__all__ = ["ResidualOnClassical", "ResidualOnClassicalVector", "BASES", "base_gains_from", "track_reference"]

#: the classical controllers a residual policy can correct (rows of the benchmark)
BASES = ("feedforward_pi", "inverse_ff_pi", "inverse_ff_dob")


def _base_controller(env: Any, base: str, track: str, where: str):
    """The classical controller ``base`` for ``env``'s config, with ``track``'s gains."""
    from piezohyd_gym.agents.benchmark.run import classical_controllers
    from piezohyd_gym.agents.evaluation.tracks import load_track

    if base not in BASES:
        raise ValueError(f"{where}: base must be one of {list(BASES)}, got {base!r}")
    cfg = getattr(env.unwrapped, "config", None)
    if cfg is None:
        raise TypeError(
            f"{where} wraps PiezoHydraulic (scalar or native vector env), got {type(env.unwrapped).__name__}"
        )
    native = env.unwrapped.single_observation_space if hasattr(env.unwrapped, "single_observation_space") else None
    space = env.single_observation_space if native is not None else env.observation_space
    own = native if native is not None else env.unwrapped.observation_space
    if space.shape != own.shape:
        raise ValueError(
            f"{where} must be the first env_wrapper: it got observations of shape {space.shape}, the env's are {own.shape}"
        )
    return cfg, classical_controllers(cfg, gains=load_track(track).gains())[base]


#: the dotted name a config and a model record give this wrapper
WRAPPER_NAME = "piezohyd_gym.agents.rl.residual.ResidualOnClassical"


def track_reference(track: str) -> str:
    """How a model record names ``track`` (a name or a track file): the shipped track's name when
    the content is a shipped track's, else the file's absolute path (a record read from another
    folder still finds it)."""
    from pathlib import Path

    from piezohyd_gym.agents.evaluation.tracks import TRACKS, load_track

    digest = load_track(track).digest
    for name in TRACKS:
        if load_track(name).digest == digest:
            return name
    return str(Path(track).resolve())


def base_gains_from(spec: Any, track: str | None, where: str) -> Any:
    """An ``env_wrapper`` value (stored form, :func:`~piezohyd_gym.agents.rl.zoo_config.env_wrapper_spec`)
    whose :class:`ResidualOnClassical` takes its base controller's gains from ``track``, the
    track trained on (``None``: ``PiezoHydraulic-v0``, no track): a wrapper without ``track``
    gets :func:`track_reference`'s name for it; one naming another track (by its content)
    raises ``ValueError`` naming both, since a base tuned for one track would be trained on and
    scored with another's; without a training track the wrapper must name one."""
    from piezohyd_gym.agents.evaluation.tracks import load_track
    from piezohyd_gym.errors import InputError

    if spec is None:
        return None
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for item in items:
        if isinstance(item, str) and item == WRAPPER_NAME:
            item = {WRAPPER_NAME: {}}
        if isinstance(item, dict) and next(iter(item)) == WRAPPER_NAME:
            kwargs = dict(next(iter(item.values())))
            if "track" not in kwargs:
                if track is None:
                    raise ValueError(
                        f"{where}: ResidualOnClassical names no track for its base's gains: train with --track T, "
                        "or give track: in the config"
                    )
                kwargs["track"] = track_reference(track)
            elif track is not None:
                try:
                    mine = load_track(kwargs["track"]).digest
                except InputError as exc:
                    raise ValueError(f"{where}: ResidualOnClassical's track: {exc}") from None
                if mine != load_track(track).digest:
                    raise ValueError(
                        f"{where}: ResidualOnClassical's track {kwargs['track']!r} is not the track trained on "
                        f"({track!r}); leave track out of the config to take the training track's gains"
                    )
            item = {WRAPPER_NAME: kwargs}
        out.append(item)
    return out if isinstance(spec, list) else out[0]


def _check_bound(bound: Any, where: str) -> float:
    b = float(bound)
    if not (0.0 < b <= 2.0):
        raise ValueError(f"{where}: bound must be in (0, 2] (env action units), got {bound!r}")
    return b


def _with_base(space: gym.spaces.Box) -> gym.spaces.Box:
    lo = np.append(space.low, -1.0).astype(space.dtype)
    hi = np.append(space.high, 1.0).astype(space.dtype)
    return gym.spaces.Box(lo, hi, dtype=space.dtype)


class ResidualOnClassicalVector(VectorWrapper):
    """The native vector env: actions (N, 1) correct ``base``'s actions (module docstring)."""

    def __init__(
        self,
        env: VectorEnv,
        base: str = "inverse_ff_dob",
        track: str = "ideal",
        bound: float = 0.25,
        observe_base: bool = True,
    ):
        super().__init__(env)
        where = "ResidualOnClassicalVector"
        self.bound = _check_bound(bound, where)
        self.cfg, self.base = _base_controller(env, base, track, where)
        self.base_name, self.track, self.observe_base = base, track, bool(observe_base)
        if self.observe_base:
            self.single_observation_space = _with_base(env.single_observation_space)
            self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)
        self._state = None
        self._start = np.ones(env.num_envs, bool)
        self._obs = None
        self._base_action = np.zeros((env.num_envs, 1), np.float32)

    def _plan(self, obs: np.ndarray) -> np.ndarray:
        self._obs = obs
        act, self._state = self.base.predict(obs, state=self._state, episode_start=self._start)
        self._base_action = np.asarray(act, np.float32).reshape(-1, 1)
        self._start = np.zeros_like(self._start)
        return self._out(obs)

    def _out(self, obs: np.ndarray) -> np.ndarray:
        if not self.observe_base:
            return obs
        return np.concatenate([obs, self._base_action], axis=1).astype(obs.dtype)

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        mask = None if not options or options.get("reset_mask") is None else np.asarray(options["reset_mask"], bool)
        if mask is None:
            self._state, self._start = None, np.ones(self.num_envs, bool)
        else:
            self._start = self._start | mask
        return self._plan(obs), info

    def step(self, actions: Any):
        a = np.asarray(actions, np.float64).reshape(self.num_envs, 1)
        residual = np.clip(a, -1.0, 1.0)
        total = self._base_action.astype(np.float64) + self.bound * residual
        send = np.clip(total, -1.0, 1.0).astype(np.float32)
        obs, rew, term, trunc, info = self.env.step(send)
        info = dict(info)
        info["base_action"] = self._base_action[:, 0].copy()
        info["residual_clipped"] = (np.abs(total[:, 0]) > 1.0) | (np.abs(a[:, 0]) > 1.0)
        done = np.asarray(term) | np.asarray(trunc)
        if self.observe_base and done.any() and "final_obs" in info:
            info["final_obs"] = self._final(info["final_obs"], done)
        self._start = done  # SAME_STEP autoreset: new episodes
        return self._plan(obs), rew, term, trunc, info

    def _final(self, final: np.ndarray, done: np.ndarray) -> np.ndarray:
        """The ended rows' last observations with the base action at them (the ending episode's
        memory, on a copy: the rows begin anew next)."""
        rows = np.flatnonzero(done)
        batch = np.array(self._obs, copy=True)
        for i in rows:
            batch[i] = final[i]
        act, _ = self.base.predict(batch, state=copy.deepcopy(self._state), episode_start=np.zeros(self.num_envs, bool))
        act = np.asarray(act, np.float32).reshape(-1)
        out = final.copy()
        for i in rows:
            out[i] = np.append(np.asarray(final[i]), act[i]).astype(np.asarray(final[i]).dtype)
        return out


class ResidualOnClassical(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Scalar ``PiezoHydraulic``: the action corrects ``base``'s action (module docstring)."""

    def __init__(
        self,
        env: gym.Env,
        base: str = "inverse_ff_dob",
        track: str = "ideal",
        bound: float = 0.25,
        observe_base: bool = True,
    ):
        gym.utils.RecordConstructorArgs.__init__(self, base=base, track=track, bound=bound, observe_base=observe_base)
        gym.Wrapper.__init__(self, env)
        where = "ResidualOnClassical"
        self.bound = _check_bound(bound, where)
        self.cfg, self.base = _base_controller(env, base, track, where)
        self.observe_base = bool(observe_base)
        if self.observe_base:
            self.observation_space = _with_base(env.observation_space)
        self._state, self._start, self._base_action = None, np.ones(1, bool), np.zeros(1, np.float32)

    def _plan(self, obs: np.ndarray) -> np.ndarray:
        act, self._state = self.base.predict(obs[None], state=self._state, episode_start=self._start)
        self._base_action = np.asarray(act, np.float32).reshape(1)
        self._start = np.zeros(1, bool)
        return np.append(obs, self._base_action).astype(obs.dtype) if self.observe_base else obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._state, self._start = None, np.ones(1, bool)
        return self._plan(obs), info

    def step(self, action: Any):
        a = float(np.asarray(action, np.float64).reshape(-1)[0])
        total = float(self._base_action[0]) + self.bound * min(max(a, -1.0), 1.0)
        obs, rew, term, trunc, info = self.env.step(np.array([min(max(total, -1.0), 1.0)], np.float32))
        info = {
            **info,
            "base_action": float(self._base_action[0]),
            "residual_clipped": abs(total) > 1.0 or abs(a) > 1.0,
        }
        return self._plan(obs), rew, term, trunc, info


#: the form of the wrapper for the native vector env (read by ``piezohyd train``)
ResidualOnClassical.vector_wrapper = ResidualOnClassicalVector
