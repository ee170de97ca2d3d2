"""Gymnasium wrappers of ``PiezoHydraulic-v0``: absolute-voltage actions, sensor noise and delay.

* :class:`AbsoluteVoltage` / :class:`AbsoluteVoltageVector`: the agent commands an
  absolute voltage (below);
* :class:`ObservationNoise` / :class:`ObservationNoiseVector`: Gaussian sensor noise per
  observation entry, from the wrapper's own generator seeded by ``reset(seed=...)``;
* :class:`DelayObservation` (Gymnasium's, with a vector form) /
  :class:`DelayObservationVector`: the observation of ``delay`` steps ago;
* :class:`TrackingErrorFilter` / :class:`TrackingErrorFilterVector`: low-passed tracking
  errors appended to the observation, the memory a memoryless policy needs for integral
  action (below);
* :class:`ObservationHistory` / :class:`ObservationHistoryVector`: the past few samples of
  chosen observation entries (the sensors, by default) appended to the observation, the
  memory a feed-forward policy needs to see a velocity, a ringing phase or a delay.

Each scalar wrapper names its vector form in ``vector_wrapper``, so a list of them with
keyword arguments is an ``env_wrapper`` of ``piezohyd train`` (and of the zoo)::

    env_wrapper:
      - piezohyd_gym.wrappers.AbsoluteVoltage
      - piezohyd_gym.wrappers.ObservationNoise: {std: {displacement: 0.005, pressure1: 0.01, pressure2: 0.01}}
      - piezohyd_gym.wrappers.DelayObservation: {delay: 1}

Absolute voltage
----------------

The environment's action is a voltage *increment* (``dV = a * max_voltage_step_v``).
:class:`AbsoluteVoltage` (scalar env) and :class:`AbsoluteVoltageVector` (the native
vector env) let the agent command an *absolute* voltage instead: an action ``a`` in
[-1, 1] commands ::

    V = min_voltage_v + (a + 1)/2 (max_voltage_v - min_voltage_v)

and the wrapper sends the env the increment ``clip((V - V_prev) / max_voltage_step_v,
-1, 1)`` (float32, the env's action dtype), where ``V_prev`` is the voltage applied now:
the wrapper's own record of what its commands made the amplifier apply (the env's
amplifier model, :func:`~piezohyd_gym.envs.functional.action_to_voltage`, on the increments
it sent; 0 V after a reset), so the conversion reads neither the env's internals (it knows
what every controller knows: its own commands) nor the observation (its layout,
normalization or any observation wrapper).  The
env, its action space, its limits (slew rate, voltage range) and its observations are
unchanged: an action outside [-1, 1] is clipped, a command the slew limit cannot reach in
one step is approached at the limit.

``V_prev`` is taken at the precision the agent observes it (float32 at the observation
scale ``voltage_scale_v``, a few 1e-5 V from the float64 state): that is the conversion
the shipped models were trained and benchmarked with, and it keeps their trajectories
bit for bit (``tests/test_wrappers.py``).

With rl-baselines3-zoo (``env_wrapper`` in ``configs/<algo>.yml``)::

    env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage

``piezohyd train`` reads the same key and applies the vector form,
``AbsoluteVoltage.vector_wrapper`` (:class:`AbsoluteVoltageVector`), to the native
batched env, which the training keeps.

Why: with increments, Gaussian exploration noise integrates into a random walk of the
voltage, and holding the valve's ~70 V wide working band is hard to discover; PPO and
SAC settle on bang-bang tracking (fully open / shut in phase with the target, RMSE
~0.27).  With absolute commands the noise does not accumulate and the mean action
starts mid-range.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorActionWrapper, VectorEnv

from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.envs.functional import action_to_voltage, validate_actions

__all__ = [
    "AbsoluteVoltage",
    "AbsoluteVoltageVector",
    "absolute_voltage_to_increment",
    "ObservationNoise",
    "ObservationNoiseVector",
    "DelayObservation",
    "DelayObservationVector",
    "TrackingErrorFilter",
    "TrackingErrorFilterVector",
    "tracking_error_time_constants",
    "ObservationHistory",
    "ObservationHistoryVector",
    "HISTORY_ENTRIES",
    "noise_std",
    "NOISE_BOUND_SIGMAS",
]


def _observed_voltage(v: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """``v`` [V] at the precision of the observation (float32 of ``v / voltage_scale_v``)."""
    scale = cfg.voltage_scale_v
    return np.asarray(np.asarray(v, np.float64) * (1.0 / scale), np.float32).astype(np.float64) * scale


def absolute_voltage_to_increment(actions: Any, voltage_v: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """Env actions (n, 1) float32 that move the applied voltages ``voltage_v`` (n,) towards
    the absolute voltages commanded by ``actions`` ((n, 1) or (n,), in [-1, 1])."""
    v_prev = _observed_voltage(np.atleast_1d(voltage_v), cfg)
    a = np.clip(validate_actions(actions, len(v_prev)), -1.0, 1.0)
    v_cmd = cfg.min_voltage_v + 0.5 * (a + 1.0) * (cfg.max_voltage_v - cfg.min_voltage_v)
    return np.clip((v_cmd - v_prev) / cfg.max_voltage_step_v, -1.0, 1.0).astype(np.float32)[:, None]


class _OwnVoltage:
    """The voltages a controller's increments make the amplifier apply, kept from its own
    commands (:func:`~piezohyd_gym.envs.functional.action_to_voltage`, the env's map, on the
    increments as the env validates them), 0 V after a reset: what the
    :class:`AbsoluteVoltage` wrappers convert from, without reading the env's state."""

    def __init__(self, cfg: EnvConfig, n: int):
        self.cfg = cfg
        self.v = np.zeros(n)

    def sent(self, increments: np.ndarray) -> None:
        """The env took ``increments`` (its step returned)."""
        self.v = action_to_voltage(self.cfg, self.v, validate_actions(increments, self.v.shape[0]))[0]

    def restart(self, rows: Any = None) -> None:
        """New episodes in ``rows`` (bool (N,); all if ``None``): their voltage is 0 V."""
        if rows is None:
            self.v = np.zeros_like(self.v)
        else:
            self.v = np.where(np.asarray(rows, bool), 0.0, self.v)


def _piezo_core(env: Any, wrapper: str):
    """The unwrapped ``PiezoHydraulic-v0`` (scalar or vector) under ``env``."""
    base = env.unwrapped
    if not hasattr(type(base), "state") or not hasattr(base, "config"):  # the class: no state is read
        raise TypeError(f"{wrapper} wraps PiezoHydraulic-v0 (scalar or native vector env), got {type(base).__name__}")
    return base


class AbsoluteVoltage(gym.ActionWrapper):
    """Scalar ``PiezoHydraulic-v0``: the action commands an absolute voltage (module docstring).

    ``gymnasium.make("PiezoHydraulic-v0")`` wrapped as ``AbsoluteVoltage(env)``; the action
    space stays ``Box(-1, 1, (1,), float32)``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._base = _piezo_core(env, "AbsoluteVoltage")
        self._own = _OwnVoltage(self._base.config, 1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        out = self.env.reset(seed=seed, options=options)
        self._own.restart()
        return out

    def step(self, action: Any):
        inc = self.action(action)
        out = self.env.step(inc)
        self._own.sent(inc[None])
        return out

    def action(self, action: Any) -> np.ndarray:
        return absolute_voltage_to_increment(action, self._own.v, self._base.config)[0]


class AbsoluteVoltageVector(VectorActionWrapper):
    """The native vector env (``gymnasium.make_vec("PiezoHydraulic-v0", num_envs=N)``): the
    actions (N, 1) command absolute voltages, each row from that sub-env's applied voltage.

    Row ``i`` gets exactly what :class:`AbsoluteVoltage` gives a scalar env in the same
    state.  After an autoreset (``SAME_STEP``) a row's voltage is the new episode's 0 V.
    """

    def __init__(self, env: VectorEnv):
        super().__init__(env)
        self._base = _piezo_core(env, "AbsoluteVoltageVector")
        self._own = _OwnVoltage(self._base.config, env.num_envs)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        out = self.env.reset(seed=seed, options=options)
        self._own.restart(None if not options or options.get("reset_mask") is None else options["reset_mask"])
        return out

    def step(self, actions: Any):
        inc = self.actions(actions)
        obs, rew, term, trunc, info = self.env.step(inc)
        self._own.sent(inc)
        self._own.restart(np.asarray(term) | np.asarray(trunc))  # SAME_STEP: those rows began anew
        return obs, rew, term, trunc, info

    def actions(self, actions: Any) -> np.ndarray:
        return absolute_voltage_to_increment(actions, self._own.v, self._base.config)


#: the form of the wrapper for the native vector env (read by ``piezohyd train``)
AbsoluteVoltage.vector_wrapper = AbsoluteVoltageVector


# ================================================================== sensor noise and delay
#: the spawn key of the noise generators: the noise stream of seed ``s`` is not the env's stream of ``s``
_NOISE_SPAWN_KEY = (0x4E4F4953,)  # "NOIS"
#: the noisy entries' observation bounds are widened by this many standard deviations
NOISE_BOUND_SIGMAS = 10.0


def _noise_generator(seed: int | None) -> np.random.Generator:
    """The noise generator of reset seed ``seed`` (a stream apart from the env's own)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=_NOISE_SPAWN_KEY))


def noise_std(std: Any, names: list[str] | None, d: int) -> np.ndarray:
    """The per-entry standard deviations (d,) [observation units] of an ``std`` argument.

    ``std``: a number (every entry), a sequence of ``d`` numbers, or a mapping entry name ->
    number (:attr:`observation_names`; entries not named get 0).  Each must be finite and
    ``>= 0``; ``ValueError`` naming what is wrong otherwise.
    """

    def num(where: str, v: Any) -> float:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"ObservationNoise: {where} must be a number, got {v!r}")
        v = float(v)
        if not (np.isfinite(v) and v >= 0.0):
            raise ValueError(f"ObservationNoise: {where} must be finite and >= 0, got {v!r}")
        return v

    if isinstance(std, dict):
        if names is None:
            raise ValueError("ObservationNoise: std by name needs an env with observation_names")
        out = np.zeros(d)
        for k, v in std.items():
            if k not in names:
                raise ValueError(
                    f"ObservationNoise: unknown observation entry {k!r} in std; entries: {', '.join(names)}"
                )
            out[names.index(k)] = num(f"std[{k!r}]", v)
        return out
    if isinstance(std, (list, tuple, np.ndarray)):
        if len(std) != d:
            raise ValueError(f"ObservationNoise: std must have one entry per observation entry ({d}), got {len(std)}")
        return np.array([num(f"std[{j}]", v) for j, v in enumerate(std)])
    return np.full(d, num("std", std))


def _noisy_box(space: gym.spaces.Box, std: np.ndarray, names: list[str] | None = None) -> gym.spaces.Box:
    """The observation space widened by :data:`NOISE_BOUND_SIGMAS` std per entry.

    Its bounds must stay finite in the space's dtype (float32: 3.4e38): a larger std is
    refused by name (``ValueError``), as the noisy observations themselves would overflow
    to infinity.  (The largest std is ``(finfo.max - max|bound|) / NOISE_BOUND_SIGMAS``,
    about 3.4e37 observation units; any physical sensor noise is many orders below it.)
    """
    if not isinstance(space, gym.spaces.Box) or space.shape != std.shape:
        raise TypeError(f"ObservationNoise needs a 1-D Box observation space of shape {std.shape}, got {space}")
    big = float(np.finfo(space.dtype).max) if np.issubdtype(space.dtype, np.floating) else np.inf
    reach = np.maximum(np.abs(space.low.astype(np.float64)), np.abs(space.high.astype(np.float64)))
    limit = (big - reach) / NOISE_BOUND_SIGMAS
    too_big = std > limit
    if too_big.any():
        j = int(np.flatnonzero(too_big)[0])
        where = f"std[{names[j]!r}]" if names is not None and len(names) == std.size else f"std[{j}]"
        raise ValueError(
            f"ObservationNoise: {where} = {std[j]:g} is too large: the observation space widened by "
            f"{NOISE_BOUND_SIGMAS:g} std must stay finite in {np.dtype(space.dtype).name} "
            f"(std <= {limit[j]:.3g} for this entry), else the noisy observations overflow to infinity"
        )
    w = (NOISE_BOUND_SIGMAS * std).astype(space.dtype)
    return gym.spaces.Box(space.low - w, space.high + w, dtype=space.dtype)


class ObservationNoise(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Gaussian sensor noise on the observation: ``obs + std * N(0, 1)`` per entry (float32).

    ``std`` is in observation units, i.e. a multiple of each entry's observation scale
    (1 mm for the displacement, 1 MPa for the pressures, ...): a number for every entry, a
    sequence (one per entry) or a mapping entry name -> std (``observation_names``; the
    others noise-free), e.g. ``{"displacement": 0.005, "pressure1": 0.01, "pressure2":
    0.01}`` (5 um, 10 kPa).  Zero std leaves an entry exactly as it is.  The noise comes
    from the wrapper's own generator, seeded at ``reset(seed=s)`` (a stream apart from the
    env's, so the episode is the env's episode of ``s``); ``reset()`` without a seed
    continues it.  Nothing is clipped: the observation space of the noisy entries is
    widened by :data:`NOISE_BOUND_SIGMAS` standard deviations, and a std so large that
    those bounds would not be finite in float32 (above ~3.4e37) is refused by name
    (``ValueError``), as its observations would overflow to infinity.  The env's ``info``
    (true opening, displacement, ...) is not noised.
    """

    def __init__(self, env: gym.Env, std: Any = 0.0):
        gym.utils.RecordConstructorArgs.__init__(self, std=std)
        super().__init__(env)
        space = env.observation_space
        names = getattr(env.unwrapped, "observation_names", None)
        self.std = noise_std(std, names, int(np.prod(space.shape)))
        self.observation_space = _noisy_box(space, self.std, names)
        self._noise_rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None or self._noise_rng is None:
            self._noise_rng = _noise_generator(seed)
        return self.observation(obs), info

    def observation(self, observation: np.ndarray) -> np.ndarray:
        noise = self.std * self._noise_rng.standard_normal(self.std.shape)
        return (observation + noise).astype(observation.dtype)


class _RowObservationWrapper(gym.vector.VectorWrapper):
    """A vector observation wrapper that works row by row like a ``SyncVectorEnv`` of scalar
    wrappers (``SAME_STEP`` autoreset): :meth:`_begin` starts a row's episode (with its
    seed from ``reset``, ``None`` at an autoreset), :meth:`_row` maps one observation.

    An ended row's ``info["final_obs"]`` is mapped before the new episode begins (as the
    scalar wrapper maps the last step's observation); ``options["reset_mask"]`` begins
    only those rows (the others keep their last observation, as ``SyncVectorEnv`` does).
    """

    def __init__(self, env: VectorEnv):
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode")
        if mode is not None and mode != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError(f"{type(self).__name__} needs a SAME_STEP autoreset vector env, got {mode}")
        self._last: np.ndarray | None = None

    def _empty(self, obs: np.ndarray, zeros: bool = False) -> np.ndarray:
        """An output batch: the wrapped rows' shape (``single_observation_space``), obs's dtype."""
        shape = (obs.shape[0],) + tuple(self.single_observation_space.shape)
        return np.zeros(shape, obs.dtype) if zeros else np.empty(shape, obs.dtype)

    def _begin(self, i: int, seed: int | None) -> None:
        raise NotImplementedError

    def _row(self, i: int, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]  # as the vector env (and SyncVectorEnv) seed
        else:
            seeds = list(seed)
        mask = (options or {}).get("reset_mask")
        rows = range(n) if mask is None else np.flatnonzero(mask)
        out = self._empty(obs, zeros=True) if self._last is None else self._last.copy()
        for i in rows:
            self._begin(i, seeds[i])
            out[i] = self._row(i, obs[i])
        self._last = out
        return out.copy(), info

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        done = np.asarray(term) | np.asarray(trunc)
        if done.any() and "final_obs" in info:
            final = info["final_obs"].copy()
            for i in np.flatnonzero(done):
                final[i] = self._row(i, final[i])
                self._begin(i, None)
            info = {**info, "final_obs": final}
        out = self._empty(obs)
        for i in range(self.num_envs):
            out[i] = self._row(i, obs[i])
        self._last = out
        return out.copy(), rew, term, trunc, info


class ObservationNoiseVector(_RowObservationWrapper):
    """:class:`ObservationNoise` of a vector env (``SAME_STEP`` autoreset): row ``i`` gets the
    noise a scalar ``ObservationNoise`` gives a scalar env seeded alike (``reset(seed=s)``:
    row ``i`` from ``s + i``), so it equals a ``SyncVectorEnv`` of wrapped scalar envs
    (``info["final_obs"]`` noised too; an autoreset continues the row's generator).
    """

    def __init__(self, env: VectorEnv, std: Any = 0.0):
        super().__init__(env)
        space = env.single_observation_space
        names = getattr(env.unwrapped, "observation_names", None)
        self.std = noise_std(std, names, int(np.prod(space.shape)))
        self.single_observation_space = _noisy_box(space, self.std, names)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._noise_rngs: list[np.random.Generator | None] = [None] * self.num_envs

    def _begin(self, i: int, seed: int | None) -> None:
        if seed is not None or self._noise_rngs[i] is None:
            self._noise_rngs[i] = _noise_generator(seed)

    def _row(self, i: int, obs: np.ndarray) -> np.ndarray:
        return (obs + self.std * self._noise_rngs[i].standard_normal(self.std.shape)).astype(obs.dtype)


ObservationNoise.vector_wrapper = ObservationNoiseVector


class DelayObservation(gym.wrappers.DelayObservation):
    """Gymnasium's ``DelayObservation(env, delay)`` (the observation of ``delay`` steps ago,
    zeros for the first ``delay`` steps of an episode) with a vector form for ``piezohyd
    train`` (:class:`DelayObservationVector`); the scalar behaviour is Gymnasium's."""


class DelayObservationVector(_RowObservationWrapper):
    """:class:`DelayObservation` of a vector env (``SAME_STEP`` autoreset), row by row as a
    ``SyncVectorEnv`` of scalar ``DelayObservation`` envs: each row returns its observation
    of ``delay`` steps ago in its episode, zeros before; an ended row's ``info["final_obs"]``
    is delayed too, and the new episode starts from zeros."""

    def __init__(self, env: VectorEnv, delay: int):
        super().__init__(env)
        if isinstance(delay, (bool, np.bool_)) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise ValueError(f"DelayObservation: delay must be an integer >= 0 [steps], got {delay!r}")
        self.delay = int(delay)
        d = self.single_observation_space.shape
        self._queue = np.zeros((self.num_envs, self.delay + 1) + d, self.single_observation_space.dtype)
        self._count = np.zeros(self.num_envs, np.int64)  # observations seen in the row's episode

    def _begin(self, i: int, seed: int | None) -> None:
        self._count[i] = 0

    def _row(self, i: int, obs: np.ndarray) -> np.ndarray:
        k = self.delay + 1
        self._queue[i, self._count[i] % k] = obs
        self._count[i] += 1
        if self._count[i] > self.delay:
            return self._queue[i, (self._count[i] - 1 - self.delay) % k].copy()
        return np.zeros_like(obs)


DelayObservation.vector_wrapper = DelayObservationVector


# ------------------------------------------------------------------ tracking-error filter
def tracking_error_time_constants(value: Any) -> tuple[float, ...]:
    """The checked ``time_constants_steps`` of :class:`TrackingErrorFilter`: a number or a
    non-empty sequence of finite numbers > 0 [steps]; ``ValueError`` naming what is wrong."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
    if not items:
        raise ValueError("TrackingErrorFilter: time_constants_steps must name at least one time constant [steps]")
    out = []
    for j, v in enumerate(items):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"TrackingErrorFilter: time_constants_steps[{j}] must be a number [steps], got {v!r}")
        if not (np.isfinite(v) and v > 0):
            raise ValueError(
                f"TrackingErrorFilter: time_constants_steps[{j}] must be finite and > 0 [steps], got {v!r}"
            )
        out.append(float(v))
    return tuple(out)


def _names(env: Any) -> list[str] | None:
    """The observation names of ``env``: an observation wrapper's own (it appended entries), else the env's."""
    return getattr(env, "observation_names", None) or getattr(env.unwrapped, "observation_names", None)


class _ErrorFilter:
    """The filter of :class:`TrackingErrorFilter` for one env: its checked time constants,
    the entries it reads and the observation space it makes; :meth:`step` advances a state."""

    def __init__(self, space: gym.spaces.Box, names: list[str] | None, time_constants_steps: Any):
        self.taus = tracking_error_time_constants(time_constants_steps)
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise TypeError(f"TrackingErrorFilter needs a 1-D Box observation space, got {space}")
        if names is None or "opening" not in names or "target" not in names:
            raise ValueError("TrackingErrorFilter needs an env whose observation_names include 'opening' and 'target'")
        self.i_open, self.i_target = names.index("opening"), names.index("target")
        self.lam = np.exp(-1.0 / np.asarray(self.taus))
        k = len(self.taus)
        low = np.concatenate([space.low, -np.ones(k, space.dtype)]).astype(space.dtype)
        high = np.concatenate([space.high, np.ones(k, space.dtype)]).astype(space.dtype)
        self.space = gym.spaces.Box(low, high, dtype=space.dtype)
        self.names = list(names) + [f"error_filter[{t:g}]" for t in self.taus]

    def step(self, z: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(z', obs with z' appended)`` after observing ``obs``."""
        e = float(obs[self.i_target]) - float(obs[self.i_open])
        z = self.lam * z + (1.0 - self.lam) * e
        return z, np.concatenate([obs, z.astype(obs.dtype)])


class TrackingErrorFilter(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Low-passed tracking errors appended to the observation.

    Each observation gets, per time constant ``tau`` of ``time_constants_steps`` [steps],
    the exponential moving average of the tracking error ``e = target - opening`` (both
    read from the observation itself: the target sample of the current step and the
    opening it is compared with in the reward)::

        z_k = lam z_(k-1) + (1 - lam) e_k,    lam = exp(-1 / tau),    z_(-1) = 0

    restarted at every ``reset``.  ``z`` lies in [-1, 1] (the entries' bounds); names
    ``error_filter[<tau>]`` are appended to ``observation_names``.

    Why: FF + PI removes the ambient-dependent offset with its integral state; a
    feed-forward network policy of the bare observation has no memory and cannot.  A
    filtered error with a time constant longer than a pulse gives it that offset (with
    a large weight, ``tau >> 1``, an integrator's effect); a short one, the recent
    trend.  The wrapper uses only what the agent observes, so the task is unchanged.
    The defaults: 10 steps (0.2 ms) and 200 steps (4 ms, two pulses at 500 Hz).
    """

    def __init__(self, env: gym.Env, time_constants_steps: Any = (10.0, 200.0)):
        gym.utils.RecordConstructorArgs.__init__(self, time_constants_steps=time_constants_steps)
        super().__init__(env)
        self._filter = _ErrorFilter(env.observation_space, _names(env), time_constants_steps)
        self.time_constants_steps = self._filter.taus
        self.observation_space, self.observation_names = self._filter.space, self._filter.names
        self._z = np.zeros(len(self.time_constants_steps))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._z = np.zeros(len(self.time_constants_steps))
        return self.observation(obs), info

    def observation(self, observation: np.ndarray) -> np.ndarray:
        self._z, out = self._filter.step(self._z, observation)
        return out


class TrackingErrorFilterVector(_RowObservationWrapper):
    """:class:`TrackingErrorFilter` of a vector env (``SAME_STEP`` autoreset), row by row as a
    ``SyncVectorEnv`` of scalar wrapped envs: each row's filters restart with its episode
    (an ended row's ``info["final_obs"]`` is filtered with the ending episode's state)."""

    def __init__(self, env: VectorEnv, time_constants_steps: Any = (10.0, 200.0)):
        super().__init__(env)
        self._filter = _ErrorFilter(env.single_observation_space, _names(env), time_constants_steps)
        self.time_constants_steps = self._filter.taus
        self.single_observation_space, self.observation_names = self._filter.space, self._filter.names
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._z = np.zeros((self.num_envs, len(self.time_constants_steps)))

    def _begin(self, i: int, seed: int | None) -> None:
        self._z[i] = 0.0

    def _row(self, i: int, obs: np.ndarray) -> np.ndarray:
        self._z[i], out = self._filter.step(self._z[i], obs)
        return out


TrackingErrorFilter.vector_wrapper = TrackingErrorFilterVector


# ----------------------------------------------------------------------- observation history
#: the entries :class:`ObservationHistory` keeps by default: the sensor readings (the recent
#: voltages and the target preview are in the observation already)
HISTORY_ENTRIES = ("displacement", "opening", "pressure1", "pressure2")


class _History:
    """The history of :class:`ObservationHistory` for one env: its checked arguments, the
    entries it keeps and the observation space it makes; :meth:`step` advances a state."""

    def __init__(self, space: gym.spaces.Box, names: list[str] | None, length: Any, entries: Any):
        if isinstance(length, (bool, np.bool_)) or not isinstance(length, (int, np.integer)) or length < 2:
            raise ValueError(f"ObservationHistory: length must be an integer >= 2 [samples], got {length!r}")
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise TypeError(f"ObservationHistory needs a 1-D Box observation space, got {space}")
        if names is None:
            raise ValueError("ObservationHistory needs an env with observation_names")
        entries = [entries] if isinstance(entries, str) else list(entries)
        unknown = [e for e in entries if e not in names]
        if not entries or unknown:
            raise ValueError(
                f"ObservationHistory: entries must name observation entries ({', '.join(names)}); "
                f"got {unknown if unknown else 'none'}"
            )
        self.length = int(length)
        self.entries = tuple(entries)
        self.index = np.array([names.index(e) for e in entries])
        past = self.length - 1
        low = np.concatenate([space.low, np.tile(space.low[self.index], past)]).astype(space.dtype)
        high = np.concatenate([space.high, np.tile(space.high[self.index], past)]).astype(space.dtype)
        self.space = gym.spaces.Box(low, high, dtype=space.dtype)
        self.names = list(names) + [f"{e}[-{k}]" for k in range(1, self.length) for e in self.entries]

    def start(self, obs: np.ndarray) -> np.ndarray:
        """The state (length - 1, len(entries)) at an episode's first observation: that sample repeated."""
        return np.tile(obs[self.index], (self.length - 1, 1))

    def step(self, past: np.ndarray | None, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(state', obs with the past samples appended, newest first)``; ``past=None`` starts an episode."""
        if past is None:
            past = self.start(obs)
        out = np.concatenate([obs, past.reshape(-1).astype(obs.dtype)])
        return np.concatenate([obs[self.index][None, :], past[:-1]], axis=0), out


class ObservationHistory(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The past ``length - 1`` samples of chosen observation entries appended to the observation.

    Each observation gets, for ``k = 1 .. length - 1`` and each name of ``entries`` (default
    :data:`HISTORY_ENTRIES`, the sensor readings), the entry's value ``k`` steps ago in the
    episode, named ``<entry>[-k]`` (newest first); before the episode's first observation the
    first one stands in (Gymnasium's ``FrameStackObservation`` pads alike).  Only what the
    agent observed is used, so the task is unchanged.

    Why: a feed-forward policy of one observation cannot tell a velocity, the phase of the
    membrane's ringing or what a sensor delay hides; a few past samples give it the finite
    differences a state estimator would form.  Gymnasium's own ``FrameStackObservation``
    stacks whole observations into a 2-D array and has no vector form for the native vector
    env; this one keeps the observation 1-D and adds only the entries named.
    """

    def __init__(self, env: gym.Env, length: int = 4, entries: Any = HISTORY_ENTRIES):
        gym.utils.RecordConstructorArgs.__init__(self, length=length, entries=entries)
        super().__init__(env)
        names = _names(env)
        self._history = _History(env.observation_space, names, length, entries)
        self.length, self.entries = self._history.length, self._history.entries
        self.observation_space, self.observation_names = self._history.space, self._history.names
        self._past: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._past = None
        return self.observation(obs), info

    def observation(self, observation: np.ndarray) -> np.ndarray:
        self._past, out = self._history.step(self._past, observation)
        return out


class ObservationHistoryVector(_RowObservationWrapper):
    """:class:`ObservationHistory` of a vector env (``SAME_STEP`` autoreset), row by row as a
    ``SyncVectorEnv`` of scalar wrapped envs: each row's history restarts with its episode
    (an ended row's ``info["final_obs"]`` carries the ending episode's history)."""

    def __init__(self, env: VectorEnv, length: int = 4, entries: Any = HISTORY_ENTRIES):
        super().__init__(env)
        names = _names(env)
        self._history = _History(env.single_observation_space, names, length, entries)
        self.length, self.entries = self._history.length, self._history.entries
        self.single_observation_space, self.observation_names = self._history.space, self._history.names
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._past: list[np.ndarray | None] = [None] * self.num_envs

    def _begin(self, i: int, seed: int | None) -> None:
        self._past[i] = None

    def _row(self, i: int, obs: np.ndarray) -> np.ndarray:
        self._past[i], out = self._history.step(self._past[i], obs)
        return out


ObservationHistory.vector_wrapper = ObservationHistoryVector
