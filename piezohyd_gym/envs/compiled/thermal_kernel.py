"""The temperature's step for the fused env (numba): :func:`piezohyd_gym.envs.functional.thermal_transition`
row by row, in place on a :class:`~piezohyd_gym.envs.compiled.stepper.FusedStepper`'s buffers.

The same float64 operations in the same order as the NumPy reference (the loss of
:func:`piezohyd_gym.physics.thermal.loss_energy` with its return-point memory, the written-out
:func:`~piezohyd_gym.physics.thermal.advance_temperatures`, the ratchet, the entrained-air bulk
modulus of :func:`piezohyd_gym.physics.fluid.bulk_modulus` with per-row ``(a, b)``), so the
fused and the functional step agree bit for bit (``tests/test_env_thermal.py``).
"""

from __future__ import annotations

from numba import njit

from piezohyd_gym.physics.model import P1

assert P1 + 1 == 3  # P2 follows P1 in the state

#: slots of the constant vector ``c`` of :func:`thermal_rows`
K_LOSS, DT, PHI00, PHI01, PHI10, PHI11, GL0, GL1, GA0, GA1, ALPHA, ATM, PREF, PMIN = range(14)
N_C = 14


@njit(cache=True)
def thermal_rows(v_from, v_to, pts, cnt, dirn, theta, tmin, tinit, pend, x, bulk_a, bulk_b, c):
    """Advance every row's temperature over a step ``v_from -> v_to`` [V]; write the pressure
    rises [Pa] of P1 and P2 at the state ``x`` (N, 6) into ``pend`` (N, 2)."""
    n = v_from.shape[0]
    depth = pts.shape[1]
    k = c[K_LOSS]
    for i in range(n):
        v0 = v_from[i]
        v1 = v_to[i]
        dv = v1 - v0
        d_new = 1.0 if dv > 0.0 else (-1.0 if dv < 0.0 else 0.0)
        m = cnt[i]
        if d_new != 0.0 and dirn[i] != 0.0 and d_new != dirn[i]:  # a reversal at v0
            if m == depth:  # forget the oldest point
                for j in range(depth - 1):
                    pts[i, j] = pts[i, j + 1]
                m -= 1
            pts[i, m] = v0
            m += 1
        energy = 0.0
        pos = v0
        while m >= 2 and d_new != 0.0:
            prev = pts[i, m - 2]
            if not d_new * (v1 - prev) > 0.0:
                break
            if m >= 3:  # a closed minor loop
                origin = pts[i, m - 1]
                energy = energy + k * ((prev - origin) ** 2 - (pos - origin) ** 2)
                pos = prev
                m -= 2
            else:  # past the starting point
                pts[i, 0] = pts[i, 1]
                m = 1
        origin = pts[i, m - 1]
        energy = energy + k * ((v1 - origin) ** 2 - (pos - origin) ** 2)
        cnt[i] = m
        if d_new != 0.0:
            dirn[i] = d_new
        power = energy / c[DT]
        ts, tb, ta = theta[i, 0], theta[i, 1], tinit[i]
        ns = ts * c[PHI00] + tb * c[PHI01] + power * c[GL0] + ta * c[GA0]
        nb = ts * c[PHI10] + tb * c[PHI11] + power * c[GL1] + ta * c[GA1]
        exp_old = tb - tmin[i]
        t_min = tmin[i] if tmin[i] <= nb else nb  # np.minimum (no NaN here: finite inputs)
        d_exp = (nb - t_min) - exp_old
        theta[i, 0] = ns
        theta[i, 1] = nb
        tmin[i] = t_min
        for col in range(2):
            pa = x[i, P1 + col] + c[ATM]
            if pa < c[PMIN]:  # np.maximum (NaN stays NaN)
                pa = c[PMIN]
            r = c[PREF] / pa
            beta = 1.0 / (bulk_a[i] + bulk_b[i] * r * r)
            pend[i, col] = beta * c[ALPHA] * d_exp
