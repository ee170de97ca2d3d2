"""Compiled fast path of :func:`piezohyd_gym.physics.core.advance` (numba).

The same numerics as the NumPy reference (:mod:`~piezohyd_gym.physics.core`,
:mod:`~piezohyd_gym.physics.integrators`, :mod:`~piezohyd_gym.physics.model`): the stack
force update at the new sample (linear law, or the HEM relay update with the optional
kinetic relaxation), the first-order hold of the force over the sample, and ``substeps``
linearly implicit steps of the chosen method (``trbdf2``, ``ros2``, ``crank_nicolson``,
``backward_euler``), each with the analytic Jacobian and a pivoted LU solve of the
*scaled* matrix ``D^-1 (I - c J) D`` (``D = diag(STATE_SCALE)``).  The expressions follow
the NumPy code operation by operation; what differs is only floating-point rounding
(LAPACK's LU and BLAS's dot product order, libm against scipy's ``erfc``, ``lam**p`` as
``exp(p log lam)``), so the two backends agree to ~1e-10 relative (state-scale floor) over
hundreds of samples; ``tests/test_compiled_driver_vs_numpy.py`` asserts 1e-9, the hysteron states agree exactly.

Per actuator the work is a loop over scalars and 6-vectors in preallocated workspaces: the
6x6 matrix is factored once per step and reused by both TR-BDF2 stages (NumPy re-factors;
the factors are identical).  That per-actuator kernel (:func:`_advance_range`) is the
reference of the **batch kernel** (:mod:`~piezohyd_gym.physics.compiled.batch`), which the
drivers call: the same numbers bit for bit, with the actuators of a block side by side in
the vector lanes (2-3x faster at N = 1024; ``piezohyd perf``).  The Ogden law's ``exp`` and
``log`` are :mod:`~piezohyd_gym.physics.compiled.vmath`'s, in plain arithmetic, in both kernels (so
the batch kernel can vectorise them and still match).  Two drivers: a serial one (small
batches: no thread start-up) and a ``prange`` one over contiguous chunks of actuators for
very large batches (:data:`PARALLEL_MIN_N`, default 65536, i.e. threads on request: on an
idle 2-core machine the threaded driver gave 1.5x at N = 1024 in the env loop (400k -> 604k
env-steps/s), but on the same machine loaded by other processes the fused env step's
threaded driver ran at 0.48x (N = 1024), 0.54x (4096) and 0.55x (16384) of the serial one
(results/perf.md, "serial or threaded driver"); an RL loop shares the machine with its
learner, so set ``PIEZOHYD_PARALLEL_MIN_N=1024`` only where the cores are free).

A singular matrix (an exactly zero pivot, as LAPACK's ``getrf`` reports it) makes
:func:`advance_arrays` raise :class:`numpy.linalg.LinAlgError` like ``np.linalg.solve``.

Plant constants are packed once per :class:`~piezohyd_gym.physics.model.Plant`
(:mod:`~piezohyd_gym.physics.compiled.pack`, in the layout of
:mod:`~piezohyd_gym.physics.compiled.layout`); the drivers take them as one bundle
(:func:`~piezohyd_gym.physics.compiled.pack.kernel_constants`) and hand them on to the
kernels, whose own signatures stay positional (they are the hot inner calls).  The on-disk
kernel cache is keyed on every source compiled in (:mod:`~piezohyd_gym.physics.compiled.cache`).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from numba import get_num_threads, njit, prange

from piezohyd_gym.physics import choices as ch
from piezohyd_gym.physics.compiled import actuator, batch, cache
from piezohyd_gym.physics.compiled.batch import MIN_BATCH, advance_rows
from piezohyd_gym.physics.compiled.layout import STACK_FERRO
from piezohyd_gym.physics.compiled.pack import kernel_constants, pack
from piezohyd_gym.physics.model import Plant
from piezohyd_gym.physics.params import ActuatorParams

__all__ = ["advance_arrays", "warmup", "PARALLEL_MIN_N"]

#: batches at least this large use the multi-threaded driver (env ``PIEZOHYD_PARALLEL_MIN_N``).
#: High by default: on a small or shared machine the worker threads compete with the
#: Python thread that runs the environment between calls (OpenMP workers spin), which
#: makes the threaded driver *slower* in an env loop even where it wins back-to-back.
PARALLEL_MIN_N = int(os.environ.get("PIEZOHYD_PARALLEL_MIN_N", "65536"))


# The drivers take the constants as one tuple k (pack.kernel_constants) and the state
# arrays one by one; they unpack k for the kernels (advance_rows and below: positional).
@njit(cache=True)
def _advance_serial(k, x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    c, rows, og, ec, wt, scale, ratio, kin, ferro, method = k
    n = x_in.shape[0]
    return advance_rows(
        n >= MIN_BATCH,
        0,
        n,
        c,
        rows,
        og,
        ec,
        wt,
        scale,
        ratio,
        kin,
        ferro,
        method,
        x_in,
        h_in,
        f_in,
        volt,
        amb,
        rest,
        dt,
        substeps,
        x_out,
        h_out,
        f_out,
    )


@njit(cache=True, parallel=True)
def _advance_parallel(nchunks, k, x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    c, rows, og, ec, wt, scale, ratio, kin, ferro, method = k
    n = x_in.shape[0]
    bad = np.zeros(nchunks, np.int64)
    for j in prange(nchunks):
        lo = (n * j) // nchunks
        hi = (n * (j + 1)) // nchunks
        bad[j] = advance_rows(
            n >= MIN_BATCH,
            lo,
            hi,
            c,
            rows,
            og,
            ec,
            wt,
            scale,
            ratio,
            kin,
            ferro,
            method,
            x_in,
            h_in,
            f_in,
            volt,
            amb,
            rest,
            dt,
            substeps,
            x_out,
            h_out,
            f_out,
        )
    return bad.sum()


# ========================================================================== driver
_EMPTY2 = np.zeros((0, 0))
_checked_cold: set = set()  # the drivers whose cache was looked at for the compile notice


def advance_arrays(
    plant: Plant,
    x: np.ndarray,
    hysterons: np.ndarray | None,
    force_n: np.ndarray,
    voltage_v: np.ndarray,
    ambient_pa: np.ndarray,
    rest_pa: np.ndarray,
    dt: float,
    substeps: int,
    method: str,
    parallel: bool | None = None,
    op=None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """New ``(x, hysterons, force)`` after one sample; fresh output arrays.

    ``op`` (:class:`~piezohyd_gym.physics.model.OperatingPoint`) supplies the per-row
    device variation and the seat; ``None`` = the nominal device without a seat.
    ``parallel=None`` picks the threaded driver for ``N >= PARALLEL_MIN_N``."""
    pk = pack(plant)
    method_code = ch.METHOD.code(method)  # ValueError naming the allowed methods
    f64 = np.float64
    x = np.ascontiguousarray(x, dtype=f64)
    n = x.shape[0]
    vecs = [np.ascontiguousarray(a, dtype=f64) for a in (force_n, voltage_v, ambient_pa, rest_pa)]
    if x.shape != (n, 6) or any(a.shape != (n,) for a in vecs):
        raise ValueError(
            f"advance_arrays: shapes x {x.shape}, force/voltage/ambient/rest "
            f"{[a.shape for a in vecs]} do not match N = {n}"
        )
    ferro = pk.ferro == STACK_FERRO
    if ferro:
        h_in = np.ascontiguousarray(hysterons, dtype=f64)
        if h_in.shape != (n, pk.coercive.shape[0]):
            raise ValueError(f"hysteron state must have shape {(n, pk.coercive.shape[0])}, got {h_in.shape}")
        h_out = np.empty_like(h_in)
    else:
        h_in = h_out = _EMPTY2
    if op is not None and op.n != n:
        raise ValueError(f"advance_arrays: the operating point has {op.n} rows, x has {n}")
    k = kernel_constants(plant, op, n, method_code)
    x_out = np.empty((n, 6))
    f_out = np.empty(n)
    if parallel is None:
        parallel = n >= PARALLEL_MIN_N
    parallel = parallel and n > 1
    driver = _advance_parallel if parallel else _advance_serial
    if driver not in _checked_cold:  # once per driver: a cold cache compiles it on this call
        _checked_cold.add(driver)
        cache.notice_if_cold((driver,))
    args = (x, h_in, vecs[0], vecs[1], vecs[2], vecs[3], float(dt), int(substeps), x_out, h_out, f_out)
    if parallel:
        nchunks = min(n, 4 * get_num_threads())
        bad = _advance_parallel(nchunks, k, *args)
    else:
        bad = _advance_serial(k, *args)
    if bad:
        raise np.linalg.LinAlgError("Singular matrix")
    return x_out, (h_out if ferro else None), f_out


def warmup() -> float:
    """Compile (or load from the cache) both drivers; returns the seconds it took."""
    t0 = time.perf_counter()
    plant = Plant(ActuatorParams())
    op = plant.operating_point(0.0, n=2)
    x = plant.rest_state(op)
    h = plant.hem.poled_state(2)
    for par in (False, True):
        advance_arrays(plant, x, h, np.zeros(2), np.ones(2), op.ambient_pa, op.rest_pa, 2e-5, 1, "trbdf2", parallel=par)
    return time.perf_counter() - t0


def own_dispatchers() -> list:
    """The cached dispatchers of the compiled core: the drivers', the per-actuator and the
    batch kernels' (one cache tag: :func:`core_cache_tag`)."""
    return cache.cached_dispatchers(sys.modules[__name__], actuator, batch)


def core_cache_tag() -> str:
    """The cache tag of the compiled core: this file and :data:`~.cache.CACHE_SOURCES`."""
    return cache.core_tag(sys.modules[__name__])


cache.key_cache_on_sources(own_dispatchers(), core_cache_tag())
