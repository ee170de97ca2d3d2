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
hundreds of samples; ``tests/test_fast.py`` asserts 1e-9, the hysteron states agree exactly.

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

Plant constants are packed once per :class:`~piezohyd_gym.physics.model.Plant` into a few
float64 arrays (:func:`pack`, cached on the plant object; the parameters are not touched).
The model choices become integer codes taken from the tables of
:mod:`~piezohyd_gym.physics.choices` (``STACK_*``, ``KIN_*``, ``M_*`` below); an unknown
value raises ``ValueError`` there, never falls through to a default branch.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, prange

from piezohyd_gym.physics import choices as ch
from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.compiled.actuator import (  # noqa: F401  (re-exported: the kernels and their layout)
    _IMPLEMENTED, STACK_LINEAR, STACK_FERRO, KIN_FREE_SPHERE, KIN_CLAMPED_CAVITY, M_TRBDF2, M_ROS2,
    M_CRANK_NICOLSON, M_BACKWARD_EULER, METHOD_CODES, C_MP, C_CP, C_KP, C_API, C_RHO, C_V1, C_V20,
    C_RF, C_MR, C_CR, C_BA, C_BB, C_ATM, C_PREF, C_PMIN, C_R, C_H, C_AREA, C_KFS, C_R2, C_KVOL,
    C_KPIR2, C_HALFPI, C_TWOH, C_LAYER, C_FPV, C_BDEN, C_INVETA, C_PR, C_A1, C_P0, C_TAU, C_MUS,
    C_ECS, C_GAP, C_XR, C_SEAT, C_SK, C_SC, C_SRAMP, C_SK4, C_SAREA, C_SPEXIT, C_SBAND, C_SREF,
    C_SCOARSE, N_CONST, SEAT_SLICE, R_FREE, R_RAMP, R_FULL, R_CLIPPED, NO_BAND, ROW_CONSTS, N_ROW,
    TRG, TRD, TRA, TRB, TRE, ROSG, MIN_STRETCH_, PI, HALF_PI, _ogden_share, _ogden, _cavity_atan,
    _stretch, _membrane, _diaphragm, _bulk, _finite6, _regime, _rhs, _factor, _solve, _step,
    _stack_force, _near_seat, _refine, _near_substep, _advance_range,
)
from piezohyd_gym.physics.compiled.batch import MIN_BATCH, advance_rows
from piezohyd_gym.physics.integrators import STATE_SCALE as _SCALE_PY
from piezohyd_gym.physics.model import Plant

__all__ = ["pack", "Packed", "row_constants", "seat_constants", "advance_arrays", "warmup", "METHOD_CODES", "PARALLEL_MIN_N"]

#: batches at least this large use the multi-threaded driver (env ``PIEZOHYD_PARALLEL_MIN_N``).
#: High by default: on a small or shared machine the worker threads compete with the
#: Python thread that runs the environment between calls (OpenMP workers spin), which
#: makes the threaded driver *slower* in an env loop even where it wins back-to-back.
PARALLEL_MIN_N = int(os.environ.get("PIEZOHYD_PARALLEL_MIN_N", "65536"))


class Packed(NamedTuple):
    """The plant constants in the layout the kernels read."""

    c: np.ndarray  # (N_CONST,) scalars, indices C_*
    ogden: np.ndarray  # (K, 6): mu, a-2, -2a-2, a-3, -2a-3, 2a+2 per Ogden term
    coercive: np.ndarray  # (M,) [V/m] HEM nodes (empty for the linear stack)
    weight: np.ndarray  # (M,)
    scale: np.ndarray  # (6,) STATE_SCALE
    ratio: np.ndarray  # (6, 6) s_j / s_i
    kinematics: int  # choices.KINEMATICS code: KIN_FREE_SPHERE or KIN_CLAMPED_CAVITY
    ferro: int  # choices.STACK_MODEL code: STACK_LINEAR or STACK_FERRO (HEM)


def pack(plant: Plant) -> Packed:
    """Pack (once; cached on ``plant``) the constants of a plant for the kernels.

    The choices become their codes (:meth:`~piezohyd_gym.physics.choices.Choice.code`): a
    value outside the tables raises ``ValueError`` naming the key and the allowed values."""
    pk = plant.__dict__.get("_fast_packed")
    if pk is not None:
        return pk
    p = plant.params
    f, d, s, hy = p.fluid, p.diaphragm, p.stack, p.hysteresis
    if f.nozzle_inertance != "none":  # the kernels are the 6-state model (core.resolve_backend)
        raise ValueError(f"the compiled (numba) kernels do not implement [fluid] nozzle_inertance = "
                         f"{f.nozzle_inertance!r}: run this plant on the NumPy reference path")
    kin = ch.KINEMATICS.code(d.kinematics)
    ferro = ch.STACK_MODEL.code(s.model)
    if (ferro == STACK_FERRO) != (plant.hem is not None):
        raise ValueError(f"plant has {'a' if plant.hem is not None else 'no'} HEM grid but [stack] model is {s.model!r}")
    c = np.zeros(N_CONST)
    c[C_MP], c[C_CP], c[C_KP], c[C_API] = plant.m_p, plant.c_p, plant.k_p, plant.a_pi
    c[C_RHO], c[C_V1], c[C_V20], c[C_RF] = plant.rho, plant.v1, plant.v20, plant.r_f
    c[C_MR], c[C_CR] = plant.m_r, plant.c_r
    c[C_BA], c[C_BB] = fl._coeffs(f)
    c[C_ATM], c[C_PREF], c[C_PMIN] = f.atmospheric_pressure_pa, f.reference_abs_pressure_pa, fl.MIN_ABS_PRESSURE_PA
    R = d.radius_m
    c[C_R], c[C_H], c[C_AREA] = R, d.thickness_m, d.area_m2
    c[C_KFS] = 2.0 * d.thickness_m / d.radius_m  # free sphere: (2H/R)
    c[C_R2] = R**2
    c[C_KVOL] = 2.0 * np.pi * R**3 / 3.0  # hemisphere volume
    c[C_KPIR2] = np.pi * R**2
    c[C_HALFPI] = 0.5 * np.pi
    c[C_TWOH] = 2.0 * d.thickness_m
    c[C_LAYER] = s.layer_thickness_m
    c[C_FPV] = s.force_per_volt
    c[C_MUS] = 1.0
    if ferro == STACK_FERRO:
        c[C_BDEN] = np.sqrt(2.0) * hy.interaction_spread_v_per_m
        c[C_INVETA] = hy.inv_eta_f_per_m
        c[C_PR] = hy.remanent_polarization_c_per_m2
        c[C_A1] = hy.force_coeff_n_m2_per_c
        c[C_P0] = plant.hem_p0
        c[C_TAU] = hy.kinetic_time_s
        c[C_ECS] = 1.0
        ec = np.ascontiguousarray(plant.hem.coercive, dtype=np.float64)
        w = np.ascontiguousarray(plant.hem.weight, dtype=np.float64)
    else:
        ec = np.zeros(0)
        w = np.zeros(0)
    og = np.array(
        [[m, a - 2.0, -2.0 * a - 2.0, a - 3.0, -2.0 * a - 3.0, 2.0 * a + 2.0]
         for m, a in zip(d.ogden_mu_pa, d.ogden_alpha)],
        dtype=np.float64,
    )
    sc = np.ascontiguousarray(_SCALE_PY, dtype=np.float64)
    pk = Packed(
        c=c,
        ogden=og,
        coercive=ec,
        weight=w,
        scale=sc,
        ratio=np.ascontiguousarray(sc[None, :] / sc[:, None]),
        kinematics=kin,
        ferro=ferro,
    )
    plant.__dict__["_fast_packed"] = pk  # a cache, not a change of the plant's constants
    return pk


def row_constants(plant: Plant, op) -> np.ndarray:
    """The per-actuator constants (N, :data:`N_ROW`) of ``op`` (columns :data:`ROW_CONSTS`),
    computed as :func:`~piezohyd_gym.physics.model.rhs_jac` computes them; cached on ``op``."""
    from piezohyd_gym.physics.model import derived

    def compute():
        pk = pack(plant)
        var = op.variation
        f = plant.params.fluid
        a, b = fl._coeffs(f, var.air_compliance_fraction)
        r = np.empty((op.n, N_ROW))
        cols = {
            C_BA: a, C_BB: b,
            C_V1: plant.v1 * var.oil_volume_scale, C_V20: plant.v20 * var.oil_volume_scale,
            C_MUS: var.ogden_modulus_scale,
            C_CP: plant.c_p * var.damping_scale, C_CR: plant.c_r * var.damping_scale,
            C_ECS: var.coercive_field_scale if plant.hem is not None else 1.0,
            C_P0: plant.stack_rest_polarization(op) if plant.hem is not None else pk.c[C_P0],
            C_GAP: var.seat_gap_m, C_XR: op.x2_rest_m,
        }
        for j, k in enumerate(ROW_CONSTS):
            r[:, j] = cols[k]
        return r

    return derived(op, plant, "fast_rows", compute)


def seat_constants(seat) -> np.ndarray:
    """The seat entries of the constant vector (:data:`SEAT_SLICE`); all zero without a seat."""
    from piezohyd_gym.physics.seat import seat_area

    out = np.zeros(C_SCOARSE - C_SEAT + 1)
    if seat is not None:
        out[:] = (1.0, seat.stiffness_n_per_m, seat.damping_n_s_per_m, seat.damping_ramp_m,
                  4.0 / seat.jet_diameter_m, seat_area(seat), seat.exit_pressure_pa, seat.jacobian_band_m,
                  float(seat.contact_refinement), float(seat.coarse_try))
    return out


@njit(cache=True)
def _advance_serial(c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                    x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    n = x_in.shape[0]
    return advance_rows(n >= MIN_BATCH, 0, n, c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                        x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out)


@njit(cache=True, parallel=True)
def _advance_parallel(nchunks, c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                      x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    n = x_in.shape[0]
    bad = np.zeros(nchunks, np.int64)
    for j in prange(nchunks):
        lo = (n * j) // nchunks
        hi = (n * (j + 1)) // nchunks
        bad[j] = advance_rows(n >= MIN_BATCH, lo, hi, c, rows, og, ec, wt, scale, ratio, kin, ferro,
                              method, x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out)
    return bad.sum()


# ========================================================================== driver
_EMPTY2 = np.zeros((0, 0))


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
            f"fast.advance_arrays: shapes x {x.shape}, force/voltage/ambient/rest "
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
    if op is None:
        rows = np.ascontiguousarray(np.broadcast_to(pk.c[list(ROW_CONSTS)], (n, N_ROW)))
        c = pk.c
    else:
        if op.n != n:
            raise ValueError(f"fast.advance_arrays: the operating point has {op.n} rows, x has {n}")
        rows = row_constants(plant, op)
        c = pk.c
        if op.seat is not None:
            c = pk.c.copy()
            c[SEAT_SLICE] = seat_constants(op.seat)
    x_out = np.empty((n, 6))
    f_out = np.empty(n)
    args = (
        c, rows, pk.ogden, pk.coercive, pk.weight, pk.scale, pk.ratio, pk.kinematics, pk.ferro,
        method_code, x, h_in, vecs[0], vecs[1], vecs[2], vecs[3],
        float(dt), int(substeps), x_out, h_out, f_out,
    )
    if parallel is None:
        parallel = n >= PARALLEL_MIN_N
    if parallel and n > 1:
        nchunks = min(n, 4 * get_num_threads())
        bad = _advance_parallel(nchunks, *args)
    else:
        bad = _advance_serial(*args)
    if bad:
        raise np.linalg.LinAlgError("Singular matrix")
    return x_out, (h_out if ferro else None), f_out


def warmup() -> float:
    """Compile (or load from the cache) both drivers; returns the seconds it took."""
    import time

    from piezohyd_gym.physics.params import ActuatorParams

    t0 = time.perf_counter()
    plant = Plant(ActuatorParams())
    op = plant.operating_point(0.0, n=2)
    x = plant.rest_state(op)
    h = plant.hem.poled_state(2)
    for par in (False, True):
        advance_arrays(plant, x, h, np.zeros(2), np.ones(2), op.ambient_pa, op.rest_pa,
                       2e-5, 1, "trbdf2", parallel=par)
    return time.perf_counter() - t0


# ------------------------------------------------------------ cache keyed on the sources
#: the modules whose constants and inlined definitions compile into these kernels (the
#: per-actuator and the batch kernels' own modules among them: the drivers call them)
CACHE_SOURCES = ("piezohyd_gym.physics.choices", "piezohyd_gym.physics.diaphragm", "piezohyd_gym.physics.compiled.actuator",
                 "piezohyd_gym.physics.compiled.batch", "piezohyd_gym.physics.fluid", "piezohyd_gym.physics.integrators",
                 "piezohyd_gym.physics.model", "piezohyd_gym.physics.seat", "piezohyd_gym.physics.compiled.vmath")


def source_tag(modules) -> str:
    """sha256 of the source files of ``modules`` (module objects)."""
    import hashlib

    h = hashlib.sha256()
    for m in modules:
        with open(m.__file__, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


def key_cache_on_sources(dispatchers, tag: str) -> int:
    """Add ``tag`` to the on-disk cache index key of each numba dispatcher in ``dispatchers``.

    numba keys a cached function on its own file only (numba issue 6845), but these kernels
    bake in constants read from other modules (the choice codes, the TR-BDF2 gamma, the state
    scales, the seat's regime codes): an edit there would leave stale machine code in the
    cache.  Returns how many dispatchers were keyed (a numba without ``_index_key``: 0)."""
    n = 0
    for d in dispatchers:
        cache = getattr(d, "_cache", None)
        key = getattr(cache, "_index_key", None)
        if key is not None and getattr(cache, "_source_tag", None) != tag:
            base = getattr(cache, "_base_index_key", key)
            cache._base_index_key = base
            cache._index_key = lambda sig, codegen, _key=base, _tag=tag: (_key(sig, codegen), _tag)
            cache._source_tag = tag
            n += 1
    return n


def _own_dispatchers(namespace=None):
    """The cached numba dispatchers of ``namespace`` (default: this module's, the
    per-actuator kernels' and the batch kernel's, which share one tag)."""
    from numba.core.registry import CPUDispatcher

    if namespace is None:
        from piezohyd_gym.physics.compiled import actuator as fast_actuator
        from piezohyd_gym.physics.compiled import batch as fast_batch

        return _own_dispatchers(globals()) + _own_dispatchers(vars(fast_actuator)) + _own_dispatchers(vars(fast_batch))
    return [v for v in namespace.values() if isinstance(v, CPUDispatcher) and getattr(v, "_cache", None) is not None]


def _key_own_cache() -> None:
    """Key the cache of the compiled core's dispatchers (:func:`_own_dispatchers`) on one
    tag: this file and :data:`CACHE_SOURCES`."""
    import importlib
    import sys

    mods = [sys.modules[__name__]] + [importlib.import_module(m) for m in CACHE_SOURCES]
    key_cache_on_sources(_own_dispatchers(), source_tag(mods))



_key_own_cache()
