"""``exp``, ``log`` and ``atan`` in plain arithmetic, so that LLVM can vectorise the loops that
call them.

numba's kernels call libm for ``math.exp`` / ``math.log``; a loop with such a call stays
scalar, and this numba's llvmlite has no SVML (``llvmlite.binding.has_svml`` is False) to
widen it.  The functions here use only ``+ - * /``, ``floor``, ``abs`` and selects:

* :func:`exp_core`: Tang's method, ``x = (32 k + j) ln2 / 32 + r`` with fdlibm's two-part
  ln 2 (the high part has 21 trailing zero bits, so ``n ln2_hi / 32`` is exact), a degree-6
  polynomial for ``exp(r) - 1`` on ``|r| <= ln2 / 64`` and two table reads (``2**(j/32)``
  correctly rounded, ``2**k``), which LLVM turns into gathers;
* :func:`log_core`: ``x = m 2**e`` with ``m`` in ``[1/sqrt 2, sqrt 2)`` by exact scalings
  chosen by comparisons (a range of ``2**+-15``, which the stretches of the model sit well inside), ``log m = 2 atanh z``, ``z = (m - 1) / (m + 1)``, by its series
  to ``z**25`` (``|z| <= 0.172``: truncation < 1e-20), ``+ e ln2`` in two parts;
* :func:`atan_core` on ``[0, 1]`` (the clamped cavity's stretch): two argument reductions
  (by pi/4 and by atan(tan(pi/8))) to ``|w| <= tan(pi/16)`` and the series to ``w**23``.

Each returns ``(value, ok)``; ``ok`` is False outside the range the reduction covers
(``|x| > 700`` for exp, ``x`` outside ``[2**-15, 2**15]`` for log, outside ``[0, 1]`` for
atan, NaN, inf, ``x <= 0``),
where the caller must use libm instead (:func:`exp_`, :func:`log_` do, for scalar code;
the batch kernel fixes such lanes up per lane).  They agree with glibc to 1-2 ulp
(``tests/test_compiled_vmath_vs_libm.py`` measures the worst case over the ranges the model uses).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["exp_core", "log_core", "atan_core", "exp_", "log_", "EXP_MAX", "LOG_MIN", "LOG_MAX"]

LN2_HI = 6.93147180369123816490e-01  # fdlibm ln2_hi: 0x1.62e42feep-1, low 21 bits zero
LN2_LO = 1.90821492927058770002e-10  # fdlibm ln2_lo: ln 2 - LN2_HI
LOG2E = 1.4426950408889634  # 1 / ln 2
SQRT2 = 1.4142135623730951
EXP_MAX = 700.0  # |x| covered by exp_core (2**k with |k| <= 1010 stays normal)
LOG_MIN = 2.0**-15
LOG_MAX = 2.0**15


def _table_exp2_32() -> np.ndarray:
    """2**(j/32), j = 0..31, each correctly rounded (decimal arithmetic at 40 digits)."""
    import decimal

    ctx = decimal.Context(prec=40)
    return np.array([float(ctx.power(decimal.Decimal(2), decimal.Decimal(j) / 32)) for j in range(32)])


def _table_pow2() -> np.ndarray:
    """2**k, k = -1022 .. 1023 (index k + 1022), exact."""
    return np.array([2.0**k for k in range(-1022, 1024)])


#: Tang's tables: 2**(j/32) and the powers of two (numba bakes both in as constants)
EXP2_32 = _table_exp2_32()
POW2 = _table_pow2()
INV_L32 = 32.0 / 0.6931471805599453  # 32 / ln 2
L32_HI = LN2_HI / 32.0  # exact (a power-of-two scaling); n * L32_HI exact for |n| < 2**21
L32_LO = LN2_LO / 32.0


@njit(cache=True, inline="always")
def exp_core(x):
    """(exp(x), ok) in plain arithmetic and two table reads; ok is False for |x| > EXP_MAX
    or NaN.  ``x = (32 k + j) ln2 / 32 + r``, ``|r| <= ln2 / 64``,
    ``exp(x) = 2**k 2**(j/32) (1 + p(r))``, ``p`` the Taylor polynomial of ``exp(r) - 1``
    of degree 6 (truncation < 4e-18)."""
    ok = abs(x) <= EXP_MAX
    xs = x if ok else 0.0
    n = math.floor(xs * INV_L32 + 0.5)
    r = (xs - n * L32_HI) - n * L32_LO
    j = n - 32.0 * math.floor(n * (1.0 / 32.0))  # 0 .. 31
    k = (n - j) * (1.0 / 32.0)
    p = 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r
    t = EXP2_32[int(j)]
    return (t + t * p) * POW2[int(k) + 1022], ok


@njit(cache=True, inline="always")
def log_core(x):
    """(log(x), ok) in plain arithmetic; ok is False outside [LOG_MIN, LOG_MAX] or NaN."""
    ok = (x >= LOG_MIN) & (x <= LOG_MAX)
    m = x if ok else 1.0
    e = 0.0
    # bring m into [1, 2) by exact scalings by 2**8, 2**4, 2**2, 2 (written out: no inner loop)
    b = m >= 256.0
    m = m * 0.00390625 if b else m
    e = e + 8.0 if b else e
    b = m >= 16.0
    m = m * 0.0625 if b else m
    e = e + 4.0 if b else e
    b = m >= 4.0
    m = m * 0.25 if b else m
    e = e + 2.0 if b else e
    b = m >= 2.0
    m = m * 0.5 if b else m
    e = e + 1.0 if b else e
    b = m < 0.0078125
    m = m * 256.0 if b else m
    e = e - 8.0 if b else e
    b = m < 0.125
    m = m * 16.0 if b else m
    e = e - 4.0 if b else e
    b = m < 0.5
    m = m * 4.0 if b else m
    e = e - 2.0 if b else e
    b = m < 1.0
    m = m * 2.0 if b else m
    e = e - 1.0 if b else e
    hi = m > SQRT2
    m = m * 0.5 if hi else m
    e = e + 1.0 if hi else e
    z = (m - 1.0) / (m + 1.0)
    s = z * z
    q = 1.0 / 25.0
    q = q * s + 1.0 / 23.0
    q = q * s + 1.0 / 21.0
    q = q * s + 1.0 / 19.0
    q = q * s + 1.0 / 17.0
    q = q * s + 1.0 / 15.0
    q = q * s + 1.0 / 13.0
    q = q * s + 1.0 / 11.0
    q = q * s + 1.0 / 9.0
    q = q * s + 1.0 / 7.0
    q = q * s + 1.0 / 5.0
    q = q * s + 1.0 / 3.0
    z2 = z + z
    lm = z2 + z2 * (s * q)
    return e * LN2_HI + (lm + e * LN2_LO), ok


@njit(cache=True, inline="always")
def exp_(x):
    """exp(x): :func:`exp_core`, libm outside its range (the same number the batch kernel's
    per-lane fix-up computes)."""
    v, ok = exp_core(x)
    return v if ok else math.exp(x)


@njit(cache=True, inline="always")
def log_(x):
    """log(x): :func:`log_core`, libm outside its range."""
    v, ok = log_core(x)
    return v if ok else math.log(x)


# ------------------------------------------------------------------------------ atan
ATAN_T8 = 0.41421356237309503  # tan(pi/8) (rounded)
ATAN_OF_T8 = 0.39269908169872414  # atan(ATAN_T8)
ATAN_T16 = 0.198912367379658  # tan(pi/16)
PI_4 = 0.7853981633974483


@njit(cache=True, inline="always")
def atan_core(u):
    """(atan(u), ok) for u in [0, 1] in plain arithmetic; ok is False outside (or NaN).

    ``atan u = pi/4 + atan((u - 1) / (u + 1))`` above tan(pi/8), then ``atan a =
    atan(t8) + atan((a - t8) / (1 + a t8))`` above tan(pi/16) (``t8`` the rounded tan(pi/8),
    with its own atan), and the series of ``atan w`` for ``|w| <= tan(pi/16)`` to ``w**23``
    (truncation < 2e-19 relative)."""
    ok = (u >= 0.0) & (u <= 1.0)
    uu = u if ok else 0.0
    hi = uu > ATAN_T8
    v = (uu - 1.0) / (uu + 1.0) if hi else uu
    base = PI_4 if hi else 0.0
    a = abs(v)
    mid = a > ATAN_T16
    w = (a - ATAN_T8) / (1.0 + a * ATAN_T8) if mid else a
    base2 = ATAN_OF_T8 if mid else 0.0
    s = w * w
    q = -1.0 / 23.0
    q = q * s + 1.0 / 21.0
    q = q * s - 1.0 / 19.0
    q = q * s + 1.0 / 17.0
    q = q * s - 1.0 / 15.0
    q = q * s + 1.0 / 13.0
    q = q * s - 1.0 / 11.0
    q = q * s + 1.0 / 9.0
    q = q * s - 1.0 / 7.0
    q = q * s + 1.0 / 5.0
    q = q * s - 1.0 / 3.0
    t = base2 + (w + w * (s * q))
    r = base - t if v < 0.0 else base + t
    return r, ok
