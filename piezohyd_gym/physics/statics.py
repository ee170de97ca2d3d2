"""Quasi-static responses of the actuator: what the calibration, the studies and the
classical controllers need from the model without integrating it in time.

* :func:`stack_loop`, :func:`loop_width` -- the stack's free stroke over a quasi-static
  ``0 -> V -> 0`` cycle (HEM minor loop) and its width;
* :func:`peak_force` -- the stack's blocked force at the peak of a ``0 -> V`` ramp from the
  poled rest state;
* :func:`quasi_static_peaks` -- the diaphragm displacement under a stack force, from the
  quasi-static volume balance of the hydraulics.
"""

from __future__ import annotations

import numpy as np

from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.choices import STACK_MODEL
from piezohyd_gym.physics.model import get_plant, rest_pressure
from piezohyd_gym.physics.params import ActuatorParams
from piezohyd_gym.physics.stack import field_from_voltage, hem_grid

__all__ = ["stack_loop", "loop_width", "peak_force", "rest_point", "quasi_static_peaks"]


def _ascending_dpol(params: ActuatorParams, voltages: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(field [V/m], switched-fraction change) at the peaks of 0 -> V ramps from the poled state."""
    g = hem_grid(params.hysteresis)
    e = field_from_voltage(voltages, params.stack)
    s0 = g.poled_state(len(voltages))
    s1 = g.relay_target(e, s0)
    return e, g.up_fraction(s1) - g.up_fraction(s0)


def stack_loop(params: ActuatorParams, v_max: float = 1000.0, n: int = 41) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free stroke [m] of the stack over one quasi-static ``0 -> v_max -> 0`` cycle.

    Returns (voltage up, stroke up, stroke down at the same voltages).
    """
    g = hem_grid(params.hysteresis)
    h = params.hysteresis
    v = np.linspace(0.0, v_max, n)
    path = np.r_[v, v[::-1][1:]]
    e = field_from_voltage(path, params.stack)
    s = g.poled_state(1)
    p0 = g.rest_polarization()
    out = np.empty(len(path))
    for i, ei in enumerate(e):
        s = g.relay_target(np.array([ei]), s)
        out[i] = g.polarization(np.array([ei]), s)[0] - p0
    stroke = h.force_coeff_n_m2_per_c * out / params.stack.stiffness_n_per_m
    return v, stroke[:n], stroke[n - 1 :][::-1]


def loop_width(params: ActuatorParams, v_max: float = 1000.0) -> float:
    """Largest descending-minus-ascending gap of the 0 -> V_max -> 0 stroke, over the peak [-]."""
    _, up, down = stack_loop(params, v_max)
    if not up[-1] > 0:
        return 0.0
    return float(np.max(down - up) / up[-1])


def peak_force(params: ActuatorParams, voltages: np.ndarray) -> np.ndarray:
    """Stack blocked force [N] at the peak of a 0 -> V ramp from the poled rest state."""
    model = params.stack.model
    if model == "linear":
        return params.stack.force_per_volt * np.asarray(voltages, float)
    if model != "ferroelectric":
        raise STACK_MODEL.error(model)
    h = params.hysteresis
    e, dfrac = _ascending_dpol(params, np.asarray(voltages, float))
    return h.force_coeff_n_m2_per_c * (e * h.inv_eta_f_per_m + 2.0 * h.remanent_polarization_c_per_m2 * dfrac)


# ----------------------------------------------------------------------- hydraulics
def rest_point(params: ActuatorParams, ambient_pa: float = 0.0) -> tuple[float, float]:
    """(diaphragm rest displacement [m], internal rest pressure [Pa]) at ambient ``ambient_pa``.

    The same root as :meth:`Plant.operating_point <piezohyd_gym.physics.model.Plant.operating_point>`
    (same branch, same Newton polish) without building the plant: the calibration calls this
    thousands of times with new parameters, and the plant's HEM grid is not needed here.
    """
    d = params.diaphragm
    amb = float(ambient_pa)
    rest = float(rest_pressure(params.operating, amb))
    net = rest - amb
    if not net >= 0.0:  # inward rest load: the plant's negative branch
        o = get_plant(params).operating_point(amb, n=1)
        return float(o.x2_rest_m[0]), float(o.rest_pa[0])
    xs, ps, instability = dia.rest_branch(d)  # the plant's branch and polish: bit-identical roots
    if net >= instability:
        get_plant(params).operating_point(amb, n=1)  # raises the plant's ValueError (no stable rest)
    x = dia.polish_rest(np.interp(np.array([net]), ps, xs), net, d)
    return float(x[0]), rest


def quasi_static_peaks(
    params: ActuatorParams, forces_n: np.ndarray, ambient_pa: float = 0.0, extra_volume_m3: float = 0.0
) -> np.ndarray:
    """Quasi-static diaphragm displacement from rest [m] under stack forces ``forces_n``.

    Follows the stable branch upward from rest (continuation in the force): if the branch
    folds (snap-through of the free sphere) the displacement jumps to the next branch, as
    the dynamic response does.  ``extra_volume_m3`` [m^3] is oil added to the sealed charge
    at the rest pressure (the oil's thermal expansion behind the check valve,
    :func:`~piezohyd_gym.physics.thermal.thermal_volume`); it must be >= 0 (the grid runs
    upward from rest).
    """
    if not extra_volume_m3 >= 0.0:
        raise ValueError(f"extra_volume_m3 must be >= 0, got {extra_volume_m3!r}")
    d, f = params.diaphragm, params.fluid
    x2r, p_rest = rest_point(params, ambient_pa)
    vol = f.chamber1_volume_m3 + f.chamber2_volume_m3
    A, k = params.stack.piston_area_m2, params.stack.stiffness_n_per_m
    grid = x2r + np.linspace(0.0, 8.0 * d.radius_m, 8001)
    P = ambient_pa + dia.pressure(grid, d)
    comp = fl.compression_integral(p_rest, P, f)
    dvd = dia.volume(grid, d) - dia.volume(x2r, d)
    base = -(P - p_rest) * A * A / k - dvd - (vol + dvd) * comp  # residual without the force term
    out = []
    i_prev = 0
    for F in np.sort(np.asarray(forces_n, float)):
        r = A * F / k + base
        if extra_volume_m3:
            r = r + extra_volume_m3
        neg = np.nonzero(r[i_prev:] <= 0)[0]
        if neg.size == 0:
            out.append(np.nan)
            continue
        i = i_prev + int(neg[0])
        if i == 0:
            out.append(0.0)
            continue
        # linear interpolation between grid points i-1 and i
        x = grid[i - 1] + (grid[i] - grid[i - 1]) * r[i - 1] / (r[i - 1] - r[i])
        out.append(x - x2r)
        i_prev = i - 1
    order = np.argsort(np.asarray(forces_n, float))
    res = np.empty(len(out))
    res[order] = out
    return res
