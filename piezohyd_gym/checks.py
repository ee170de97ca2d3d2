"""Input checks shared by the open-loop API and the environments."""

from __future__ import annotations

from typing import Any

import numpy as np

from piezohyd_gym._fields import is_number

__all__ = ["require_finite", "real_array"]


def real_array(value: Any) -> np.ndarray | None:
    """``value`` as a float64 array if it holds only real numbers, else ``None``.

    Real numbers: Python and NumPy ints and floats, and (nested) sequences and arrays of
    them, converted as ``np.asarray(value, dtype=float)`` converts them.  ``None`` for a
    string (also ``"1.5"``), bytes, a bool, a complex number (NumPy's conversion would drop
    the imaginary part with only a warning), ``None`` (it would become NaN), other objects,
    a ragged nesting and a masked array (its mask would be dropped): the caller names the
    argument in its error.
    """
    if value is None or isinstance(value, (str, bytes, np.ma.MaskedArray)):
        return None
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # a ragged nesting and the like
        return None
    kind = raw.dtype.kind
    if kind in "fiu":
        return raw.astype(float, copy=False)
    if kind == "O" and all(is_number(x) for x in raw.flat):  # e.g. ints beyond int64
        return raw.astype(float)
    return None


def require_finite(a: np.ndarray, what: str) -> None:
    """Raise ``ValueError("<what> contains NaN values")`` (or ``infinite``) unless all finite."""
    if not np.all(np.isfinite(a)):
        kind = "NaN" if np.any(np.isnan(a)) else "infinite"
        raise ValueError(f"{what} contains {kind} values")
