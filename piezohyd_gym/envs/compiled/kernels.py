"""The njit kernels of :mod:`piezohyd_gym.envs.compiled.stepper` (imported on first use: numba start-up).

:func:`env_chunk` is :func:`piezohyd_gym.envs.functional.step` for rows ``lo..hi-1``, in
place on the row buffers of a :class:`~piezohyd_gym.envs.compiled.stepper.FusedStepper`; the
physics is the numba core's own :func:`~piezohyd_gym.physics.compiled.batch.advance_rows` (the
batch kernel from ``MIN_BATCH`` rows on, else the per-actuator one).

The entry points keep positional signatures (28 arguments, the stepper splats its bundles
``head``, ``cur``, ``nxt`` into them): passing the bundles as tuples costs numba's dispatcher
~0.45 us a call (measured: 2.6 against 2.1 us for a trivial kernel with these arguments), ~3 %
of the scalar env's step, the hot path these kernels exist for.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from piezohyd_gym.envs.compiled.layout import (
    EF,
    EI,
    INV_AS,
    INV_DS,
    INV_PS,
    OUT_FLOW_AREA,
    OUT_GEOMETRIC,
    Flag,
    Op,
    Out,
)
from piezohyd_gym.physics.compiled.batch import MIN_BATCH, advance_rows
from piezohyd_gym.physics.model import P1, P2, X1, X2
from piezohyd_gym.physics.valve import SERIES_BISECTIONS, T_CRIT


@njit(cache=True, inline="always")
def _nanmin(a, b):  # np.minimum: NaN if either is NaN
    if a != a or b != b:
        return math.nan
    return a if a < b else b


@njit(cache=True, inline="always")
def _nanmax(a, b):  # np.maximum: NaN if either is NaN
    if a != a or b != b:
        return math.nan
    return a if a > b else b


# ------------------------------------------------------------- the tracked output maps
# valve.flow_area_output, valve.series_terms / series_solve and valve.mass_flow_output for one
# row, operation by operation (arithmetic and sqrt only: the same bits as the NumPy maps)
@njit(cache=True, inline="always")
def _flow_area(o):
    if o != o:
        return math.nan
    oc = min(max(o, 0.0), 1.0)
    o2 = oc * oc
    if o2 > 0.0:
        return math.sqrt(2.0 / (1.0 + 1.0 / o2))
    return 0.0  # NumPy: 1 / 0 = inf -> sqrt(2 / inf) = 0


@njit(cache=True, inline="always")
def _series_terms(w, q, b7, pcq):
    t2 = 1.0 - q * w
    t1 = b7 / t2
    a2 = t1 * t1
    a4 = a2 * a2
    a10 = a4 * a4 * a2
    a14 = a10 * a4
    c2 = t2 * t2
    c4 = c2 * c2
    c10 = c4 * c4 * c2
    a = pcq if t1 < T_CRIT else 7.0 * a10 * (1.0 + t1) * (1.0 - w) / t2
    b = a14 * (pcq if t2 < T_CRIT else 7.0 * c10 * (1.0 + t2) * w)
    return a, b


@njit(cache=True)
def _mass_flow(o, q, b7, pcq, rev, yref):
    if o != o:
        return math.nan
    oc = min(max(o, 0.0), 1.0)
    if oc >= 1.0:
        return 1.0
    if not oc > 0.0:
        return 0.0
    o2 = oc * oc
    lo = 0.0
    hi = 1.0
    for _ in range(SERIES_BISECTIONS):
        s = 0.5 * (lo + hi)
        a, b = _series_terms(s * s, q, b7, pcq)
        g = (a - o2 * b) if rev else (o2 * a - b)
        if g > 0.0:
            lo = s
        else:
            hi = s
    s = 0.5 * (lo + hi)
    a, b = _series_terms(s * s, q, b7, pcq)
    return min(math.sqrt((a if rev else b) / yref), 1.0)


@njit(cache=True)
def env_chunk(
    lo,
    hi,
    batch,
    c,
    rows,
    og,
    ecf,
    wt,
    scale,
    ratio,
    e,
    ie,
    bounds,
    op4,
    targets,
    x,
    h,
    f,
    volt,
    steps,
    vhist,
    xo,
    ho,
    fo,
    vo,
    so,
    vho,
    action,
    obs,
    rv,
    fl,
):
    """functional.step for rows lo..hi-1: the state (x, h, f, volt, steps, vhist) -> the
    next state (xo, ho, fo, vo, so, vho); op4 (len(Op), N): ambient, rest pressure, x2 at rest,
    the seat gap and the mass-flow map's constants (layout.Op); c, rows: the plant's constants and the per-row ones (pack.kernel_constants:
    the seat's in c); batch: the batch kernel or the per-actuator one
    (batch.advance_rows; set from the whole call's N, not the chunk's).

    c, rows, og, ecf, wt, scale, ratio: actuator._advance_range's plant arguments; e, ie: the
    env's float and integer constants (layout.EF, layout.EI: the integrator's choices
    too); bounds (2, d) float32: the observation's low and high.
    Outputs obs (N, d) float32, rv (len(Out), N): the read-outs and the
    reward (row Out.REWARD), fl (len(Flag), N).
    Returns 0, or 1 if a target index ran past the target array (the caller raises)."""
    low = bounds[0]
    high = bounds[1]
    kin = ie[EI.KIN]
    ferro = ie[EI.FERRO]
    method = ie[EI.METHOD]
    substeps = ie[EI.SUB]
    dt = e[EF.DT]
    amb = op4[Op.AMBIENT]
    rest = op4[Op.REST]
    x2r = op4[Op.X2_REST]
    gap = op4[Op.SEAT_GAP]
    out_kind = ie[EI.OUTPUT]
    nv = ie[EI.NV]
    npv = ie[EI.NPV]
    stride = ie[EI.STRIDE]
    T = ie[EI.T]
    ntot = targets.shape[0] * T
    d = obs.shape[1]
    M = ho.shape[1]
    # 1. functional.action_to_voltage
    for i in range(lo, hi):
        act = action[i]
        a = min(max(act, -1.0), 1.0)
        fl[Flag.ACTION_CLIPPED, i] = a != act
        dv_cmd = a * e[EF.DVMAX]
        dv = min(max(dv_cmd, -e[EF.SLEW]), e[EF.SLEW])
        fl[Flag.SLEW_LIMITED, i] = dv != dv_cmd
        v_want = volt[i] + dv
        v = min(max(v_want, e[EF.VMIN]), e[EF.VMAX])
        fl[Flag.VOLTAGE_CLIPPED, i] = v != v_want
        vo[i] = v
    # 2. core.advance: the numba core's own driver; a row whose solve is singular gets a
    #    NaN state (its force and hysterons updated), as core.advance's row-by-row retry
    bad = advance_rows(
        batch,
        lo,
        hi,
        c,
        rows,
        og,
        ecf,
        wt,
        scale,
        ratio,
        kin,
        ferro,
        method,
        x,
        h,
        f,
        vo,
        amb,
        rest,
        dt,
        substeps,
        xo,
        ho,
        fo,
    )
    if bad:
        for i in range(lo, hi):
            if advance_rows(
                batch,
                i,
                i + 1,
                c,
                rows,
                og,
                ecf,
                wt,
                scale,
                ratio,
                kin,
                ferro,
                method,
                x,
                h,
                f,
                vo,
                amb,
                rest,
                dt,
                substeps,
                xo,
                ho,
                fo,
            ):
                for j in range(6):
                    xo[i, j] = math.nan
    err = 0
    for i in range(lo, hi):
        # functional.transition: voltage history and step counter
        for j in range(nv - 1):
            vho[i, j] = vhist[i, j + 1]
        vho[i, nv - 1] = vo[i]
        st = steps[i] + 1
        so[i] = st
        # 3. functional._make_state: read-outs (valve.ValveOutput.opening) and check_limits
        x2 = xo[i, X2]
        disp = x2 - x2r[i]
        q = (gap[i] - disp) * e[EF.K4J]
        if out_kind == OUT_GEOMETRIC:  # valve.valve_opening
            opening = q if q != q else min(max(q, 0.0), 1.0)
        elif out_kind == OUT_FLOW_AREA:
            opening = _flow_area(q)
        else:
            opening = _mass_flow(
                q,
                op4[Op.FLOW_Q, i],
                op4[Op.FLOW_B7, i],
                op4[Op.FLOW_PCQ, i],
                op4[Op.FLOW_REV, i] != 0.0,
                op4[Op.FLOW_YREF, i],
            )
        k0 = i * T + st  # the flat index of functional._make_state
        if k0 >= ntot:
            err = 1
            k0 = ntot - 1
        tgt = targets[k0 // T, k0 % T]
        p1 = xo[i, P1]
        p2 = xo[i, P2]
        reach = abs(x2) if ie[EI.CLAMPED] else x2
        l0 = reach > e[EF.X2LIM]
        l1 = _nanmin(p1, p2) + e[EF.ATM] < e[EF.MINABS]
        l2 = _nanmax(p1, p2) > e[EF.MAXP]
        l3 = abs(xo[i, X1]) > e[EF.X1LIM]
        finite = True
        for j in range(6):
            if not math.isfinite(xo[i, j]):
                finite = False
        for k in range(M):
            if not math.isfinite(ho[i, k]):
                finite = False
        l4 = not finite
        fl[Flag.OVER_STRETCH, i] = l0
        fl[Flag.CAVITATION, i] = l1
        fl[Flag.OVER_PRESSURE, i] = l2
        fl[Flag.PISTON_TRAVEL, i] = l3
        fl[Flag.NON_FINITE, i] = l4
        term = l0 or l1 or l2 or l3 or l4
        fl[Flag.TERMINATED, i] = term
        fl[Flag.TRUNCATED, i] = (st >= ie[EI.MAXSTEPS]) and not term
        # 4. functional.build_observation (float64 products, cast to float32 on store)
        r_i = rest[i]
        obs[i, 0] = disp * INV_DS
        obs[i, 1] = opening
        obs[i, 2] = (p1 - r_i) * INV_PS
        obs[i, 3] = (p2 - r_i) * INV_PS
        for j in range(nv):
            obs[i, 4 + j] = vho[i, j] * e[EF.INVVS]
        obs[i, 4 + nv] = tgt
        for j in range(npv):
            kk = k0 + 1 + stride * j
            if kk >= ntot:
                err = 1
                kk = ntot - 1
            obs[i, 5 + nv + j] = targets[kk // T, kk % T]
        if ie[EI.OBSAMB]:
            obs[i, 5 + nv + npv] = amb[i] * INV_AS
        clipped = False
        for j in range(d):
            o = obs[i, j]
            if not (o >= low[j] and o <= high[j]):  # outside, or NaN
                clipped = True
                if not math.isfinite(o):
                    o = np.float32(0.0)
                obs[i, j] = min(max(o, low[j]), high[j])
        fl[Flag.OBS_CLIPPED, i] = clipped
        # 5. functional.tracking_reward (np.fmax(np.minimum(r, 0), lb): NaN -> lb)
        te = opening - tgt
        eff = (vo[i] - volt[i]) / e[EF.DVMAX]
        r = -(te * te) - e[EF.EFFORT] * (eff * eff)
        lb = -(1.0 + e[EF.EFFORT])
        r0 = min(r, 0.0)
        rv[Out.REWARD, i] = lb if (r != r or r0 < lb) else r0
        rv[Out.TRACKING_ERROR, i] = te
        rv[Out.VOLTAGE, i] = vo[i]
        rv[Out.OPENING, i] = opening
        rv[Out.TARGET, i] = tgt
        rv[Out.DISPLACEMENT, i] = disp
    return err


@njit(cache=True)
def env_serial(
    c,
    rows,
    og,
    ecf,
    wt,
    scale,
    ratio,
    e,
    ie,
    bounds,
    op4,
    targets,
    x,
    h,
    f,
    volt,
    steps,
    vhist,
    xo,
    ho,
    fo,
    vo,
    so,
    vho,
    action,
    obs,
    rv,
    fl,
):
    """:func:`env_chunk` over all rows (arguments as there, without lo, hi)."""
    return env_chunk(
        0,
        x.shape[0],
        x.shape[0] >= MIN_BATCH,
        c,
        rows,
        og,
        ecf,
        wt,
        scale,
        ratio,
        e,
        ie,
        bounds,
        op4,
        targets,
        x,
        h,
        f,
        volt,
        steps,
        vhist,
        xo,
        ho,
        fo,
        vo,
        so,
        vho,
        action,
        obs,
        rv,
        fl,
    )


@njit(cache=True, parallel=True)
def env_parallel(
    nchunks,
    c,
    rows,
    og,
    ecf,
    wt,
    scale,
    ratio,
    e,
    ie,
    bounds,
    op4,
    targets,
    x,
    h,
    f,
    volt,
    steps,
    vhist,
    xo,
    ho,
    fo,
    vo,
    so,
    vho,
    action,
    obs,
    rv,
    fl,
):
    """:func:`env_chunk` over ``nchunks`` contiguous chunks of rows on numba's threads."""
    n = x.shape[0]
    err = np.zeros(nchunks, np.int64)
    for j in prange(nchunks):
        lo = (n * j) // nchunks
        hi = (n * (j + 1)) // nchunks
        err[j] = env_chunk(
            lo,
            hi,
            n >= MIN_BATCH,
            c,
            rows,
            og,
            ecf,
            wt,
            scale,
            ratio,
            e,
            ie,
            bounds,
            op4,
            targets,
            x,
            h,
            f,
            volt,
            steps,
            vhist,
            xo,
            ho,
            fo,
            vo,
            so,
            vho,
            action,
            obs,
            rv,
            fl,
        )
    return err.max()
