"""The nonlinear model pieces the inverse controllers invert: the stack's hysteresis
(:class:`HysteresisModel`, an internal copy of the HEM hysteron state) and the hydraulics'
quasi-static displacement(force; ambient) map (:class:`StaticMap`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from piezohyd_gym.agents.controllers.base import NOMINAL_AMBIENT_PA
from piezohyd_gym.physics.model import get_plant
from piezohyd_gym.physics.params import ActuatorParams
from piezohyd_gym.physics.statics import quasi_static_peaks

__all__ = ["HysteresisModel", "StaticMap"]


# ------------------------------------------------------------------- nonlinear model pieces
class HysteresisModel:
    """The stack's blocked force with its memory: an internal copy of the HEM hysteron state.

    Driven by the applied voltages that the observation reports (``voltage[t]``), the copy
    is the plant's own state (the HEM is a deterministic operator of the voltage history,
    evaluated at the samples), so :meth:`inverse` inverts the *current* minor loop: the
    voltage whose relay update from the present state gives a wanted force.  For the
    linear stack (``stack.model = "linear"``) the force is ``c V`` and the state ``None``.
    """

    def __init__(self, params: ActuatorParams):
        plant = get_plant(params)
        self.hem = plant.hem
        self.p0 = plant.hem_p0
        self.layer_m = params.stack.layer_thickness_m
        self.force_per_volt = params.stack.force_per_volt

    def initial(self, n: int) -> np.ndarray | None:
        """The poled rest state of ``n`` stacks (0 V)."""
        return None if self.hem is None else self.hem.poled_state(n)

    def force(self, voltage_v: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(force [N], new state) after the voltage moves (monotonically) to ``voltage_v``."""
        v = np.asarray(voltage_v, float)
        if self.hem is None:
            return self.force_per_volt * v, None
        e = v / self.layer_m
        s = self.hem.relay_target(e, state)
        return self.hem.force(e, s, self.p0), s

    def inverse(
        self,
        force_n: np.ndarray,
        state: np.ndarray | None,
        v_lo: np.ndarray,
        v_hi: np.ndarray,
        tol_n: float = 0.05,
        max_iter: int = 40,
    ) -> np.ndarray:
        """Voltage in ``[v_lo, v_hi]`` whose force from ``state`` is ``force_n`` (clamped to the bracket).

        The force is continuous and non-decreasing in the voltage (a Preisach operator), so
        the Illinois variant of regula falsi on the bracket converges (a few iterations:
        the force is nearly linear where no hysteron switches).
        """
        F = np.asarray(force_n, float)
        lo = np.array(v_lo, float, copy=True)
        hi = np.array(v_hi, float, copy=True)
        if self.hem is None:
            return np.clip(F / self.force_per_volt, lo, hi)
        flo = self.force(lo, state)[0] - F
        fhi = self.force(hi, state)[0] - F
        out = np.where(flo >= 0, lo, np.where(fhi <= 0, hi, np.nan))
        act = np.isnan(out)
        if not act.any():
            return out
        idx = np.flatnonzero(act)
        s = state[idx]
        lo, hi, flo, fhi, Fi = lo[idx], hi[idx], flo[idx], fhi[idx], F[idx]
        side = np.zeros(idx.size)
        v = 0.5 * (lo + hi)
        for _ in range(max_iter):
            v = hi - fhi * (hi - lo) / np.where(fhi - flo > 0, fhi - flo, 1.0)
            v = np.clip(v, lo, hi)
            fv = self.force(v, s)[0] - Fi
            if np.all(np.abs(fv) < tol_n):
                break
            up = fv > 0  # root below v
            hi = np.where(up, v, hi)
            fhi = np.where(up, fv, fhi)
            lo = np.where(up, lo, v)
            flo = np.where(up, flo, fv)
            # Illinois: halve the stale end's residual when the same end is kept twice
            flo = np.where(up & (side > 0), 0.5 * flo, flo)
            fhi = np.where(~up & (side < 0), 0.5 * fhi, fhi)
            side = np.where(up, 1.0, -1.0)
        out[idx] = v
        return out


@dataclass(frozen=True)
class StaticMap:
    """Quasi-static diaphragm displacement ``x(F; P0)`` [m] under stack force ``F`` on a grid of
    ambient pressures ``P0`` (:func:`piezohyd_gym.physics.statics.quasi_static_peaks`, the
    hydraulics' stable branch), and its inverses in ``F`` and in ``P0``.

    ``disp[a, f]`` increases in ``f`` (force) and in ``a`` (ambient: the entrained-air
    bulk modulus stiffens the oil as the absolute pressure rises).  Lookups interpolate
    linearly and clamp to the grid.
    """

    forces_n: np.ndarray  # (F,) uniform
    ambients_pa: np.ndarray  # (A,) increasing
    disp_m: np.ndarray  # (A, F)

    @classmethod
    def from_params(
        cls,
        params: ActuatorParams,
        ambients_pa: Sequence[float] = (NOMINAL_AMBIENT_PA,),
        f_max_n: float = 20e3,
        n_forces: int = 801,
    ) -> StaticMap:
        return _static_map(params, tuple(float(a) for a in ambients_pa), float(f_max_n), int(n_forces))

    def _amb_rows(self, ambient: np.ndarray) -> np.ndarray:
        """``x(F; P0)`` at each row's ambient (N, F)."""
        a = self.ambients_pa
        if a.size == 1:
            return np.broadcast_to(self.disp_m[0], (np.size(ambient), self.forces_n.size))
        amb = np.clip(np.asarray(ambient, float), a[0], a[-1])
        j = np.clip(np.searchsorted(a, amb, side="right") - 1, 0, a.size - 2)
        w = ((amb - a[j]) / (a[j + 1] - a[j]))[:, None]
        return (1 - w) * self.disp_m[j] + w * self.disp_m[j + 1]

    def _force_cols(self, force: np.ndarray) -> np.ndarray:
        """``x(F; P0)`` at each row's force for every grid ambient (N, A)."""
        f = self.forces_n
        u = np.clip((np.asarray(force, float) - f[0]) / (f[1] - f[0]), 0.0, f.size - 1.000001)
        i = u.astype(int)
        w = u - i
        return ((1 - w) * self.disp_m[:, i] + w * self.disp_m[:, i + 1]).T

    def displacement(self, force: np.ndarray, ambient: np.ndarray | float) -> np.ndarray:
        """``x(F; P0)`` [m] per row."""
        force = np.asarray(force, float)
        amb = np.broadcast_to(np.asarray(ambient, float), force.shape)
        cols = self._force_cols(force)  # (N, A)
        a = self.ambients_pa
        if a.size == 1:
            return cols[:, 0]
        amb_c = np.clip(amb, a[0], a[-1])
        j = np.clip(np.searchsorted(a, amb_c, side="right") - 1, 0, a.size - 2)
        w = (amb_c - a[j]) / (a[j + 1] - a[j])
        r = np.arange(force.size)
        return (1 - w) * cols[r, j] + w * cols[r, j + 1]

    def force_for(self, disp: np.ndarray, ambient: np.ndarray | float) -> np.ndarray:
        """The force [N] whose quasi-static displacement at ``ambient`` is ``disp`` (per row)."""
        disp = np.asarray(disp, float)
        rows = self._amb_rows(np.broadcast_to(np.asarray(ambient, float), disp.shape))
        k = np.clip((rows < disp[:, None]).sum(axis=1), 1, self.forces_n.size - 1)
        r = np.arange(disp.size)
        x0, x1 = rows[r, k - 1], rows[r, k]
        w = np.clip((disp - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
        return self.forces_n[k - 1] + w * (self.forces_n[k] - self.forces_n[k - 1])

    def ambient_for(self, disp: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The ambient pressure [Pa] (clamped to the grid) whose ``x(force; P0)`` is ``disp``."""
        cols = self._force_cols(force)  # (N, A), increasing along A
        a = self.ambients_pa
        disp = np.asarray(disp, float)
        k = np.clip((cols < disp[:, None]).sum(axis=1), 1, a.size - 1)
        r = np.arange(disp.size)
        x0, x1 = cols[r, k - 1], cols[r, k]
        w = np.clip((disp - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
        return a[k - 1] + w * (a[k] - a[k - 1])


@lru_cache(maxsize=8)
def _static_map(params: ActuatorParams, ambients: tuple[float, ...], f_max: float, n_forces: int) -> StaticMap:
    forces = np.linspace(0.0, f_max, n_forces)
    disp = np.array([quasi_static_peaks(params, forces, ambient_pa=a) for a in ambients])
    if not np.all(np.isfinite(disp)):
        raise ValueError("the quasi-static map has no stable branch over the force grid; lower f_max_n")
    disp = np.maximum.accumulate(disp, axis=1)  # guard the inverse against flat numerical wiggles
    return StaticMap(forces_n=forces, ambients_pa=np.array(ambients), disp_m=disp)
