"""Speed and accuracy of the simulator and environments, measured in one run.

:func:`run_perf` writes ``perf.json`` and ``perf.md`` (atomically) with

* the **core**: :func:`~piezohyd_gym.physics.core.advance` per call at N = 1 ... 4096,
  NumPy backend ("before") against the numba backend ("after");
* the **scalar env** step (``gymnasium.make("PiezoHydraulic-v0").unwrapped``) against
  Gymnasium's ``Pendulum-v1`` (also unwrapped), as a ratio;
* the **native vector env** throughput (env-steps/s) at N = 1, 64, 1024, 4096 against
  Gymnasium's ``CartPoleVectorEnv`` (``make_vec("CartPole-v1", vectorization_mode=
  "vector_entry_point")``), as ratios, and the cost per env-step as N grows;
* the same for the **linear stack** (``params=...replace(stack={"model": "linear"})``),
  so that the cost of the hysteresis model shows;
* three paths for the env numbers (before/after ratios from the same run): ``numpy``
  (the functional step on the NumPy physics), ``numba`` (the functional step on the
  numba core: the default before the fused step) and ``fused`` (the default: one
  compiled call per step, :mod:`piezohyd_gym.envs.compiled.stepper`), and N = 16384;
* the **arithmetic**: an estimate of the flops per actuator-step counted from the
  kernels (:func:`flop_estimate`), ns per actuator-step, and the fraction of this
  machine's peak (a single-core numba FMA loop and a NumPy matmul, measured in the run);
* the fused step's **threads**: its serial and its ``prange`` driver at large N
  (``PIEZOHYD_PARALLEL_MIN_N`` picks between them);
* the **accuracy** at the environment's default step against the tight Radau reference
  (:mod:`piezohyd_gym.accuracy`), with both backends;
* the share of **SB3 PPO** training wall time spent inside the environment
  (``SB3VecEnvAdapter`` around the native vector env, timed ``step_wait``/``reset``);
* the numba **first-call time** (cache load in a fresh process; a cold compile into an
  empty cache unless ``quick``).

The machine may be shared with other jobs: every number is the median of several
repeats, and the comparisons are ratios of numbers measured in the same run.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["run_perf"]

GOALS = {
    "scalar_step_vs_pendulum_max": 2.0,
    "vector_n1024_env_steps_per_s_min": 3.0e6,
    "rel_rms_error_max": 0.01,
    "ppo_env_fraction_max": 0.20,
}


def _median_time(fn: Callable[[], Any], repeats: int, setup: Callable[[], Any] | None = None) -> float:
    """Median wall time of ``fn()`` over ``repeats`` runs (``setup`` untimed before each)."""
    ts = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


class _Backend:
    """Context manager: set the module default backend of the core."""

    def __init__(self, name: str):
        self.name = name

    def __enter__(self):
        from piezohyd_gym.physics import core

        self._old = core.BACKEND
        core.BACKEND = self.name
        return self

    def __exit__(self, *exc):
        from piezohyd_gym.physics import core

        core.BACKEND = self._old


def _backends() -> list[str]:
    from piezohyd_gym.physics import core

    return ["numpy", "numba"] if core._HAVE_NUMBA else ["numpy"]


#: the env paths measured: name -> (physics backend, fused step on)
PATHS = {"numpy": ("numpy", False), "numba": ("numba", False), "fused": ("numba", True)}


class _Path:
    """Context manager: the env path (backend and fused switch) for the envs made inside."""

    def __init__(self, name: str):
        self.backend, self.fused = PATHS[name]

    def __enter__(self):
        from piezohyd_gym.envs.compiled import stepper as fused

        self._b = _Backend(self.backend).__enter__()
        self._old = fused.FUSED
        fused.FUSED = self.fused
        return self

    def __exit__(self, *exc):
        from piezohyd_gym.envs.compiled import stepper as fused

        fused.FUSED = self._old
        self._b.__exit__(*exc)


def _paths() -> list[str]:
    return ["numpy", "numba", "fused"] if len(_backends()) > 1 else ["numpy"]


# ------------------------------------------------------------------ arithmetic
#: flops (each +, -, *, / one; min/max/abs/compares not counted) and transcendental calls
#: of one actuator-step, counted by hand from the kernels of physics/fast.py and
#: envs/fused_kernels.py with the defaults (trbdf2, 2 substeps, clamped cavity, 3 Ogden
#: terms, 32 HEM nodes, seat on, outside the seat band); see flop_estimate
FLOPS = {
    "bulk modulus, with derivative (x2 per rhs)": 12,
    "bulk modulus, value only (x2 per rhs)": 6,
    "diaphragm + Ogden (3 terms), with derivatives": 82,
    "diaphragm + Ogden, values only": 56,
    "rhs body (f)": 31,
    "seat force": 25,
    "Jacobian entries": 44,
    "factor (W build 51, elimination and reciprocals 25)": 76,
    "solve (scaling 12, substitution 32)": 44,
    "TR-BDF2 stage vector operations": 106,
    "substep overhead (force hold, seat-band test)": 13,
    "HEM force, 32 nodes x 8 + 7": 263,
    "env: voltage map, read-outs, limits, observation, reward": 60,
}
TRANSCENDENTAL = {"exp/log/atan per rhs": 8, "erfc (at most, per HEM node)": 32}


def flop_estimate(substeps: int = 2) -> dict[str, Any]:
    """Flops per actuator-step (an estimate counted from the kernels, see :data:`FLOPS`).

    One TR-BDF2 step = rhs with Jacobian + 2 rhs without + factor + 2 solves + its vector
    operations; a sample = the HEM force + ``substeps`` steps (+ the env's own work in
    the fused step).  Inside the seat band a substep is 16 finer steps (seat.py), ~16x."""
    F = FLOPS
    rhs_jac = 2 * F["bulk modulus, with derivative (x2 per rhs)"] + F["diaphragm + Ogden (3 terms), with derivatives"] \
        + F["rhs body (f)"] + F["seat force"] + F["Jacobian entries"]
    rhs = 2 * F["bulk modulus, value only (x2 per rhs)"] + F["diaphragm + Ogden, values only"] \
        + F["rhs body (f)"] + F["seat force"]
    step = rhs_jac + 2 * rhs + F["factor (W build 51, elimination and reciprocals 25)"] \
        + 2 * F["solve (scaling 12, substitution 32)"] + F["TR-BDF2 stage vector operations"]
    core = F["HEM force, 32 nodes x 8 + 7"] + substeps * (step + F["substep overhead (force hold, seat-band test)"])
    return {
        "rhs_with_jacobian": rhs_jac, "rhs": rhs, "trbdf2_step": step,
        "core_actuator_step": core,
        "env_actuator_step": core + F["env: voltage map, read-outs, limits, observation, reward"],
        "transcendental_per_actuator_step": 3 * substeps * TRANSCENDENTAL["exp/log/atan per rhs"],
        "erfc_per_actuator_step_max": TRANSCENDENTAL["erfc (at most, per HEM node)"],
        "how": "hand count from physics/fast.py and envs/fused_kernels.py: each +, -, *, / one flop; "
               "min/max/abs/compares and the transcendental calls (exp, log, atan, erfc) not counted as flops",
    }


def _peak_flops(seconds: float = 0.3) -> dict[str, Any]:
    """This machine's measured peak: a single-core numba FMA loop (32 independent chains,
    vectorized) and a NumPy matmul (BLAS, its own threads), GFLOP/s."""
    out: dict[str, Any] = {}
    try:
        from numba import njit

        @njit(fastmath=True)
        def fma(n, b):
            acc = np.zeros(32)
            for _ in range(n):
                for k in range(32):
                    acc[k] = acc[k] * 0.999999 + b[k]
            return acc.sum()

        b = np.full(32, 1e-3)
        fma(10, b)
        n = 200_000
        t = _median_time(lambda: fma(n, b), 5)
        out["numba_fma_1core_gflops"] = 2 * 32 * n / t / 1e9
    except ImportError:  # pragma: no cover
        out["numba_fma_1core_gflops"] = None
    a = np.random.default_rng(0).normal(size=(1024, 1024))
    a @ a
    t = _median_time(lambda: a @ a, 5)
    out["numpy_matmul_gflops"] = 2 * 1024**3 / t / 1e9
    return out


# ------------------------------------------------------------------------- pieces
def _first_call_times(quick: bool) -> dict[str, float | None]:
    """numba start-up in a fresh interpreter: cache load (warm cache) and cold compile."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "from piezohyd_gym.physics import fast\n"
        "t1 = time.perf_counter(); w = fast.warmup()\n"
        "print(t1 - t0, w)\n"
    )
    out: dict[str, float | None] = {"import_numba_s": None, "cache_load_s": None, "cold_compile_s": None}
    try:
        env = dict(os.environ)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                           check=True, timeout=600)  # fills the cache if needed
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                           check=True, timeout=600)
        a, b = (float(v) for v in r.stdout.split()[-2:])
        out["import_numba_s"], out["cache_load_s"] = a, b
        if not quick:
            with tempfile.TemporaryDirectory() as d:
                env["NUMBA_CACHE_DIR"] = d
                r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                   env=env, check=True, timeout=900)
                out["cold_compile_s"] = float(r.stdout.split()[-1])
    except (subprocess.SubprocessError, ValueError, OSError) as exc:  # pragma: no cover
        out["error"] = repr(exc)  # type: ignore[assignment]
    return out


def _core_times(ns: list[int], repeats: int) -> dict[str, Any]:
    from piezohyd_gym.envs.config import DEFAULT_METHOD, DEFAULT_SUBSTEPS
    from piezohyd_gym.envs import DEFAULT_DT
    from piezohyd_gym.physics.core import advance, initial_state
    from piezohyd_gym.physics.model import get_plant

    plant = get_plant(None)
    rows = []
    for n in ns:
        op = plant.operating_point(np.linspace(0.0, 690e3, n), n=n)
        s0 = initial_state(plant, op)
        rng = np.random.default_rng(0)
        volts = rng.uniform(0.0, 1000.0, (8, n))
        row: dict[str, Any] = {"n": n}
        for be in _backends():
            calls = 8 if be == "numpy" else max(8, min(400, 40000 // n))

            def run(be=be, calls=calls):
                s = s0
                for k in range(calls):
                    s = advance(plant, op, s, volts[k % 8], DEFAULT_DT, DEFAULT_SUBSTEPS, DEFAULT_METHOD, backend=be)

            run(calls=1)  # warm-up
            t = _median_time(run, repeats) / calls
            row[f"{be}_us_per_call"] = t * 1e6
            row[f"{be}_ns_per_actuator"] = t / n * 1e9
        if "numba_us_per_call" in row:
            row["speedup"] = row["numpy_us_per_call"] / row["numba_us_per_call"]
        rows.append(row)
    return {"method": DEFAULT_METHOD, "substeps": DEFAULT_SUBSTEPS, "dt_s": DEFAULT_DT, "rows": rows}


def _batch_kernel(quick: bool, n: int = 1024) -> dict[str, Any]:
    """The batch (structure-of-arrays) kernel against the per-actuator kernel, same run:
    :func:`~piezohyd_gym.physics.compiled.batch.advance_block` and
    :func:`~piezohyd_gym.physics.compiled.driver._advance_range` called directly with the same arguments
    (the default plant, TR-BDF2 at the env's step, N actuators at ambient pressures 0-690 kPa),
    on the state after 150 samples of random slewed pulses (with the seat: rows on it, near it
    and off it), with and without the seat, and for the linear stack."""
    from piezohyd_gym.envs import DEFAULT_DT
    from piezohyd_gym.envs.config import DEFAULT_SUBSTEPS
    from piezohyd_gym.physics.compiled import driver as fast
    from piezohyd_gym.physics.compiled import batch as fast_batch
    from piezohyd_gym.physics.integrators import STATE_SCALE
    from piezohyd_gym.physics.model import Plant, get_plant
    from piezohyd_gym.physics.seat import SeatParams

    repeats = 5 if quick else 15
    rows = []
    base = get_plant(None)
    for label, plant, seat in (("ferroelectric, seat", base, True), ("ferroelectric, no seat", base, False),
                               ("linear stack, seat", Plant(base.params.replace(stack={"model": "linear"})), True)):
        rng = np.random.default_rng(0)
        op = plant.operating_point(rng.uniform(0.0, 690e3, n), n=n, seat=SeatParams() if seat else None)
        pk = fast.pack(plant)
        c = pk.c.copy()
        if op.seat is not None:
            c[fast.SEAT_SLICE] = fast.seat_constants(op.seat)
        x = plant.rest_state(op)
        h = plant.hem.poled_state(n) if plant.hem is not None else np.zeros((0, 0))
        f = np.zeros(n)
        v = np.zeros(n)
        want = rng.uniform(0.0, 1000.0, n)

        def args(x, h, f, v):
            return (0, n, c, fast.row_constants(plant, op), pk.ogden, pk.coercive, pk.weight, pk.scale,
                    pk.ratio, pk.kinematics, pk.ferro, fast.METHOD_CODES["trbdf2"], x, h, f, v,
                    op.ambient_pa, op.rest_pa, DEFAULT_DT, DEFAULT_SUBSTEPS, np.empty((n, 6)),
                    np.empty_like(h), np.empty(n))

        for t in range(150):
            if t % 25 == 0:
                want = np.where(rng.random(n) < 0.5, rng.uniform(0.0, 1000.0, n), want)
            v = np.clip(v + np.clip(want - v, -60.0, 60.0), 0.0, 1000.0)
            a = args(x, h, f, v)
            fast_batch.advance_block(*a)
            x, h, f = a[-3], a[-2], a[-1]
        a = args(x, h, f, v)
        row: dict[str, Any] = {"case": label, "n": n}
        if seat:
            gap = op.variation.seat_gap_m - (x[:, 4] - op.x2_rest_m)
            row["rows_on_seat"] = float(np.mean(gap <= 0.0))
            row["rows_within_band"] = float(np.mean(gap < op.seat.jacobian_band_m))
        for name, kern in (("per_actuator", fast._advance_range), ("batch", fast_batch.advance_block)):
            kern(*a)
            row[f"{name}_ns_per_actuator_step"] = _median_time(lambda kern=kern: kern(*a), repeats) / n * 1e9
        out_a, out_b = args(x, h, f, v), args(x, h, f, v)
        fast._advance_range(*out_a)
        fast_batch.advance_block(*out_b)
        row["max_rel_diff"] = float(np.max(np.abs(out_a[-3] - out_b[-3]) / (np.abs(out_a[-3]) + STATE_SCALE)))
        row["speedup"] = row["per_actuator_ns_per_actuator_step"] / row["batch_ns_per_actuator_step"]
        rows.append(row)
    return {"block": fast_batch.BLOCK, "min_batch": fast_batch.MIN_BATCH, "rows": rows}


def _scalar_step(env_id: str, steps: int, repeats: int, **kwargs) -> float:
    """Median seconds per ``step`` of the *unwrapped* env, random actions pre-generated,
    resets outside the timed loop (``steps`` is shorter than an episode)."""
    import gymnasium as gym

    env = gym.make(env_id, **kwargs).unwrapped
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(steps)]
    seed = [0]

    def setup():
        seed[0] += 1
        env.reset(seed=seed[0])

    def run():
        step = env.step
        for a in acts:
            _, _, term, trunc, _ = step(a)
            if term or trunc:  # not expected within `steps`; keep going regardless
                env.reset()

    setup()
    run()  # warm-up
    t = _median_time(run, repeats, setup) / steps
    env.close()
    return t


def _interleaved_ratio(steps: int, pairs: int, ref_id: str = "Pendulum-v1", **kwargs) -> dict[str, Any]:
    """Scalar ``PiezoHydraulic-v0`` step over ``ref_id``'s, timed in alternation: ``pairs``
    pairs of runs of ``steps`` steps each (unwrapped, random actions, resets untimed), the
    median of the per-pair ratios.  On a shared machine the load changes within seconds; a
    pair sees the same load, so the ratio is steadier than one of two separate medians."""
    import gymnasium as gym

    runs = []
    for env_id, kw in ((ref_id, {}), ("PiezoHydraulic-v0", kwargs)):
        env = gym.make(env_id, **kw).unwrapped
        env.action_space.seed(0)
        acts = [env.action_space.sample() for _ in range(steps)]
        runs.append((env, acts))
    ts: list[list[float]] = [[], []]
    for k in range(pairs + 1):
        for j, (env, acts) in enumerate(runs):
            env.reset(seed=k)
            step = env.step
            t0 = time.perf_counter()
            for a in acts:
                _, _, term, trunc, _ = step(a)
                if term or trunc:
                    env.reset()
            if k:  # the first pair warms up
                ts[j].append((time.perf_counter() - t0) / steps)
    for env, _ in runs:
        env.close()
    ratios = [b / a for a, b in zip(*ts)]
    return {"ref": ref_id, "pairs": pairs, "steps": steps, "ratio": float(np.median(ratios)),
            "ref_us": 1e6 * float(np.median(ts[0])), "env_us": 1e6 * float(np.median(ts[1])),
            "ratio_range": [float(min(ratios)), float(max(ratios))]}


def _vector_rate(env_id: str, n: int, steps: int, repeats: int, **kwargs) -> float:
    """Median env-steps/s of ``make_vec(env_id, num_envs=n)`` (autoreset inside)."""
    import gymnasium as gym

    if env_id == "CartPole-v1":
        env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    else:
        env = gym.make_vec(env_id, num_envs=n, **kwargs)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=0)

    def run():
        step = env.step
        for a in acts:
            step(a)

    for a in acts[: min(3, steps)]:
        env.step(a)
    t = _median_time(run, repeats)
    env.close()
    return n * steps / t


def _env_numbers(ns: list[int], quick: bool) -> dict[str, Any]:
    from piezohyd_gym.physics.model import load_params

    linear = load_params().replace(stack={"model": "linear"})
    variants = (("ferroelectric", {}), ("linear", {"params": linear}), ("noseat", {"seat_contact": False}))
    rep = 3 if quick else 7
    out: dict[str, Any] = {"wrapping": "unwrapped (gymnasium.make(...).unwrapped) for the scalar envs; "
                           "make_vec as is for the vector envs"}
    n_gym = 500 if quick else 900
    # the references are measured before and after the env's scalar steps and the smaller
    # of the two medians is kept: a ~60 ms measurement that a burst of the other jobs on a
    # shared machine covers whole would otherwise flatter (or spoil) every ratio of the run
    t_pend = _scalar_step("Pendulum-v1", n_gym, rep)
    t_cart = _scalar_step("CartPole-v1", n_gym, rep)
    scal: dict[str, Any] = {}
    for path in _paths():
        with _Path(path):
            n_steps = (60 if quick else 200) if path == "numpy" else (500 if quick else 900)
            for variant, kw in variants:
                scal[f"{path}_{variant}_us"] = _scalar_step("PiezoHydraulic-v0", n_steps, rep, **kw) * 1e6
    t_pend2 = _scalar_step("Pendulum-v1", n_gym, rep)
    t_cart2 = _scalar_step("CartPole-v1", n_gym, rep)
    scal["pendulum_us_before_after"] = [t_pend * 1e6, t_pend2 * 1e6]
    scal["cartpole_us_before_after"] = [t_cart * 1e6, t_cart2 * 1e6]
    t_pend, t_cart = min(t_pend, t_pend2), min(t_cart, t_cart2)
    scal["pendulum_us"], scal["cartpole_us"] = t_pend * 1e6, t_cart * 1e6
    for key in [k for k in scal if k.endswith("_us") and k not in ("pendulum_us", "cartpole_us")]:
        t = scal[key] * 1e-6
        scal[key[:-3] + "_vs_pendulum"] = t / t_pend
        scal[key[:-3] + "_vs_cartpole"] = t / t_cart
    with _Path(_paths()[-1]):  # the default path: the goal's ratio, interleaved with Pendulum-v1
        scal["interleaved"] = _interleaved_ratio(n_gym, 5 if quick else 11)
    out["scalar"] = scal

    vec_rows = []
    for n in ns:
        steps_fast = max(5, min(300, (30000 if quick else 100000) // n))
        steps_slow = max(3, min(50, (2000 if quick else 6000) // n))
        row: dict[str, Any] = {"n": n, "cartpole_steps_per_s": _vector_rate("CartPole-v1", n, steps_fast, rep)}
        for path in _paths():
            with _Path(path):
                for variant, kw in variants[:2]:
                    st = steps_slow if path == "numpy" else steps_fast
                    r = _vector_rate("PiezoHydraulic-v0", n, st, rep, **kw)
                    row[f"{path}_{variant}_steps_per_s"] = r
                    row[f"{path}_{variant}_vs_cartpole"] = r / row["cartpole_steps_per_s"]
                    row[f"{path}_{variant}_us_per_env_step"] = 1e6 / r
        vec_rows.append(row)
    out["vector"] = vec_rows
    if "fused" in _paths():
        out["threads"] = _thread_rates([n for n in ns if n >= 1024], quick)
    return out


def _thread_rates(ns: list[int], quick: bool) -> list[dict[str, Any]]:
    """The fused vector env's env-steps/s with its serial and its threaded driver."""
    from numba import get_num_threads

    from piezohyd_gym.physics.compiled import driver as fast

    rows = []
    old = fast.PARALLEL_MIN_N
    try:
        for n in ns:
            steps = max(5, min(100, (30000 if quick else 60000) // n))
            row: dict[str, Any] = {"n": n, "threads": get_num_threads()}
            for name, threshold in (("serial", 1 << 62), ("threaded", 1)):
                fast.PARALLEL_MIN_N = threshold
                with _Path("fused"):
                    row[f"{name}_steps_per_s"] = _vector_rate("PiezoHydraulic-v0", n, steps, 3 if quick else 5)
            rows.append(row)
    finally:
        fast.PARALLEL_MIN_N = old
    return rows


def _fused_vs_functional(n: int = 8, steps: int = 400) -> dict[str, Any]:
    """Largest difference between the fused and the functional step (numba core) over a
    random rollout with autoresets: observations, rewards, episode ends."""
    import gymnasium as gym

    envs = {}
    for path in ("numba", "fused"):
        with _Path(path):
            envs[path] = gym.make_vec("PiezoHydraulic-v0", num_envs=n, max_episode_steps=150)
            envs[path].reset(seed=0)
    rng = np.random.default_rng(0)
    d_obs = d_rew = 0.0
    ends_equal = True
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, (n, 1)).astype(np.float32)
        oa, ra, ta, tra, _ = envs["numba"].step(a)
        ob, rb, tb, trb, _ = envs["fused"].step(a)
        d_obs = max(d_obs, float(np.max(np.abs(oa.astype(float) - ob))))
        d_rew = max(d_rew, float(np.max(np.abs(ra - rb))))
        ends_equal &= bool(np.array_equal(ta, tb) and np.array_equal(tra, trb))
    return {"n": n, "steps": steps, "max_abs_obs_diff": d_obs, "max_abs_reward_diff": d_rew,
            "episode_ends_equal": ends_equal}


def _accuracy() -> dict[str, Any]:
    from piezohyd_gym.studies.accuracy import case_voltage, integrator_run, reference_run, rel_rms
    from piezohyd_gym.envs.config import DEFAULT_METHOD, DEFAULT_SUBSTEPS

    v, dt = case_voltage("pulse_500hz", quick=True)
    t0 = time.perf_counter()
    ref = reference_run(v, dt)
    out: dict[str, Any] = {"case": "pulse_500hz (quick)", "dt_s": dt, "substeps": DEFAULT_SUBSTEPS,
                           "method": DEFAULT_METHOD, "n_samples": len(v),
                           "reference_s": time.perf_counter() - t0}
    runs = {}
    for be in _backends():
        with _Backend(be):
            t0 = time.perf_counter()
            x = integrator_run(v, dt, DEFAULT_SUBSTEPS, DEFAULT_METHOD)
            out[f"{be}_rel_rms_error"] = rel_rms(x, ref)
            out[f"{be}_seconds"] = time.perf_counter() - t0
            runs[be] = x
    if "numba" in runs:
        out["numba_vs_numpy_max_abs_diff_m"] = float(np.max(np.abs(runs["numba"] - runs["numpy"])))
        out["numba_vs_numpy_max_rel_diff"] = float(
            np.max(np.abs(runs["numba"] - runs["numpy"])) / np.max(np.abs(runs["numpy"])))
        out["fused_vs_functional"] = _fused_vs_functional()
    return out


def _ppo_fraction(total_steps: int, n_envs: int) -> dict[str, Any]:
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecEnvWrapper
    except ImportError as exc:  # pragma: no cover
        return {"skipped": f"stable-baselines3/torch not installed ({exc})"}
    import gymnasium as gym

    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter

    class _Timed(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.env_s = 0.0
            self.calls = 0

        def reset(self):
            t0 = time.perf_counter()
            obs = self.venv.reset()
            self.env_s += time.perf_counter() - t0
            return obs

        def step_async(self, actions):
            t0 = time.perf_counter()
            self.venv.step_async(actions)
            self.env_s += time.perf_counter() - t0

        def step_wait(self):
            t0 = time.perf_counter()
            r = self.venv.step_wait()
            self.env_s += time.perf_counter() - t0
            self.calls += 1
            return r

    venv = _Timed(SB3VecEnvAdapter(gym.make_vec("PiezoHydraulic-v0", num_envs=n_envs)))
    n_steps = max(16, min(256, total_steps // n_envs))
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(256, n_steps * n_envs),
                n_epochs=4 if total_steps < 10000 else 10, seed=0, device="cpu", verbose=0)
    venv.env_s = 0.0
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_steps)
    wall = time.perf_counter() - t0
    venv.close()
    return {"total_timesteps": total_steps, "n_envs": n_envs, "n_steps": n_steps,
            "n_epochs": model.n_epochs, "torch_threads": torch.get_num_threads(),
            "wall_s": wall, "env_s": venv.env_s, "env_fraction": venv.env_s / wall,
            "backend": _backends()[-1]}


def _profile_scalar_env(steps: int = 2000) -> list[dict[str, Any]]:
    """Top functions (own time) of the scalar env's step, outside the physics core."""
    import cProfile
    import pstats

    import gymnasium as gym

    env = gym.make("PiezoHydraulic-v0").unwrapped
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(steps)]
    for a in acts[:50]:
        env.step(a)
    env.reset(seed=1)
    pr = cProfile.Profile()
    pr.enable()
    for a in acts[:900]:
        env.step(a)
    pr.disable()
    st = pstats.Stats(pr)
    total = sum(v[2] for v in st.stats.values())  # type: ignore[attr-defined]
    rows = []
    for (fname, line, func), (cc, nc, tt, ct, _) in st.stats.items():  # type: ignore[attr-defined]
        rows.append({"function": f"{Path(fname).name}:{line}({func})", "calls_per_step": nc / 900,
                     "own_us_per_step": tt / 900 * 1e6, "cum_us_per_step": ct / 900 * 1e6,
                     "own_share": tt / total if total else 0.0})
    rows.sort(key=lambda r: -r["own_us_per_step"])
    return rows[:15]


def _seat_cost(quick: bool) -> dict[str, Any]:
    """The seat's share of the work: the contact drive of the accuracy study
    (:func:`~piezohyd_gym.studies.accuracy.contact_voltage`) through the core on identical
    rows, seatless / every substep at the seat refined (the round-3 scheme,
    ``coarse_try=False``) / the default one-step try; and, in rollouts of the vector env
    (random increments, and an AbsoluteVoltage random walk as a PPO policy's), how the
    row-substeps split between the classes of ``core.advance``."""
    from piezohyd_gym.physics.seat import SeatParams
    from piezohyd_gym.studies import accuracy as acc

    v = acc.contact_voltage(quick)
    rows = 16 if quick else 64
    out: dict[str, Any] = {"drive_samples": len(v), "rows": rows, "core": []}
    acc.contact_integrator_run(v[:5], acc.ENV_DT, 0.0, SeatParams())  # compile / load
    for amb in acc.CONTACT_AMBIENTS_PA:
        r = {"ambient_pa": amb}
        for name, seat in (("seatless", None), ("refine_all", SeatParams(coarse_try=False)),
                           ("one_step_try", SeatParams())):
            secs = min(acc.contact_integrator_run(v, acc.ENV_DT, amb, seat, rows=rows)["seconds"] for _ in range(2))
            r[f"{name}_us_per_sample"] = 1e6 * secs / (len(v) * rows)
        out["core"].append(r)
    out["classes"] = [_seat_classes(absolute, n=16 if quick else 64, steps=200 if quick else 600)
                      for absolute in (False, True)]
    return out


def _seat_classes(absolute: bool, n: int, steps: int, seed: int = 0) -> dict[str, Any]:
    """Fractions of the row-substeps (the first substep of each env step, from the step's
    start state) by what ``core.advance`` does with them; the one-step try is replayed on
    the NumPy path with the stack force held over the substep (an approximation)."""
    import gymnasium as gym

    from piezohyd_gym.physics import seat as S
    from piezohyd_gym.physics.core import near_seat, receding, seat_regime
    from piezohyd_gym.physics.integrators import step
    from piezohyd_gym.physics.model import V2
    from piezohyd_gym.wrappers import AbsoluteVoltageVector

    env = gym.make_vec("PiezoHydraulic-v0", num_envs=n)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    venv = AbsoluteVoltageVector(env) if absolute else env
    venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, (n, 1))
    c = dict.fromkeys(("far", "seated_kept", "seated_refined", "receding_kept", "approach_refined",
                       "other_refined"), 0)
    h = base.config.dt / base.config.substeps
    r = base.state.op.seat.contact_refinement
    for _ in range(steps):
        st = base.state
        op, x, f = st.op, st.core.x, st.core.force_n
        near = near_seat(op, x, h)
        reg = seat_regime(op, x)
        c["far"] += int((~near).sum())
        on = near & ((reg == S.RAMP) | (reg == S.FULL))
        if on.any():
            xs = step(base.plant, op.take(on), x[on], f[on], f[on], h)
            same = seat_regime(op.take(on), xs) == reg[on]
            c["seated_kept"] += int(same.sum())
            c["seated_refined"] += int((~same).sum())
        fr = np.flatnonzero(near & (reg == S.FREE) & (x[:, V2] <= 0.0))
        rec = receding(base.plant, op.take(fr), x[fr], f[fr], h) if fr.size else np.zeros(0, bool)
        c["receding_kept"] += int(rec.sum())  # (its end-state check not replayed: nearly always kept)
        c["approach_refined"] += int((near & (reg == S.FREE) & (x[:, V2] > 0.0)).sum()) + int((~rec).sum())
        c["other_refined"] += int((near & (reg == S.CLIPPED)).sum())
        if absolute:
            u = np.clip(u + 0.3 * rng.normal(size=(n, 1)), -1.0, 1.0)
            a = u.astype(np.float32)
        else:
            a = rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
        venv.step(a)
    env.close()
    tot = n * steps
    frac = {k: v / tot for k, v in c.items()}
    steps_per_substep = (frac["far"] + frac["seated_kept"] + frac["receding_kept"]
                         + (r + 1) * frac["seated_refined"] + r * (frac["approach_refined"] + frac["other_refined"]))
    before = frac["far"] + r * (1.0 - frac["far"])
    return {"rollout": "AbsoluteVoltage random walk" if absolute else "random increments", "n": n, "steps": steps,
            "fractions": frac, "steps_per_substep": steps_per_substep, "steps_per_substep_refine_all": before}


# --------------------------------------------------------------------------- main
def run_perf(results_dir: Path, quick: bool = False) -> dict:
    """Measure speed and accuracy; write ``perf.json`` and ``perf.md`` into ``results_dir``."""
    import gymnasium as gym

    import piezohyd_gym  # noqa: F401  (registers the env)
    from piezohyd_gym.physics import core

    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    ns = [1, 64, 1024, 4096]
    ns_vec = ns + [16384]
    data: dict[str, Any] = {
        "quick": quick,
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count(), "loadavg_start": _loadavg(),
                    "numpy": np.__version__, "gymnasium": gym.__version__},
        "default_backend": core.resolve_backend(),
        "goals": GOALS,
    }
    try:
        import numba

        data["machine"]["numba"] = numba.__version__
        from piezohyd_gym.physics.compiled import driver as fast

        data["numba_parallel_min_n"] = fast.PARALLEL_MIN_N
    except ImportError:
        data["machine"]["numba"] = None
    data["first_call"] = _first_call_times(quick) if core._HAVE_NUMBA else None
    data["core"] = _core_times(ns, 3 if quick else 7)
    data["batch_kernel"] = _batch_kernel(quick) if core._HAVE_NUMBA else None
    data["env"] = _env_numbers(ns_vec, quick)
    data["seat"] = _seat_cost(quick) if core._HAVE_NUMBA else None
    data["arithmetic"] = {"flops": flop_estimate(), "peak": _peak_flops()}
    data["accuracy"] = _accuracy()
    data["ppo"] = _ppo_fraction(4000 if quick else 20000, 8 if quick else 16)
    data["profile_scalar_env_step"] = _profile_scalar_env()
    data["machine"]["loadavg_end"] = _loadavg()
    data["seconds"] = time.perf_counter() - t_start
    data["summary"] = _summary(data)
    _write(results_dir, data)
    return data


def _loadavg() -> list[float] | None:
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover
        return None


def _summary(d: dict[str, Any]) -> dict[str, Any]:
    path = "fused" if "fused_ferroelectric_us" in d["env"]["scalar"] else "numpy"
    be = PATHS[path][0]
    sc = d["env"]["scalar"]
    v1024 = next(r for r in d["env"]["vector"] if r["n"] == 1024)
    s: dict[str, Any] = {
        "path": path,
        "backend": be,
        "scalar_step_vs_pendulum": (sc["interleaved"]["ratio"] if "interleaved" in sc
                                    else sc[f"{path}_ferroelectric_vs_pendulum"]),
        "vector_n1024_env_steps_per_s": v1024[f"{path}_ferroelectric_steps_per_s"],
        "rel_rms_error": d["accuracy"][f"{be}_rel_rms_error"],
        "ppo_env_fraction": d["ppo"].get("env_fraction"),
    }
    g = GOALS
    s["met"] = {
        "scalar_step_vs_pendulum": s["scalar_step_vs_pendulum"] <= g["scalar_step_vs_pendulum_max"],
        "vector_n1024_env_steps_per_s": s["vector_n1024_env_steps_per_s"] >= g["vector_n1024_env_steps_per_s_min"],
        "rel_rms_error": s["rel_rms_error"] <= g["rel_rms_error_max"],
        "ppo_env_fraction": (s["ppo_env_fraction"] is not None and s["ppo_env_fraction"] <= g["ppo_env_fraction_max"]),
    }
    return s


def _fmt_rate(r: float) -> str:
    return f"{r / 1e6:.2f} M" if r >= 1e6 else f"{r / 1e3:.1f} k"


def _write(results: Path, d: dict[str, Any]) -> None:
    tmp = results / "perf.json.tmp"
    tmp.write_text(json.dumps(d, indent=2))
    tmp.replace(results / "perf.json")
    bes = _backends()
    paths = _paths()
    s = d["summary"]
    m = d["machine"]
    la = m["loadavg_start"]
    loaded = la is not None and m["cpus"] and la[0] > 0.5 * m["cpus"]
    L: list[str] = [
        "# Performance", "",
        "Regenerate: `piezohyd perf`" + (" (this file: --quick)" if d["quick"] else "") + ".", "",
        f"Machine: {m['platform']}, {m['cpus']} CPUs, Python {m['python']}, numpy {m['numpy']}, "
        f"gymnasium {m['gymnasium']}, numba {m['numba']}; load average {m['loadavg_start']} at the start, "
        f"{m['loadavg_end']} at the end ("
        + ("**loaded**: other jobs shared the CPUs during this run, so absolute times are inflated; "
           if loaded else "the machine may be shared: ")
        + "compare the ratios, all measured in this run; every number is a median of repeats).", "",
        f"Default backend: **{d['default_backend']}** (`PIEZOHYD_BACKEND=numpy|numba`). Env paths: "
        "`numpy` = the functional step on the NumPy reference physics (\"before\" of the numba core), "
        "`numba` = the functional step on the numba core (the default before the fused step), "
        "`fused` = the default now: one compiled call per env step (`envs/fused.py`; "
        "`PIEZOHYD_FUSED=0` turns it off).", "",
        "## Goals", "",
        "| goal | target | measured | met |", "|---|---|---|---|",
        f"| scalar env step / Pendulum-v1 step{' (interleaved)' if 'interleaved' in d['env']['scalar'] else ''} | "
        f"<= {GOALS['scalar_step_vs_pendulum_max']:g} | "
        f"{s['scalar_step_vs_pendulum']:.2f} | {'yes' if s['met']['scalar_step_vs_pendulum'] else 'no'} |",
        f"| vector env N=1024 env-steps/s | >= {GOALS['vector_n1024_env_steps_per_s_min']:.0e} | "
        f"{s['vector_n1024_env_steps_per_s']:.3g} | {'yes' if s['met']['vector_n1024_env_steps_per_s'] else 'no'} |",
        f"| rel. RMS error at the default step | <= {GOALS['rel_rms_error_max']:g} | {s['rel_rms_error']:.2e} | "
        f"{'yes' if s['met']['rel_rms_error'] else 'no'} |",
        f"| env share of PPO wall time | <= {GOALS['ppo_env_fraction_max']:g} | "
        + (f"{s['ppo_env_fraction']:.2f}" if s["ppo_env_fraction"] is not None else "n/a")
        + f" | {'yes' if s['met']['ppo_env_fraction'] else 'no'} |", "",
    ]
    fc = d.get("first_call")
    if fc:
        L += ["## numba start-up", "",
              f"In a fresh interpreter: importing the kernels (numba) {fc.get('import_numba_s') or float('nan'):.2f} s, "
              f"first calls with a warm on-disk cache {fc.get('cache_load_s') or float('nan'):.2f} s"
              + (f", cold compile into an empty cache {fc['cold_compile_s']:.1f} s" if fc.get("cold_compile_s") else "")
              + ". The cache lives in `__pycache__` next to `physics/fast.py` (`NUMBA_CACHE_DIR` moves it).", ""]
    c = d["core"]
    L += ["## Core: `advance` per call", "",
          f"{c['method']}, {c['substeps']} substeps, dt = {c['dt_s'] * 1e6:g} us, ferroelectric stack (32 nodes), "
          "clamped-cavity diaphragm, entrained-air bulk modulus.", "",
          "| N | " + " | ".join(f"{b} us/call | {b} ns/actuator" for b in bes) + (" | speed-up |" if len(bes) > 1 else ""),
          "|---|" + "---|---|" * len(bes) + ("---|" if len(bes) > 1 else "")]
    for r in c["rows"]:
        L.append(f"| {r['n']} | " + " | ".join(f"{r[f'{b}_us_per_call']:.1f} | {r[f'{b}_ns_per_actuator']:.0f}" for b in bes)
                 + (f" | {r['speedup']:.1f}x |" if "speedup" in r else ""))
    bk = d.get("batch_kernel")
    if bk:
        L += ["", "## Batch kernel vs per-actuator kernel (same run)", "",
              f"`physics/fast_batch.py` (structure of arrays, blocks of {bk['block']} actuators in the vector "
              f"lanes; below {bk['min_batch']} actuators, and for integrators other than TR-BDF2, the per-actuator "
              "kernel runs) against `fast._advance_range` (the per-actuator kernel, the core before), both called "
              "directly with the same arguments on the state after 150 samples of random pulses; the last "
              "column is the largest difference of their results, relative to |x| + the state scale "
              "(vmath's exp, log and atan against libm's in the batch kernel).", "",
              "| case | N | rows on the seat | rows within the band | per-actuator ns/actuator-step | "
              "batch ns/actuator-step | speed-up | max difference of one step |", "|---|---|---|---|---|---|---|---|"]
        for r in bk["rows"]:
            on, band = (f"{r[k]:.2f}" if k in r else "-" for k in ("rows_on_seat", "rows_within_band"))
            L.append(f"| {r['case']} | {r['n']} | {on} | {band} | {r['per_actuator_ns_per_actuator_step']:.0f} | "
                     f"{r['batch_ns_per_actuator_step']:.0f} | {r['speedup']:.2f}x | {r['max_rel_diff']:.1e} |")
    sc = d["env"]["scalar"]
    L += ["", "## Scalar env step vs Pendulum-v1 and CartPole-v1", "", d["env"]["wrapping"] + ".", "",
          f"Pendulum-v1: {sc['pendulum_us']:.1f} us per step; CartPole-v1: {sc['cartpole_us']:.1f} us"
          + (f" (each the smaller of its medians before and after the env's rows: Pendulum "
             f"{' / '.join(f'{x:.1f}' for x in sc['pendulum_us_before_after'])} us, CartPole "
             f"{' / '.join(f'{x:.1f}' for x in sc['cartpole_us_before_after'])} us)"
             if "pendulum_us_before_after" in sc else "") + ".", "",
          "| path | ferroelectric us | / Pendulum | / CartPole | linear stack us | / Pendulum | "
          "no seat (`seat_contact=False`) us | / Pendulum |", "|---|---|---|---|---|---|---|---|"]
    for b in paths:
        L.append(f"| {b} | {sc[f'{b}_ferroelectric_us']:.1f} | {sc[f'{b}_ferroelectric_vs_pendulum']:.2f} | "
                 f"{sc[f'{b}_ferroelectric_vs_cartpole']:.2f} | {sc[f'{b}_linear_us']:.1f} | "
                 f"{sc[f'{b}_linear_vs_pendulum']:.2f} | {sc[f'{b}_noseat_us']:.1f} | {sc[f'{b}_noseat_vs_pendulum']:.2f} |")
    if len(paths) > 1:
        L.append("")
        L.append("Before/after (ferroelectric): fused "
                 f"{sc['numpy_ferroelectric_us'] / sc['fused_ferroelectric_us']:.1f}x faster than numpy, "
                 f"{sc['numba_ferroelectric_us'] / sc['fused_ferroelectric_us']:.1f}x faster than the functional "
                 "step on the numba core. The seat's contact refinement (16 finer integrator steps for a "
                 "substep that starts within its band and is not kept as one step, `physics/seat.py`; see "
                 "'The valve seat's cost') is the difference between the ferroelectric and the no-seat column.")
    il = sc.get("interleaved")
    if il:
        L += ["", f"Interleaved (the goal's ratio): the default scalar env step and {il['ref']}'s timed in "
              f"alternation, {il['pairs']} pairs of {il['steps']} steps: {il['env_us']:.1f} us vs {il['ref_us']:.1f} us, "
              f"median ratio **{il['ratio']:.2f}** (pairs {il['ratio_range'][0]:.2f}-{il['ratio_range'][1]:.2f}); "
              "a pair sees the same load, so this is steadier on a shared machine than the two separate "
              "medians above."]
    L += ["", "## Native vector env vs CartPoleVectorEnv", "",
          "env-steps/s (ratio to CartPole at the same N; us per env-step).", "",
          "| N | CartPole | " + " | ".join(f"{b} ferroelectric | {b} linear" for b in paths) + " |",
          "|---|---|" + "---|---|" * len(paths)]
    for r in d["env"]["vector"]:
        cells = []
        for b in paths:
            for v in ("ferroelectric", "linear"):
                cells.append(f"{_fmt_rate(r[f'{b}_{v}_steps_per_s'])} ({r[f'{b}_{v}_vs_cartpole']:.3f}; "
                             f"{r[f'{b}_{v}_us_per_env_step']:.2f} us)")
        L.append(f"| {r['n']} | {_fmt_rate(r['cartpole_steps_per_s'])} | " + " | ".join(cells) + " |")
    if len(paths) > 1:
        L += ["", "Before/after (ferroelectric env-steps/s, fused / numpy and fused / numba): "
              + ", ".join(f"N={r['n']}: {r['fused_ferroelectric_steps_per_s'] / r['numpy_ferroelectric_steps_per_s']:.1f}x"
                          f" / {r['fused_ferroelectric_steps_per_s'] / r['numba_ferroelectric_steps_per_s']:.2f}x"
                          for r in d["env"]["vector"]) + "."]
    th = d["env"].get("threads")
    if th:
        L += ["", "### Fused step: serial or threaded driver", "",
              f"numba threads: {th[0]['threads']}; the threaded driver runs for N >= "
              f"`PIEZOHYD_PARALLEL_MIN_N` (now {d.get('numba_parallel_min_n')}).", "",
              "| N | serial env-steps/s | threaded env-steps/s | threaded / serial |", "|---|---|---|---|"]
        for r in th:
            L.append(f"| {r['n']} | {_fmt_rate(r['serial_steps_per_s'])} | {_fmt_rate(r['threaded_steps_per_s'])} | "
                     f"{r['threaded_steps_per_s'] / r['serial_steps_per_s']:.2f} |")
    se = d.get("seat")
    if se:
        L += ["", "## The valve seat's cost", "",
              f"Contact drive of `piezohyd accuracy --cases contact` ({se['drive_samples']} samples, seated about "
              f"60 % of them) through the numba core, {se['rows']} identical rows, us per row and sample: seatless; "
              "every substep that starts at the seat refined into 16 steps (`SeatParams(coarse_try=False)`, the "
              "round-3 scheme, before); the default, where a row in contact, or free and receding, first "
              "tries one step and keeps it if it ends on the same piece of the contact law (`physics/seat.py`).", "",
              "| P0 | seatless | refine all (before) | one-step try (now) | before / now |", "|---|---|---|---|---|"]
        for r in se["core"]:
            L.append(f"| {r['ambient_pa'] / 1e3:g} kPa | {r['seatless_us_per_sample']:.2f} | "
                     f"{r['refine_all_us_per_sample']:.2f} | {r['one_step_try_us_per_sample']:.2f} | "
                     f"{r['refine_all_us_per_sample'] / r['one_step_try_us_per_sample']:.1f}x |")
        L += ["", "Which row-substeps do what, in vector-env rollouts (fractions of the row-substeps; integrator "
              "steps per row-substep, 1 = seatless; the try replayed with the force held):", "",
              "| rollout | far from the seat | seated, try kept | seated, refined | receding, try | approaching "
              "or other, refined | steps per substep now | before |", "|---|---|---|---|---|---|---|---|"]
        for r in se["classes"]:
            f = r["fractions"]
            L.append(f"| {r['rollout']} (N = {r['n']}, {r['steps']} steps) | {f['far']:.3f} | {f['seated_kept']:.3f} | "
                     f"{f['seated_refined']:.3f} | {f['receding_kept']:.3f} | "
                     f"{f['approach_refined'] + f['other_refined']:.3f} | {r['steps_per_substep']:.2f} | "
                     f"{r['steps_per_substep_refine_all']:.2f} |")
    ar = d.get("arithmetic")
    if ar and len(paths) > 1:
        fe = ar["flops"]
        pk_ = ar["peak"]
        core1024 = next(r for r in d["core"]["rows"] if r["n"] == 1024)
        L += ["", "## Arithmetic per actuator-step", "",
              f"Estimate: **{fe['core_actuator_step']} flops** per actuator-step in the core "
              f"({fe['env_actuator_step']} with the env's own work in the fused step) plus "
              f"{fe['transcendental_per_actuator_step']} exp/log/atan and at most {fe['erfc_per_actuator_step_max']} "
              f"erfc calls, outside the seat band (a refined substep there ~16x). How: {fe['how']} "
              f"(one TR-BDF2 step: rhs with Jacobian {fe['rhs_with_jacobian']}, two rhs {fe['rhs']} each, factor, "
              f"two solves, stage vectors = {fe['trbdf2_step']}; table `FLOPS` in `studies/perf.py`).", "",
              "Peak of this machine, measured in this run: "
              + (f"{pk_['numba_fma_1core_gflops']:.1f} GFLOP/s on one core (numba FMA loop, vectorized), "
                 if pk_.get("numba_fma_1core_gflops") else "")
              + f"{pk_['numpy_matmul_gflops']:.1f} GFLOP/s NumPy matmul (BLAS, its threads).", "",
              "| what | ns per actuator-step | GFLOP/s | share of the 1-core peak |", "|---|---|---|---|"]
        peak1 = pk_.get("numba_fma_1core_gflops") or float("nan")
        items = [("core `advance`, numba, N = 1024", core1024["numba_ns_per_actuator"], fe["core_actuator_step"])]
        for r in d["env"]["vector"]:
            if r["n"] in (1024, 16384):
                items.append((f"fused vector env, N = {r['n']}", r["fused_ferroelectric_us_per_env_step"] * 1e3,
                              fe["env_actuator_step"]))
        for name, ns_, fl in items:
            gf = fl / ns_
            L.append(f"| {name} | {ns_:.0f} | {gf:.2f} | {gf / peak1 * 100:.1f} % |")
        L += ["", "The core rows run without the seat (as the core table); the env rows run the default "
              "env with random actions, where the seat's refined substeps add work that is not in the count "
              "(integrator steps per row-substep in 'The valve seat's cost'), so their GFLOP/s understate "
              "the work done. From 8 actuators on the core is the batch kernel (`physics/fast_batch.py`: "
              "a block of actuators in the vector lanes, the diaphragm's exp/log/atan in plain arithmetic); "
              "what keeps it below the FMA peak is the HEM's erfc (a libm call per lane and node), the "
              "divisions of the stiff model and, with the seat, the refined substeps that run per actuator."]
    a = d["accuracy"]
    L += ["", "## Accuracy at the default step", "",
          f"{a['case']}: {a['n_samples']} samples of {a['dt_s'] * 1e6:g} us, {a['method']} with {a['substeps']} substeps, "
          f"against piecewise Radau (rtol 1e-10, {a['reference_s']:.1f} s).", "",
          "| backend | rel. RMS error | run time s |", "|---|---|---|"]
    for b in bes:
        L.append(f"| {b} | {a[f'{b}_rel_rms_error']:.3e} | {a[f'{b}_seconds']:.3f} |")
    if "numba_vs_numpy_max_abs_diff_m" in a:
        L.append(f"\nLargest numba - numpy difference of the displacement: {a['numba_vs_numpy_max_abs_diff_m']:.2e} m "
                 f"({a['numba_vs_numpy_max_rel_diff']:.1e} of its range).")
    fv = a.get("fused_vs_functional")
    if fv:
        L.append(f"\nFused vs functional step (numba core), {fv['n']} envs x {fv['steps']} random steps with "
                 f"autoresets: largest observation difference {fv['max_abs_obs_diff']:.1e}, reward "
                 f"{fv['max_abs_reward_diff']:.1e}, episode ends {'identical' if fv['episode_ends_equal'] else 'DIFFERENT'} "
                 "(`tests/test_fused.py` asserts equality).")
    p = d["ppo"]
    L += ["", "## Share of PPO training time in the environment", ""]
    if "skipped" in p:
        L.append(p["skipped"])
    else:
        L.append(f"SB3 PPO (MlpPolicy, {p['n_envs']} envs x {p['n_steps']} steps per rollout, {p['n_epochs']} epochs, "
                 f"{p['torch_threads']} torch threads), {p['total_timesteps']} steps on `SB3VecEnvAdapter` around the "
                 f"native vector env ({p['backend']} backend): wall {p['wall_s']:.1f} s, inside the env "
                 f"(reset/step_async/step_wait, adapter included) {p['env_s']:.2f} s = **{p['env_fraction'] * 100:.1f} %**.")
    L += ["", "## Where the scalar env step spends its time (cProfile, own time)", "",
          "| function | calls/step | own us/step | cum us/step |", "|---|---|---|---|"]
    for r in d["profile_scalar_env_step"][:12]:
        L.append(f"| `{r['function']}` | {r['calls_per_step']:.1f} | {r['own_us_per_step']:.2f} | {r['cum_us_per_step']:.2f} |")
    L += ["", "(cProfile inflates per-call overheads of small functions; the ranking is what matters.)", ""]
    tmp = results / "perf.md.tmp"
    tmp.write_text("\n".join(L) + "\n")
    tmp.replace(results / "perf.md")
