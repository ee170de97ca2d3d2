"""Time integrators for the stiff actuator ODE, batched over actuators.

Over one step of length ``h`` the stack force is linear in time, from ``force0`` at the
start to ``force1`` at the end (first-order hold of the voltage samples: a ramp, as a
slew-limited amplifier produces).  All methods are *linearly implicit*: one Jacobian and
one (scaled, pivoted) LU solve per stage, no Newton iteration.

* ``"trbdf2"`` (default) -- TR-BDF2 (Bank et al. 1985; Hosea and Shampine 1996),
  ``gamma = 2 - sqrt(2)``: a trapezoidal stage to ``t + gamma h`` then a BDF2 stage, both
  with the same matrix ``I - (gamma/2) h J``, each solved by one Newton step from an
  explicit predictor (the stiff part of this model is nearly linear, so one step
  suffices; see the accuracy study).  Second order, **L-stable**, and a local error
  constant about 30x smaller than ROS2's on the lightly damped diaphragm mode, which is
  what decides accuracy at the environment's step.
* ``"ros2"`` -- the two-stage Rosenbrock method ROS2 of Verwer, Spee, Blom and
  Hundsdorfer (SIAM J. Sci. Comput. 20, 1999), ``gamma = 1 + 1/sqrt(2)``: second order
  (also with an inexact Jacobian, it is a W-method) and **L-stable**, so the very fast
  fluid and stack modes are damped, not rung, at large steps.  The input's time
  derivative enters exactly (ROS2 applied to the autonomous system with time as a state).
* ``"crank_nicolson"`` -- the paper's eq. 21, ``x+ = (I - h/2 A)^-1 [(I + h/2 A) x + h B u]``
  with ``A`` frozen at the old state, i.e. ``x+ = x + (I - h/2 J)^-1 h f(x, u_mid)``.
  Second order, A-stable but not L-stable: fast modes ring (amplification -> -1).
* ``"backward_euler"`` -- linearly implicit Euler, first order, L-stable.
"""

from __future__ import annotations

import numpy as np

from piezohyd_gym.physics.choices import METHOD
from piezohyd_gym.physics.model import NX, NX_INERTANCE, V1, OperatingPoint, Plant, rhs, rhs_jac

__all__ = ["METHODS", "step", "STATE_SCALE", "NOZZLE_FLOW_SCALE", "state_scale"]

#: the integrator names, from the one table :data:`piezohyd_gym.physics.choices.METHOD`
METHODS = METHOD.values
TRBDF2_GAMMA = 2.0 - np.sqrt(2.0)
GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
#: typical magnitudes of the states, used to scale the linear solves (the paper's 6 states;
#: physics/compiled/pack.py packs exactly these)
STATE_SCALE = np.array([1e-5, 1e-2, 1e5, 1e5, 1e-3, 1.0])
#: [kg/s] typical nozzle mass flow, the 7th state's scale (nozzle_inertance = "slug"): the
#: piston at 1e-2 m/s pushes rho A_pi v1 = 1.2e-2 kg/s
NOZZLE_FLOW_SCALE = 1e-2

_SCALES = {NX: STATE_SCALE, NX_INERTANCE: np.append(STATE_SCALE, NOZZLE_FLOW_SCALE)}
_EYES = {n: np.eye(n) for n in _SCALES}


def state_scale(nx: int) -> np.ndarray:
    """The scale vector of a state of ``nx`` entries (``plant.nx``: 6, or 7 with the nozzle flow)."""
    return _SCALES[nx]


def _solver(J: np.ndarray, c: float):
    """Factor ``W = I - c J`` (scaled) once; return a function solving ``W k = b``."""
    nx = J.shape[-1]
    s = _SCALES[nx]
    W = _EYES[nx] - c * J * (s[None, :] / s[:, None])[None]  # D^-1 W D

    # batched LU via solve on the stacked right-hand sides (numpy factors each call; the
    # second stage re-factors -- cheap at 6x6, see `perf` for the chain-structured solver)
    def solve(b: np.ndarray) -> np.ndarray:
        y = np.linalg.solve(W, (b / s)[..., None])[..., 0]
        return y * s

    return solve


def step(
    plant: Plant,
    op: OperatingPoint,
    x: np.ndarray,
    force0: np.ndarray,
    force1: np.ndarray,
    h: float,
    method: str = "trbdf2",
) -> np.ndarray:
    """Advance states ``x`` (N, plant.nx) by ``h`` seconds; the force ramps ``force0 -> force1``."""
    if method == "trbdf2":
        g = TRBDF2_GAMMA
        d = 0.5 * g  # = (1 - g)/(2 - g): both stages share the matrix I - d h J
        fg_force = force0 + g * (force1 - force0)
        f0, J = rhs_jac(plant, op, x, force0)
        solve = _solver(J, d * h)
        # stage 1, trapezoidal rule to t + g h: one Newton step from the Euler predictor
        y = x + g * h * f0
        fy = rhs(plant, op, y, fg_force)
        yg = y - solve(y - x - d * h * (f0 + fy))
        # stage 2, BDF2 through (t, x), (t + g h, yg) to t + h: one Newton step from the
        # linear extrapolation of the two
        a = 1.0 / (g * (2.0 - g))
        b = (1.0 - g) ** 2 / (g * (2.0 - g))
        y = yg + ((1.0 - g) / g) * (yg - x)
        fy = rhs(plant, op, y, force1)
        return y - solve(y - a * yg + b * x - d * h * fy)
    if method == "ros2":
        f0, J = rhs_jac(plant, op, x, force0)
        solve = _solver(J, GAMMA * h)
        ft = np.zeros_like(x)
        ft[:, V1] = (force1 - force0) / (h * plant.m_p)  # d f / d t through the input
        k1 = solve(f0 + GAMMA * h * ft)
        f1, _ = rhs_jac(plant, op, x + h * k1, force1, jacobian=False)
        k2 = solve(f1 - 2.0 * k1 - GAMMA * h * ft)
        return x + h * (1.5 * k1 + 0.5 * k2)
    if method == "crank_nicolson":
        f0, J = rhs_jac(plant, op, x, 0.5 * (force0 + force1))
        return x + h * _solver(J, 0.5 * h)(f0)
    if method == "backward_euler":
        f0, J = rhs_jac(plant, op, x, force1)
        return x + h * _solver(J, h)(f0)
    raise METHOD.error(method)
