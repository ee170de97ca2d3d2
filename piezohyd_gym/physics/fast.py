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
the factors are identical).  Two drivers: a serial one (small batches: no thread start-up)
and a ``prange`` one over contiguous chunks of actuators for very large batches
(:data:`PARALLEL_MIN_N`, default 65536, i.e. threads on request: on an idle 2-core machine
the threaded driver gave 1.5x at N = 1024 in the env loop (400k -> 604k env-steps/s), but
on the same machine loaded by other processes the fused env step's threaded driver ran at
0.48x (N = 1024), 0.54x (4096) and 0.55x (16384) of the serial one (results/perf.md,
"serial or threaded driver"); an RL loop shares the machine with its learner, so set
``PIEZOHYD_PARALLEL_MIN_N=1024`` only where the cores are free).

A singular matrix (an exactly zero pivot, as LAPACK's ``getrf`` reports it) makes
:func:`advance_arrays` raise :class:`numpy.linalg.LinAlgError` like ``np.linalg.solve``.

Plant constants are packed once per :class:`~piezohyd_gym.physics.model.Plant` into a few
float64 arrays (:func:`pack`, cached on the plant object; the parameters are not touched).
The model choices become integer codes taken from the tables of
:mod:`~piezohyd_gym.physics.choices` (``STACK_*``, ``KIN_*``, ``M_*`` below); an unknown
value raises ``ValueError`` there, never falls through to a default branch.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, prange

from . import choices as ch
from . import fluid as fl
from .diaphragm import MIN_STRETCH
from .integrators import GAMMA as _GAMMA_PY
from .integrators import STATE_SCALE as _SCALE_PY
from .integrators import TRBDF2_GAMMA as _TRG_PY
from .model import Plant

__all__ = ["pack", "Packed", "row_constants", "seat_constants", "advance_arrays", "warmup", "METHOD_CODES", "PARALLEL_MIN_N"]

#: batches at least this large use the multi-threaded driver (env ``PIEZOHYD_PARALLEL_MIN_N``).
#: High by default: on a small or shared machine the worker threads compete with the
#: Python thread that runs the environment between calls (OpenMP workers spin), which
#: makes the threaded driver *slower* in an env loop even where it wins back-to-back.
PARALLEL_MIN_N = int(os.environ.get("PIEZOHYD_PARALLEL_MIN_N", "65536"))

# ------------------------------------------------------------------- choice codes
# The integer codes the kernels branch on come from the tables of choices.py (a value's
# position); numba freezes these globals at compile time.  The kernels below implement
# exactly these values: a table with another value makes this import fail, rather than
# letting the kernels send the new value down some other value's branch.
_IMPLEMENTED = {
    ch.STACK_MODEL: ("linear", "ferroelectric"),
    ch.KINEMATICS: ("free_sphere", "clamped_cavity"),
    ch.BULK_MODULUS_MODEL: ("constant", "entrained_air"),  # through the packed (a, b) of fluid._coeffs
    ch.METHOD: ("trbdf2", "ros2", "crank_nicolson", "backward_euler"),
}
for _c, _impl in _IMPLEMENTED.items():
    if set(_c.values) != set(_impl):
        raise ImportError(f"fast.py implements {_c.key} = {_impl}, the table of choices has {_c.values}")
STACK_LINEAR = ch.STACK_MODEL.code("linear")
STACK_FERRO = ch.STACK_MODEL.code("ferroelectric")
KIN_FREE_SPHERE = ch.KINEMATICS.code("free_sphere")
KIN_CLAMPED_CAVITY = ch.KINEMATICS.code("clamped_cavity")
M_TRBDF2 = ch.METHOD.code("trbdf2")
M_ROS2 = ch.METHOD.code("ros2")
M_CRANK_NICOLSON = ch.METHOD.code("crank_nicolson")
M_BACKWARD_EULER = ch.METHOD.code("backward_euler")
#: integrator name -> kernel code (from :data:`piezohyd_gym.physics.choices.METHOD`)
METHOD_CODES = {m: ch.METHOD.code(m) for m in ch.METHOD.values}

# ---------------------------------------------------------------- packed constant layout
(
    C_MP, C_CP, C_KP, C_API, C_RHO, C_V1, C_V20, C_RF, C_MR, C_CR,
    C_BA, C_BB, C_ATM, C_PREF, C_PMIN,
    C_R, C_H, C_AREA, C_KFS, C_R2, C_KVOL, C_KPIR2, C_HALFPI, C_TWOH,
    C_LAYER, C_FPV, C_BDEN, C_INVETA, C_PR, C_A1, C_P0, C_TAU,
    C_MUS, C_ECS, C_GAP, C_XR,
    C_SEAT, C_SK, C_SC, C_SRAMP, C_SK4, C_SAREA, C_SPEXIT, C_SBAND, C_SREF, C_SCOARSE,
    N_CONST,
) = range(47)
#: the seat's slice of the constant vector, C_SEAT .. C_SCOARSE (:func:`seat_constants`)
SEAT_SLICE = slice(C_SEAT, C_SCOARSE + 1)
# contact regimes (seat.contact_regime)
from .seat import CLIPPED as _CLIPPED, FREE as _FREE, FULL as _FULL, NO_BAND_M as _NO_BAND, RAMP as _RAMP  # noqa: E402
R_FREE, R_RAMP, R_FULL, R_CLIPPED = int(_FREE), int(_RAMP), int(_FULL), int(_CLIPPED)
NO_BAND = float(_NO_BAND)

#: the entries of the constant vector that are per actuator (the row array's columns, in
#: this order): the variation of :mod:`~piezohyd_gym.physics.variation` as it enters the
#: equations, the HEM's poled rest polarization and the seat's rest gap and rest position
ROW_CONSTS = (C_BA, C_BB, C_V1, C_V20, C_MUS, C_CP, C_CR, C_ECS, C_P0, C_GAP, C_XR)
N_ROW = len(ROW_CONSTS)

# numba freezes these module globals as compile-time constants
TRG = float(_TRG_PY)  # TR-BDF2 gamma = 2 - sqrt 2
TRD = 0.5 * TRG
TRA = 1.0 / (TRG * (2.0 - TRG))
TRB = (1.0 - TRG) ** 2 / (TRG * (2.0 - TRG))
TRE = (1.0 - TRG) / TRG
ROSG = float(_GAMMA_PY)
MIN_STRETCH_ = float(MIN_STRETCH)
PI = float(np.pi)
HALF_PI = 0.5 * float(np.pi)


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
    from .model import derived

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
    from .seat import seat_area

    out = np.zeros(C_SCOARSE - C_SEAT + 1)
    if seat is not None:
        out[:] = (1.0, seat.stiffness_n_per_m, seat.damping_n_s_per_m, seat.damping_ramp_m,
                  4.0 / seat.jet_diameter_m, seat_area(seat), seat.exit_pressure_pa, seat.jacobian_band_m,
                  float(seat.contact_refinement), float(seat.coarse_try))
    return out


# ===================================================================== scalar physics
@njit(cache=True, inline="always")
def _ogden(og, lam, want_d):
    """g(lam) and (if want_d) dg/dlam, as diaphragm.ogden_g / ogden_dg.

    ``lam**p`` as ``exp(p log lam)`` (one log for all terms; a few ulp from ``pow``) and
    ``lam**(p-1)`` as ``lam**p / lam``; an exponent 0 gives exactly 1 as in ``pow``."""
    g = 0.0
    dg = 0.0
    L = math.log(lam)
    inv = 1.0 / lam
    for k in range(og.shape[0]):
        m = og[k, 0]
        e1 = og[k, 1]
        t1 = 1.0 if e1 == 0.0 else math.exp(e1 * L)
        t2 = math.exp(og[k, 2] * L)
        g = g + m * (t1 - t2)
        if want_d:
            dg = dg + m * (e1 * (t1 * inv) + og[k, 5] * (t2 * inv))
    return g, dg


@njit(cache=True, inline="always")
def _diaphragm(c, og, kin, x, want_d):
    """pressure, volume, area and (if want_d) dpressure, darea at displacement x."""
    if kin == KIN_FREE_SPHERE:
        R = c[C_R]
        lam = max(1.0 + x / R, MIN_STRETCH_)
        g, dg = _ogden(og, lam, want_d)
        pel = c[C_KFS] * g / lam
        vol = c[C_AREA] * x
        area = c[C_AREA]
        dpel = 0.0
        if want_d:
            dlam = 1.0 / R if 1.0 + x / R > MIN_STRETCH_ else 0.0
            dpel = c[C_KFS] * (dg / lam - g / (lam * lam)) * dlam
        return pel, vol, area, dpel, 0.0
    # KIN_CLAMPED_CAVITY (pack admits no other code): clamped membrane + cylindrical cavity
    R = c[C_R]
    h = abs(x)
    u = min(h / R, 1.0)
    skirt = h > R
    if skirt:
        lam = HALF_PI + (h - R) / R
        dlam = 1.0 / R
        kap = 1.0 / R
        dkap = 0.0
    elif u < 1e-4:
        lam = 1.0 + 2.0 * (u * u) / 3.0
        dlam = (4.0 * u / 3.0) / R
        kap = 2.0 * u / (R * (1.0 + u * u))
        dkap = 2.0 * (1.0 - u * u) / (c[C_R2] * ((1.0 + u * u) * (1.0 + u * u)))
    else:
        at = math.atan(u)
        lam = (1.0 + u * u) * at / u
        dlam = (((u * u - 1.0) * at + u) / (u * u)) / R
        kap = 2.0 * u / (R * (1.0 + u * u))
        dkap = 2.0 * (1.0 - u * u) / (c[C_R2] * ((1.0 + u * u) * (1.0 + u * u)))
    g, dg = _ogden(og, lam, want_d)
    sgn = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
    if x != x:
        sgn = x
    pel = sgn * 2.0 * c[C_H] * kap * g
    if skirt:
        vol = sgn * (c[C_KVOL] + c[C_KPIR2] * (h - R))
        area = c[C_KPIR2]
        darea = 0.0
    else:
        vol = sgn * (PI * h * (3.0 * c[C_R2] + h * h) / 6.0)
        area = HALF_PI * (c[C_R2] + h * h)
        darea = PI * x
    dpel = 0.0
    if want_d:
        dpel = c[C_TWOH] * (dkap * g + kap * dg * dlam)
    return pel, vol, area, dpel, darea


@njit(cache=True, inline="always")
def _bulk(c, p, want_d):
    """beta(p) and (if want_d) dbeta/dp, as fluid.bulk_modulus / dbulk_modulus."""
    praw = p + c[C_ATM]
    pabs = max(praw, c[C_PMIN])
    r = c[C_PREF] / pabs
    beta = 1.0 / (c[C_BA] + c[C_BB] * r * r)
    db = 0.0
    if want_d:
        if praw > c[C_PMIN]:
            db = 2.0 * c[C_BB] * (beta * beta) * r * r / pabs
    return beta, db


@njit(cache=True, inline="always")
def _finite6(x):
    """All six entries of ``x`` finite."""
    for i in range(6):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True, inline="always")
def _regime(c, x2, v2):
    """seat.contact_regime of one actuator (R_FREE, R_RAMP, R_FULL, R_CLIPPED)."""
    delta = -(c[C_GAP] - (x2 - c[C_XR]))
    if not delta > 0.0:
        return R_FREE
    w = min(delta / c[C_SRAMP], 1.0)
    raw = c[C_SK] * delta + c[C_SC] * w * v2
    if not raw > 0.0:
        return R_CLIPPED
    return R_RAMP if delta < c[C_SRAMP] else R_FULL


@njit(cache=True)
def _rhs(c, og, kin, x, force, amb, rest, f, J, jac):
    """model.rhs_jac for one actuator: f (6,) and, if jac, J (6, 6) (fully overwritten)."""
    x1 = x[0]
    v1 = x[1]
    p1 = x[2]
    p2 = x[3]
    x2 = x[4]
    v2 = x[5]
    rho = c[C_RHO]
    beta1, db1 = _bulk(c, p1, jac)
    beta2, db2 = _bulk(c, p2, jac)
    pel, vd, aeff, dpel, dA = _diaphragm(c, og, kin, x2, jac)
    pel = c[C_MUS] * pel  # P_el is linear in the Ogden moduli
    dpel = c[C_MUS] * dpel
    vol2 = c[C_V20] + vd
    q_n = (p1 - p2) / c[C_RF]
    in1 = rho * c[C_API] * v1 - q_n
    in2 = q_n - rho * aeff * v2
    net = p2 - amb - pel
    rv1 = rho * c[C_V1]
    f[0] = v1
    f[1] = (force - c[C_CP] * v1 - c[C_KP] * x1 - (p1 - rest) * c[C_API]) / c[C_MP]
    f[2] = beta1 * in1 / rv1
    f[3] = beta2 * in2 / (rho * vol2)
    f[4] = v2
    f[5] = (aeff * net - c[C_CR] * v2) / c[C_MR]
    seat_dx2 = 0.0
    seat_dv2 = 0.0
    if c[C_SEAT] != 0.0:  # seat.seat_terms, operation by operation
        gap = c[C_GAP] - (x2 - c[C_XR])
        o = c[C_SK4] * max(gap, 0.0)
        den = 1.0 + o * o
        load = (amb - c[C_SPEXIT]) * c[C_SAREA]
        fs = load / den
        dfs_dg = -2.0 * load * o * c[C_SK4] / (den * den) if gap > 0.0 else 0.0
        delta = -gap
        fc = 0.0
        dfc_dd = 0.0
        dfc_dv = 0.0
        if delta > 0.0:
            w = min(delta / c[C_SRAMP], 1.0)
            raw = c[C_SK] * delta + c[C_SC] * w * v2
            if raw > 0.0:
                fc = raw
                dfc_dd = c[C_SK] + (c[C_SC] * v2 / c[C_SRAMP] if delta < c[C_SRAMP] else 0.0)
                dfc_dv = c[C_SC] * w
        if gap < c[C_SBAND] and not fc > 0.0:  # look-ahead Jacobian (seat.seat_terms)
            dfc_dd = c[C_SK]
            dfc_dv = c[C_SC]
        f[5] += (fs - fc) / c[C_MR]
        seat_dx2 = -dfs_dg - dfc_dd
        seat_dv2 = -dfc_dv
    if not jac:
        return
    for i in range(6):
        for j in range(6):
            J[i, j] = 0.0
    mp = c[C_MP]
    rf = c[C_RF]
    J[0, 1] = 1.0
    J[1, 0] = -c[C_KP] / mp
    J[1, 1] = -c[C_CP] / mp
    J[1, 2] = -c[C_API] / mp
    g1 = beta1 / rv1
    J[2, 1] = g1 * rho * c[C_API]
    J[2, 2] = -g1 / rf + db1 * in1 / rv1
    J[2, 3] = g1 / rf
    rv2 = rho * vol2
    g2 = beta2 / rv2
    J[3, 2] = g2 / rf
    J[3, 3] = -g2 / rf + db2 * in2 / rv2
    J[3, 4] = -g2 * in2 * aeff / vol2 - g2 * rho * dA * v2
    J[3, 5] = -g2 * rho * aeff
    J[4, 5] = 1.0
    J[5, 3] = aeff / c[C_MR]
    J[5, 4] = (dA * net - aeff * dpel) / c[C_MR]
    J[5, 5] = -c[C_CR] / c[C_MR]
    if c[C_SEAT] != 0.0:
        J[5, 4] += seat_dx2 / c[C_MR]
        J[5, 5] += seat_dv2 / c[C_MR]


# ================================================================= scaled pivoted LU
# LU with partial pivoting (LAPACK getf2's pivots) of W = I - (cc J) * ratio, in the state
# scaling; the reciprocal pivots stay on W's diagonal and _solve multiplies by them.
# error_model="numpy" drops numba's division-by-zero checks (no zero divisor is reachable:
# a zero pivot returns False first).  Round 3 tried an LU specialised to the Jacobian's
# near-chain pattern (X1<->V1, V1<->P1, P1<->P2, P2<->X2/V2, X2<->V2): bit for bit the
# same, but no measurable gain inside the TR-BDF2 step (the pivot chain is latency-bound,
# _rhs dominates), so the general LU stays, one code path.


@njit(cache=True, error_model="numpy")
def _factor(J, cc, ratio, W, piv):
    """LU with partial pivoting (LAPACK getf2 order) of W = I - (cc J) * ratio, in place;
    the diagonal holds the reciprocal pivots 1 / U[k, k] (what _solve multiplies by).

    Returns False on an exactly zero pivot (singular, as getrf's info > 0)."""
    for i in range(6):
        for j in range(6):
            W[i, j] = (1.0 if i == j else 0.0) - cc * J[i, j] * ratio[i, j]
    ok = True
    for k in range(6):
        p = k
        amax = abs(W[k, k])
        for i in range(k + 1, 6):
            a = abs(W[i, k])
            if a > amax:
                amax = a
                p = i
        piv[k] = p
        if p != k:
            for j in range(6):
                t = W[k, j]
                W[k, j] = W[p, j]
                W[p, j] = t
        d = W[k, k]
        if d == 0.0:
            ok = False
            continue
        rinv = 1.0 / d
        for i in range(k + 1, 6):
            l = W[i, k]
            if l != 0.0:
                l = l * rinv
                W[i, k] = l
                for j in range(k + 1, 6):
                    W[i, j] = W[i, j] - l * W[k, j]
    if ok:  # the solve multiplies by the reciprocal pivots
        for k in range(6):
            W[k, k] = 1.0 / W[k, k]
    return ok


@njit(cache=True, error_model="numpy")
def _solve(W, piv, s, b, t):
    """t = s * (W^-1 (b / s)), W factored by :func:`_factor` (t may alias b)."""
    for i in range(6):
        t[i] = b[i] / s[i]
    for k in range(6):  # row interchanges
        p = piv[k]
        if p != k:
            tmp = t[k]
            t[k] = t[p]
            t[p] = tmp
    for i in range(1, 6):  # unit lower triangle
        acc = t[i]
        for j in range(i):
            acc -= W[i, j] * t[j]
        t[i] = acc
    for i in range(5, -1, -1):  # upper triangle
        acc = t[i]
        for j in range(i + 1, 6):
            acc -= W[i, j] * t[j]
        t[i] = acc * W[i, i]
    for i in range(6):
        t[i] = t[i] * s[i]


# ====================================================================== one actuator
@njit(cache=True)
def _step(c, og, kin, scale, ratio, method, x, fa, fb, h, amb, rest, out, w6, J, W, piv):
    """integrators.step for one actuator: out <- x advanced by h (force fa -> fb).

    w6 is a (5, 6) workspace.  Returns False on a singular matrix."""
    f0 = w6[0]
    fy = w6[1]
    y = w6[2]
    yg = w6[3]
    r = w6[4]
    if method == M_TRBDF2:
        fg_force = fa + TRG * (fb - fa)
        _rhs(c, og, kin, x, fa, amb, rest, f0, J, True)
        if not _factor(J, TRD * h, ratio, W, piv):
            return False
        gh = TRG * h
        for i in range(6):
            y[i] = x[i] + gh * f0[i]
        _rhs(c, og, kin, y, fg_force, amb, rest, fy, J, False)
        dh = TRD * h
        for i in range(6):
            r[i] = y[i] - x[i] - dh * (f0[i] + fy[i])
        _solve(W, piv, scale, r, r)
        for i in range(6):
            yg[i] = y[i] - r[i]
        for i in range(6):
            y[i] = yg[i] + TRE * (yg[i] - x[i])
        _rhs(c, og, kin, y, fb, amb, rest, fy, J, False)
        for i in range(6):
            r[i] = y[i] - TRA * yg[i] + TRB * x[i] - dh * fy[i]
        _solve(W, piv, scale, r, r)
        for i in range(6):
            out[i] = y[i] - r[i]
        return True
    if method == M_ROS2:
        _rhs(c, og, kin, x, fa, amb, rest, f0, J, True)
        gh = ROSG * h
        if not _factor(J, gh, ratio, W, piv):
            return False
        ft1 = (fb - fa) / (h * c[C_MP])
        k1 = yg
        for i in range(6):
            k1[i] = f0[i]
        k1[1] = f0[1] + gh * ft1
        _solve(W, piv, scale, k1, k1)
        for i in range(6):
            y[i] = x[i] + h * k1[i]
        _rhs(c, og, kin, y, fb, amb, rest, fy, J, False)
        for i in range(6):
            r[i] = fy[i] - 2.0 * k1[i] - (gh * ft1 if i == 1 else 0.0)
        _solve(W, piv, scale, r, r)
        for i in range(6):
            out[i] = x[i] + h * (1.5 * k1[i] + 0.5 * r[i])
        return True
    if method == M_CRANK_NICOLSON:  # linearly implicit trapezoidal, paper eq. 21
        _rhs(c, og, kin, x, 0.5 * (fa + fb), amb, rest, f0, J, True)
        if not _factor(J, 0.5 * h, ratio, W, piv):
            return False
    else:  # M_BACKWARD_EULER (advance_arrays admits no other code): linearly implicit Euler
        _rhs(c, og, kin, x, fb, amb, rest, f0, J, True)
        if not _factor(J, h, ratio, W, piv):
            return False
    _solve(W, piv, scale, f0, f0)
    for i in range(6):
        out[i] = x[i] + h * f0[i]
    return True


@njit(cache=True)
def _advance_range(lo, hi, c0, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                   x_in, h_in, f_in, volt, amb, rest, dt, substeps,
                   x_out, h_out, f_out):
    """core.advance for actuators lo..hi-1.  Returns the number of singular solves.

    ``c0`` the plant's constants, ``rows`` (N, N_ROW) the per-actuator ones (ROW_CONSTS):
    each actuator runs on a copy of ``c0`` with its row filled in."""
    c = c0.copy()
    ws = np.empty((19, 6))  # one allocation: xa, xb, 5 work vectors, J, W
    xa = ws[0]
    xb = ws[1]
    w6 = ws[2:7]
    J = ws[7:13]
    W = ws[13:19]
    piv = np.empty(6, np.int64)
    M = ec.shape[0]
    tau = c[C_TAU]
    decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
    bad = 0
    hs = dt / substeps
    for n in range(lo, hi):
        for j in range(N_ROW):
            c[ROW_CONSTS[j]] = rows[n, j]
        # 1. stack force at the new sample
        if ferro == STACK_FERRO:
            e = volt[n] / c[C_LAYER]
            ecs = c[C_ECS]
            acc = 0.0
            for k in range(M):
                s_old = h_in[n, k]
                eck = ecs * ec[k]  # this actuator's coercive node (stack.HEMGrid.nodes)
                t = min(s_old, eck - e)  # switch-up of E_I >= E_c - E
                t = max(t, -eck - e)  # switch-down of E_I <= -E_c - E
                if tau > 0.0:
                    t = t + (s_old - t) * decay
                h_out[n, k] = t
                q = t / c[C_BDEN]
                # erfc(q) rounds to exactly 2.0 for q < -6 (erfc(6) = 2e-17 < eps(2) / 2):
                # skipping it is bit-exact and saves the deeply poled nodes' erfc
                acc += wt[k] if q < -6.0 else 0.5 * math.erfc(q) * wt[k]
            pol = e * c[C_INVETA] + c[C_PR] * (2.0 * acc - 1.0)
            f_new = c[C_A1] * (pol - c[C_P0])
        else:  # STACK_LINEAR
            f_new = c[C_FPV] * volt[n]
        f_out[n] = f_new
        # 2. substeps with the force linear over the sample
        f0 = f_in[n]
        for i in range(6):
            xa[i] = x_in[n, i]
        a_n = amb[n]
        r_n = rest[n]
        for k in range(substeps):
            fa = f0 + (f_new - f0) * (k / substeps)
            fb = f0 + (f_new - f0) * ((k + 1) / substeps)
            if c[C_SEAT] != 0.0 and (c[C_GAP] - (xa[4] - c[C_XR])) - 2.0 * hs * max(xa[5], 0.0) < c[C_SBAND]:
                # at the seat (core.near_seat): a row in contact or free and receding
                # (core.receding) first tries one step (core._coarse_try), kept if it ends
                # on the same piece of the contact law; else the finer steps
                if c[C_SCOARSE] != 0.0:
                    reg = _regime(c, xa[4], xa[5])
                    go = reg == R_RAMP or reg == R_FULL
                    if reg == R_FREE and xa[5] <= 0.0:  # core.receding
                        _rhs(c, og, kin, xa, fa, a_n, r_n, w6[0], J, False)
                        t2 = 2.0 * hs
                        go = (c[C_GAP] - (xa[4] - c[C_XR])) - max(0.0, xa[5] * t2 + 0.5 * w6[0][5] * (t2 * t2)) > 0.0
                    if go:
                        band = c[C_SBAND]
                        if reg == R_FREE:  # the exact Jacobian (seat.NO_BAND_M)
                            c[C_SBAND] = NO_BAND
                        if not _step(c, og, kin, scale, ratio, method, xa, fa, fb, hs, a_n, r_n,
                                     xb, w6, J, W, piv):
                            bad += 1
                        c[C_SBAND] = band
                        # kept on the start's piece, finite (core._coarse_try: NaN reads FREE)
                        if _regime(c, xb[4], xb[5]) == reg and _finite6(xb):
                            for i in range(6):
                                xa[i] = xb[i]
                            continue
                nr = int(c[C_SREF])
                for j in range(nr):
                    faj = fa + (fb - fa) * (j / nr)
                    fbj = fa + (fb - fa) * ((j + 1) / nr)
                    if not _step(c, og, kin, scale, ratio, method, xa, faj, fbj, hs / nr, a_n, r_n,
                                 xb, w6, J, W, piv):
                        bad += 1
                    for i in range(6):
                        xa[i] = xb[i]
                continue
            if not _step(c, og, kin, scale, ratio, method, xa, fa, fb, hs, a_n, r_n,
                         xb, w6, J, W, piv):
                bad += 1
            for i in range(6):
                xa[i] = xb[i]
        for i in range(6):
            x_out[n, i] = xa[i]
    return bad


@njit(cache=True)
def _advance_serial(c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                    x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    return _advance_range(0, x_in.shape[0], c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                          x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out)


@njit(cache=True, parallel=True)
def _advance_parallel(nchunks, c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                      x_in, h_in, f_in, volt, amb, rest, dt, substeps, x_out, h_out, f_out):
    n = x_in.shape[0]
    bad = np.zeros(nchunks, np.int64)
    for j in prange(nchunks):
        lo = (n * j) // nchunks
        hi = (n * (j + 1)) // nchunks
        bad[j] = _advance_range(lo, hi, c, rows, og, ec, wt, scale, ratio, kin, ferro, method,
                                x_in, h_in, f_in, volt, amb, rest, dt, substeps,
                                x_out, h_out, f_out)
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

    from .params import ActuatorParams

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
#: the modules whose constants and inlined definitions compile into these kernels
CACHE_SOURCES = ("choices", "diaphragm", "fluid", "integrators", "model", "seat")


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


def _own_dispatchers():
    from numba.core.registry import CPUDispatcher

    return [v for v in globals().values() if isinstance(v, CPUDispatcher) and getattr(v, "_cache", None) is not None]


def _key_own_cache() -> None:
    import importlib

    mods = [importlib.import_module(f"{__package__}.{m}") for m in CACHE_SOURCES]
    key_cache_on_sources(_own_dispatchers(), source_tag(mods))


_key_own_cache()
