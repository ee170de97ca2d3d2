"""The batched actuator core shared by :func:`simulate` and both environments.

A :class:`CoreState` holds N actuators: the ODE state, the hysteron state of the stack,
the applied voltage and the stack force at the last sample.  :func:`advance` moves every
actuator one sample ``dt`` forward to new voltages, in ``substeps`` integrator steps:

1. the stack force at the new sample is evaluated (linear law, or the HEM relay update
   for the field moving monotonically from the old to the new sample);
2. the force is interpolated linearly over the sample (first-order hold) and the ODE is
   integrated with the chosen method (:mod:`~piezohyd_gym.physics.integrators`).

Pure functions: nothing is modified in place, a new state is returned.

Backends: the NumPy code here is the reference; :mod:`~piezohyd_gym.physics.fast` is a
compiled (numba) version of the same numerics (they differ by rounding only, ~1e-10
relative).  The module default :data:`BACKEND` is ``"auto"`` (numba if it is installed, else NumPy), overridden by the
environment variable ``PIEZOHYD_BACKEND=numpy|numba|auto`` at import and per call by
``advance(..., backend="numpy")``.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass

import numpy as np

from .integrators import METHODS, step
from .model import OperatingPoint, Plant
from .stack import field_from_voltage, linear_force

__all__ = ["CoreState", "initial_state", "advance", "stack_force", "BACKEND", "BACKENDS", "resolve_backend"]

BACKENDS = ("auto", "numpy", "numba")
#: module default backend; "auto" = numba when importable, else numpy
BACKEND = os.environ.get("PIEZOHYD_BACKEND", "auto").strip().lower() or "auto"
if BACKEND not in BACKENDS:
    raise ValueError(f"PIEZOHYD_BACKEND must be one of {BACKENDS}, got {BACKEND!r}")
try:
    _HAVE_NUMBA = importlib.util.find_spec("numba") is not None
except (ImportError, ValueError):  # pragma: no cover - broken installation
    _HAVE_NUMBA = False
_fast = None  # piezohyd_gym.physics.fast, imported on first use (numba start-up ~0.5 s)


def resolve_backend(backend: str | None = None) -> str:
    """The backend a call with ``backend`` uses: ``"numpy"`` or ``"numba"``."""
    b = BACKEND if backend is None else backend
    if b == "auto":
        return "numba" if _HAVE_NUMBA else "numpy"
    if b == "numba":
        if not _HAVE_NUMBA:
            raise ImportError("backend 'numba' requested but numba is not installed (pip install numba)")
        return b
    if b == "numpy":
        return b
    raise ValueError(f"unknown backend {b!r}; choose one of {BACKENDS}")


def _fast_module(strict: bool):
    """The fast module, or None (``strict=False``) if numba is there but fails to import."""
    global _fast, _HAVE_NUMBA
    if _fast is None:
        try:
            from . import fast
        except ImportError:
            if strict:
                raise
            _HAVE_NUMBA = False  # "auto" falls back to NumPy from now on
            return None
        _fast = fast
    return _fast


@dataclass(frozen=True)
class CoreState:
    x: np.ndarray  # (N, 6) ODE state, see model.py
    hysterons: np.ndarray | None  # (N, M) hysteron fractions, or None for the linear stack
    voltage_v: np.ndarray  # (N,) [V] voltage at this sample
    force_n: np.ndarray  # (N,) [N] stack blocked force at this sample


def stack_force(
    plant: Plant, voltage_v: np.ndarray, hysterons: np.ndarray | None, dt: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """Stack force at ``voltage_v`` and the updated hysteron state."""
    stack = plant.params.stack
    if plant.hem is None:
        return linear_force(voltage_v, stack), None
    e = field_from_voltage(voltage_v, stack)
    h_new = plant.hem.update(e, hysterons, dt)
    return plant.hem.force(e, h_new, plant.hem_p0), h_new


def initial_state(plant: Plant, op: OperatingPoint) -> CoreState:
    """All N actuators at rest: zero voltage, poled stack, equilibrium pressures."""
    n = op.n
    hyst = plant.hem.poled_state(n) if plant.hem is not None else None
    return CoreState(
        x=plant.rest_state(op), hysterons=hyst, voltage_v=np.zeros(n), force_n=np.zeros(n)
    )


def advance(
    plant: Plant,
    op: OperatingPoint,
    state: CoreState,
    voltage_v: np.ndarray,
    dt: float,
    substeps: int = 1,
    method: str = "trbdf2",
    backend: str | None = None,
) -> CoreState:
    """Advance all actuators by one sample ``dt`` [s] to the new voltages ``voltage_v`` (N,).

    ``backend``: ``"numpy"`` (reference), ``"numba"`` (compiled) or ``"auto"``; ``None``
    uses the module default :data:`BACKEND`.
    """
    if method not in METHODS:
        raise ValueError(f"unknown integrator {method!r}; choose one of {METHODS}")
    if resolve_backend(backend) == "numba":
        v = np.asarray(voltage_v, float)
        x0 = state.x
        fast = _fast_module(strict=(BACKEND if backend is None else backend) == "numba")
        if fast is not None and v.ndim == 1 and x0.ndim == 2 and v.shape[0] == x0.shape[0]:
            x, h_new, f_new = fast.advance_arrays(
                plant, x0, state.hysterons, state.force_n, v, op.ambient_pa, op.rest_pa,
                dt, substeps, method,
            )
            return CoreState(x=x, hysterons=h_new, voltage_v=v, force_n=f_new)
        # other shapes (broadcast voltages): the reference path
    f_new, h_new = stack_force(plant, voltage_v, state.hysterons, dt)
    x = state.x
    h = dt / substeps
    f0 = state.force_n
    for k in range(substeps):
        fa = f0 + (f_new - f0) * (k / substeps)
        fb = f0 + (f_new - f0) * ((k + 1) / substeps)
        x = step(plant, op, x, fa, fb, h, method)
    return CoreState(x=x, hysterons=h_new, voltage_v=np.asarray(voltage_v, float), force_n=f_new)
