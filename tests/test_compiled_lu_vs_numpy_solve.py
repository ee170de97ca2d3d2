"""The 6x6 pivoted LU of physics/compiled/actuator.py (_factor/_solve) against numpy.linalg.solve:
the partial-pivoting solution of (I - cc J) t = b, on the plant's Jacobians and on random
matrices with the same nonzero pattern."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from piezohyd_gym.physics.compiled import actuator  # noqa: E402
from piezohyd_gym.physics.compiled.pack import pack  # noqa: E402
from piezohyd_gym.physics.core import initial_state  # noqa: E402
from piezohyd_gym.physics.integrators import STATE_SCALE  # noqa: E402
from piezohyd_gym.physics.model import Plant, load_params, rhs_jac  # noqa: E402

# the nonzeros of rhs_jac: the diagonal and the near chain X1<->V1, V1<->P1, P1<->P2, P2<->X2/V2, X2<->V2
PATTERN = np.eye(6, dtype=bool)
for _i, _j in ((0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2), (3, 4), (3, 5), (4, 5), (5, 3), (5, 4)):
    PATTERN[_i, _j] = True


def _plant_jacobians(kinematics: str, n: int, seed: int):
    """(n, 6, 6) Jacobians of rhs_jac at random states around rest (+ actuator._rhs's)."""
    bias = 406e3 if kinematics == "clamped_cavity" else 200e3
    plant = Plant(load_params().replace(diaphragm={"kinematics": kinematics}, operating={"bias_pressure_pa": bias}))
    rng = np.random.default_rng(seed)
    op = plant.operating_point(rng.uniform(0.0, 690e3, n), n=n)
    x = initial_state(plant, op).x.copy()
    x += rng.normal(size=x.shape) * STATE_SCALE * np.array([0.5, 0.5, 3.0, 3.0, 0.5, 0.5])
    force = rng.uniform(0.0, 3e3, n)
    _, J = rhs_jac(plant, op, x, force)
    pk = pack(plant)
    Jf = np.empty((n, 6, 6))
    f = np.empty(6)
    for k in range(n):
        actuator._rhs(pk.c, pk.ogden, pk.kinematics, x[k], force[k], op.ambient_pa[k], op.rest_pa[k], f, Jf[k], True)
    return J, Jf, pk


def _numpy_scaled(J, cc, pk, b):
    """numpy.linalg.solve of (I - cc J) t = b in the state scaling (as the kernels solve it:
    the unscaled matrix spans ~20 decades and LAPACK's own pivoting on it is less accurate)
    and the condition number of the scaled matrix."""
    s = pk.scale
    Ws = np.eye(6) - cc * J * pk.ratio  # = D^-1 (I - cc J) D
    return s * np.linalg.solve(Ws, b / s), np.linalg.cond(Ws)


def _solve(J, cc, pk, b):
    W = np.empty((6, 6))
    piv = np.empty(6, np.int64)
    assert actuator._factor(J, cc, pk.ratio, W, piv)
    t = np.empty(6)
    actuator._solve(W, piv, pk.scale, b, t)
    return t, piv.copy()


@pytest.mark.parametrize("kinematics", ["clamped_cavity", "free_sphere"])
def test_jacobian_pattern(kinematics):
    """rhs_jac and actuator._rhs have no nonzero outside the pattern the random matrices below use."""
    J, Jf, _ = _plant_jacobians(kinematics, 200, 0)
    for jac in (J, Jf):
        assert not np.any(jac[:, ~PATTERN]), np.argwhere(np.any(jac != 0, axis=0) & ~PATTERN)
        assert np.all(np.any(jac[:, PATTERN & ~np.eye(6, dtype=bool)] != 0, axis=0))


@pytest.mark.parametrize("kinematics", ["clamped_cavity", "free_sphere"])
def test_solve_matches_numpy(kinematics):
    J, _, pk = _plant_jacobians(kinematics, 300, 1)
    rng = np.random.default_rng(2)
    seen = set()
    for k in range(J.shape[0]):
        cc = 10.0 ** rng.uniform(-8, -3.5)  # the env's TRD h ~ 3e-6 and far beyond both ways
        b = rng.normal(size=6) * STATE_SCALE / 1e-5
        t, piv = _solve(J[k], cc, pk, b)
        ref, cond = _numpy_scaled(J[k], cc, pk, b)
        err = np.max(np.abs(t - ref) / STATE_SCALE) / np.max(np.abs(ref) / STATE_SCALE)
        assert err < 1e-12, (k, cc, err, cond)
        seen.add(tuple(piv))
    assert len(seen) >= 3, seen  # the pivoting took several row-exchange paths


def test_random_pattern_matrices():
    """Random matrices on the pattern, signs and magnitudes arbitrary (every pivot path)."""
    rng = np.random.default_rng(3)
    pk = pack(Plant(load_params()))
    for _ in range(2000):
        J = np.zeros((6, 6))
        J[PATTERN] = rng.normal(size=PATTERN.sum()) * 10.0 ** rng.uniform(-3, 3, PATTERN.sum())
        J /= pk.ratio  # so that the scaled matrix has those entries
        cc = 1.0
        b = rng.normal(size=6)
        t, piv = _solve(J, cc, pk, b)
        ref, cond = _numpy_scaled(J, cc, pk, b)
        err = np.max(np.abs(t - ref) / STATE_SCALE) / np.max(np.abs(ref) / STATE_SCALE)
        assert err < 1e-14 * max(cond, 1.0), (err, cond)


def test_singular_matrix_is_reported():
    pk = pack(Plant(load_params()))
    J = np.zeros((6, 6))
    J[0, 0] = 1.0  # I - J has a zero row 0 (and column 0)
    W = np.empty((6, 6))
    piv = np.empty(6, np.int64)
    assert not actuator._factor(J / pk.ratio, 1.0, pk.ratio, W, piv)
