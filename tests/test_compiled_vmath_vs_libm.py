"""vmath's exp and log (plain arithmetic, vectorisable) against libm."""

from __future__ import annotations

import decimal
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("numba")

from numba import njit  # noqa: E402

from piezohyd_gym.physics.compiled import vmath


def _lanes(core):
    """A compiled loop of ``core`` over an array (the loop shape the batch kernel vectorises):
    values into ``out``, the in-range flags into ``ok``."""

    @njit(error_model="numpy")
    def run(x, out, ok):
        for i in range(x.shape[0]):
            v, o = core(x[i])
            out[i] = v
            ok[i] = o

    return run


_exp_all = _lanes(vmath.exp_core)
_log_all = _lanes(vmath.log_core)
_atan_all = _lanes(vmath.atan_core)


@njit
def _exp_scalar(x):
    return vmath.exp_(x)


@njit
def _log_scalar(x):
    return vmath.log_(x)


def _ulps(a, ref):
    return np.abs(a - ref) / np.spacing(np.abs(ref))


def _run(fn, x):
    out = np.empty_like(x)
    ok = np.empty(x.shape, dtype=np.bool_)
    fn(x, out, ok)
    return out, ok


@pytest.mark.parametrize("lo,hi", [(-20.0, 20.0), (-700.0, 700.0), (-1e-3, 1e-3), (-1e-12, 1e-12)])
def test_exp_within_one_ulp_of_libm(lo, hi):
    x = np.random.default_rng(0).uniform(lo, hi, 200_000)
    out, ok = _run(_exp_all, x)
    assert ok.all()
    ref = np.array([math.exp(v) for v in x])
    assert _ulps(out, ref).max() <= 1.0


@pytest.mark.parametrize("lo,hi", [(0.2, 5.0), (1.0 - 1e-6, 1.0 + 1e-6), (2.0**-15, 2.0**-10), (1e3, 2.0**15)])
def test_log_within_two_ulp_of_libm(lo, hi):
    x = np.random.default_rng(1).uniform(lo, hi, 200_000)
    out, ok = _run(_log_all, x)
    assert ok.all()
    ref = np.array([math.log(v) for v in x])
    # relative to |log x| (near x = 1 the value is small: count ulps of the result)
    assert _ulps(out, ref).max() <= 2.0


@settings(max_examples=400, deadline=None)
@given(st.floats(min_value=-745.0, max_value=709.0, allow_nan=False))
def test_exp_matches_libm_everywhere(x):
    """Inside the range within an ulp; outside it exp_ is libm's own number."""
    v, ok = _run(_exp_all, np.array([x]))
    assert ok[0] == (abs(x) <= vmath.EXP_MAX)
    ref = math.exp(x)
    got = _exp_scalar(x)
    if not ok[0]:
        assert got == ref
    elif ref != 0.0:
        assert abs(got - ref) <= np.spacing(ref) and got == v[0]


@settings(max_examples=400, deadline=None)
@given(st.floats(min_value=1e-300, max_value=1e300, allow_nan=False))
def test_log_matches_libm_everywhere(x):
    v, ok = _run(_log_all, np.array([x]))
    assert ok[0] == (vmath.LOG_MIN <= x <= vmath.LOG_MAX)
    ref = math.log(x)
    got = _log_scalar(x)
    if not ok[0]:
        assert got == ref
    else:
        assert got == v[0]
        assert abs(got - ref) <= 2.0 * np.spacing(abs(ref)) or ref == 0.0 and got == 0.0


@pytest.mark.parametrize(
    "x,ref",
    [
        (math.nan, math.nan),
        (math.inf, math.inf),
        (-math.inf, 0.0),
        (800.0, math.inf),
        (-800.0, 0.0),
        (705.0, math.exp(705.0)),
    ],
)
def test_exp_outside_its_range_is_flagged_and_left_to_libm(x, ref):
    _, ok = _run(_exp_all, np.array([x]))
    assert not ok[0]
    got = _exp_scalar(x)
    assert (math.isnan(got) and math.isnan(ref)) or got == ref


@pytest.mark.parametrize("x", [math.nan, math.inf, 0.0, 2.0**-16, 2.0**16])
def test_log_outside_its_range_is_flagged_and_left_to_libm(x):
    _, ok = _run(_log_all, np.array([x]))
    assert not ok[0]
    if x > 0.0 or math.isnan(x):
        ref = math.log(x) if x > 0.0 else math.nan
        got = _log_scalar(x)
        assert (math.isnan(got) and math.isnan(ref)) or got == ref


def test_atan_within_two_ulp_of_libm_on_the_unit_interval():
    x = np.concatenate(
        [
            np.random.default_rng(2).uniform(0.0, 1.0, 200_000),
            np.geomspace(1e-12, 1.0, 5000),
            [0.0, 1.0, vmath.ATAN_T8, vmath.ATAN_T16, np.nextafter(vmath.ATAN_T8, 1.0)],
        ]
    )
    out, ok = _run(_atan_all, x)
    assert ok.all()
    ref = np.array([math.atan(v) for v in x])
    nz = ref > 0.0
    assert _ulps(out[nz], ref[nz]).max() <= 2.0
    assert out[~nz].tolist() == [0.0]


@pytest.mark.parametrize("x", [-1e-9, 1.0 + 1e-15, 2.0, math.nan, math.inf])
def test_atan_outside_the_unit_interval_is_flagged(x):
    _, ok = _run(_atan_all, np.array([x]))
    assert not ok[0]


def test_exact_points():
    out, _ = _run(_exp_all, np.array([0.0, -0.0]))
    assert (out == 1.0).all()
    out, _ = _run(_log_all, np.array([1.0, 2.0, 0.5]))
    assert out[0] == 0.0 and out[1] == math.log(2.0) and out[2] == -math.log(2.0)


def test_tables():
    ctx = decimal.Context(prec=50)
    for j, t in enumerate(vmath.EXP2_32):
        exact = ctx.power(decimal.Decimal(2), decimal.Decimal(j) / 32)
        assert abs(decimal.Decimal(t) - exact) <= decimal.Decimal(np.spacing(t)) / 2  # correctly rounded
    k = np.arange(-1022, 1024)
    assert np.array_equal(vmath.POW2, np.ldexp(1.0, k))
    assert (vmath.LN2_HI + vmath.LN2_LO) == math.log(2.0)
    assert float.hex(vmath.LN2_HI).endswith("ee00000p-1")  # 21 trailing zero bits: n * LN2_HI exact
