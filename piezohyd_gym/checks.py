"""Input checks shared by the open-loop API and the environments."""

from __future__ import annotations

import numpy as np

__all__ = ["require_finite"]


def require_finite(a: np.ndarray, what: str) -> None:
    """Raise ``ValueError("<what> contains NaN values")`` (or ``infinite``) unless all finite."""
    if not np.all(np.isfinite(a)):
        kind = "NaN" if np.any(np.isnan(a)) else "infinite"
        raise ValueError(f"{what} contains {kind} values")
