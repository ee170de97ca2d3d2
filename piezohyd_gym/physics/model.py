"""The coupled actuator model: state, right-hand side and Jacobian, batched.

State ``x`` of shape ``(N, 6)``, one row per actuator (index constants below)::

    x1 [m]    piston displacement from the biased rest position (positive compresses oil)
    v1 [m/s]  piston velocity
    P1 [Pa]   cylinder-head pressure (model datum)
    P2 [Pa]   pressure of the fluid element at the diaphragm
    x2 [m]    diaphragm apex displacement from the *unstretched* membrane
    v2 [m/s]  diaphragm velocity

Equations (paper eqs. 1, 4, 8-16; see ``shared/docs/model-notes.md``)::

    m_p x1'' + c_p x1' + k_p x1 = F_act(t) - (P1 - P_rest) A_pi
    P1' = beta(P1) / (rho V1) * (rho A_pi v1 - (P1 - P2)/R_f)
    P2' = beta(P2) / (rho V2(x2)) * ((P1 - P2)/R_f - rho A_eff(x2) v2),  V2 = V20 + V_d(x2)
    m_r x2'' + c_r x2' = A_eff(x2) * ((P2 - P0) - P_el(x2))

``P_rest`` is the internal rest (bias) pressure: the accumulator preload balances it on
the piston, so only its change pushes back.  ``F_act`` is the stack's blocked force
(:mod:`~piezohyd_gym.physics.stack`), an input to this ODE: the stack's polarization depends
on the field only, not on the mechanical state.

Per-actuator operating conditions (ambient pressure, rest pressure, rest position) are in
:class:`OperatingPoint`; everything else is in :class:`Plant`, built once from the
parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import diaphragm as dia
from . import fluid as fl
from .choices import BIAS_MODE, STACK_MODEL
from .params import ActuatorParams, read_params_and_source
from .stack import HEMGrid, hem_grid

__all__ = ["Plant", "get_plant", "load_params", "OperatingPoint", "X1", "V1", "P1", "P2", "X2", "V2", "NX", "rhs", "rhs_jac"]

X1, V1, P1, P2, X2, V2 = range(6)
NX = 6


@dataclass(frozen=True)
class OperatingPoint:
    """Per-actuator conditions, arrays of shape (N,)."""

    ambient_pa: np.ndarray  # [Pa] P0 on the diaphragm's outer face
    rest_pa: np.ndarray  # [Pa] internal rest pressure P_rest
    x2_rest_m: np.ndarray  # [m] diaphragm rest displacement (P_el(x2_rest) = P_rest - P0)

    @property
    def n(self) -> int:
        return int(self.ambient_pa.shape[0])


def rest_pressure(op, ambient_pa: np.ndarray) -> np.ndarray:
    """Internal rest (bias) pressure [Pa] at ambient pressures ``ambient_pa`` (``OperatingParams`` ``op``)."""
    amb = np.asarray(ambient_pa, float)
    return BIAS_MODE.pick(
        op.bias_mode,
        tracks_ambient=lambda: amb + op.bias_pressure_pa,
        absolute=lambda: np.full_like(amb, op.bias_pressure_pa),
    )()


class Plant:
    """Derived constants of one parameter set (immutable after construction)."""

    def __init__(self, params: ActuatorParams):
        self.params = params
        s, f, d = params.stack, params.fluid, params.diaphragm
        self.m_p = s.mass_kg
        self.c_p = s.damping_n_s_per_m
        self.k_p = s.stiffness_n_per_m
        self.a_pi = s.piston_area_m2
        self.rho = f.density_kg_per_m3
        self.v1 = f.chamber1_volume_m3
        self.v20 = f.chamber2_volume_m3
        self.r_f = fl.nozzle_resistance(f, s.piston_area_m2)
        self.m_r = d.mass_kg
        self.c_r = d.damping_n_s_per_m
        self.hem: HEMGrid | None = STACK_MODEL.pick(
            s.model, linear=lambda: None, ferroelectric=lambda: hem_grid(params.hysteresis)
        )()
        self.hem_p0 = self.hem.rest_polarization() if self.hem is not None else 0.0
        # monotone branch of the elastic law from 0 up to its first maximum, for rest solves
        R = d.radius_m
        self._branch_x, self._branch_p, self.instability_pa = dia.rest_branch(d)
        xn = np.linspace(0.0, -0.75 * R, 3001)
        self._neg_x = xn[::-1]
        self._neg_p = dia.pressure(xn, d)[::-1]

    # ------------------------------------------------------------------ operating point
    def diaphragm_rest(self, net_pa: np.ndarray) -> np.ndarray:
        """Diaphragm displacement [m] at which the membrane holds the net pressure ``net_pa``."""
        net = np.asarray(net_pa, float)
        if np.any(net >= self.instability_pa):
            raise ValueError(
                f"net rest pressure on the diaphragm {float(np.max(net)):.4g} Pa is at or above "
                f"the instability pressure {self.instability_pa:.4g} Pa of the membrane: no "
                "stable rest state (lower bias_pressure_pa)"
            )
        if np.any(net <= self._neg_p[0]):
            raise ValueError(
                f"net rest pressure on the diaphragm {float(np.min(net)):.4g} Pa pushes the "
                "membrane inward beyond the model's range (check bias_mode and ambient pressure)"
            )
        x = np.where(
            net >= 0,
            np.interp(net, self._branch_p, self._branch_x),
            np.interp(net, self._neg_p, self._neg_x),
        )
        return dia.polish_rest(x, net, self.params.diaphragm)

    def operating_point(self, ambient_pa: np.ndarray | float, n: int | None = None) -> OperatingPoint:
        """Rest conditions for ambient pressures ``ambient_pa`` (scalar broadcast to ``n``)."""
        amb = np.atleast_1d(np.asarray(ambient_pa, float))
        if n is not None and amb.shape[0] == 1:
            amb = np.full(n, amb[0])
        if amb.ndim != 1 or (n is not None and amb.shape[0] != n):
            raise ValueError(f"ambient_pressure must be a scalar or shape ({n},), got shape {amb.shape}")
        if not np.all(np.isfinite(amb)):
            raise ValueError("ambient_pressure must be finite, got NaN or infinity")
        op = self.params.operating
        rest = rest_pressure(op, amb)
        p_vac = -self.params.fluid.atmospheric_pressure_pa
        if not np.all(rest > p_vac):
            raise ValueError(
                f"the internal rest pressure {float(np.min(rest)):.6g} Pa (bias_pressure_pa "
                f"{op.bias_pressure_pa:.6g} Pa, {op.bias_mode}) is at or below vacuum ({p_vac:.6g} Pa)"
            )
        x2r = self.diaphragm_rest(rest - amb)
        return OperatingPoint(ambient_pa=amb, rest_pa=rest, x2_rest_m=x2r)

    def rest_state(self, op: OperatingPoint) -> np.ndarray:
        """Equilibrium state at zero voltage, shape (N, 6)."""
        x = np.zeros((op.n, NX))
        x[:, P1] = op.rest_pa
        x[:, P2] = op.rest_pa
        x[:, X2] = op.x2_rest_m
        return x


_REST_KEYS = (
    "[operating] bias_pressure_pa, bias_mode and the membrane law "
    "([diaphragm] kinematics, radius_m, thickness_m, ogden_mu_pa, ogden_alpha)"
)


def load_params(name_or_path=None) -> ActuatorParams:
    """Load a parameter set by name (``"calibrated"``, ``"paper"``, ...) or TOML path.

    ``None`` gives the default set, the calibrated one; an :class:`ActuatorParams` is
    returned as it is.  The named sets are package data (``configs/actuator_<name>.toml``
    in the project), read with :mod:`importlib.resources`.  Every key is checked
    (:func:`piezohyd_gym.physics.params.read_params_and_source`), and then the set must have
    a rest state at ambient 0 Pa (this is why the loader lives beside the plant: the
    parameter module imports nothing of the physics).  Anything else raises ``TypeError``
    saying what ``params`` may be.
    """
    if isinstance(name_or_path, ActuatorParams):
        return name_or_path
    params, source = read_params_and_source(name_or_path)
    try:
        get_plant(params).operating_point(0.0, n=1)
    except ValueError as exc:
        op = params.operating
        raise ValueError(
            f"[operating] bias_pressure_pa = {op.bias_pressure_pa!r} ({op.bias_mode}) leaves no rest "
            f"state at ambient pressure 0 Pa in {source}: {exc}; the rest state is set by {_REST_KEYS}"
        ) from None
    return params


@lru_cache(maxsize=16)
def _plant_cached(params: ActuatorParams) -> Plant:
    return Plant(params)


def get_plant(params: ActuatorParams | str | None = None) -> Plant:
    """The :class:`Plant` (derived constants) of a parameter set, cached."""
    if not isinstance(params, ActuatorParams):
        params = load_params(params)
    return _plant_cached(params)


def rhs(plant: Plant, op: OperatingPoint, x: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """Time derivative ``x'`` for state ``x`` (N, 6) and stack force ``force_n`` (N,)."""
    return rhs_jac(plant, op, x, force_n, jacobian=False)[0]


def rhs_jac(
    plant: Plant, op: OperatingPoint, x: np.ndarray, force_n: np.ndarray, jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Right-hand side (N, 6) and, if asked, its Jacobian d f/d x (N, 6, 6).

    ``d f / d F_act`` is constant: ``1/m_p`` in row ``V1`` (used for the input's time
    derivative in the Rosenbrock step).
    """
    pf = plant.params.fluid
    pd = plant.params.diaphragm
    x1, v1, p1, p2, x2, v2 = (x[:, i] for i in range(NX))
    beta1 = fl.bulk_modulus(p1, pf)
    beta2 = fl.bulk_modulus(p2, pf)
    vol2 = plant.v20 + dia.volume(x2, pd)
    aeff = dia.area(x2, pd)
    pel = dia.pressure(x2, pd)
    q_n = (p1 - p2) / plant.r_f  # [kg/s] nozzle mass flow
    in1 = plant.rho * plant.a_pi * v1 - q_n
    in2 = q_n - plant.rho * aeff * v2
    net = p2 - op.ambient_pa - pel

    f = np.empty_like(x)
    f[:, X1] = v1
    f[:, V1] = (force_n - plant.c_p * v1 - plant.k_p * x1 - (p1 - op.rest_pa) * plant.a_pi) / plant.m_p
    f[:, P1] = beta1 * in1 / (plant.rho * plant.v1)
    f[:, P2] = beta2 * in2 / (plant.rho * vol2)
    f[:, X2] = v2
    f[:, V2] = (aeff * net - plant.c_r * v2) / plant.m_r
    if not jacobian:
        return f, None

    n = x.shape[0]
    J = np.zeros((n, NX, NX))
    J[:, X1, V1] = 1.0
    J[:, V1, X1] = -plant.k_p / plant.m_p
    J[:, V1, V1] = -plant.c_p / plant.m_p
    J[:, V1, P1] = -plant.a_pi / plant.m_p
    g1 = beta1 / (plant.rho * plant.v1)
    J[:, P1, V1] = g1 * plant.rho * plant.a_pi
    J[:, P1, P1] = -g1 / plant.r_f + fl.dbulk_modulus(p1, pf) * in1 / (plant.rho * plant.v1)
    J[:, P1, P2] = g1 / plant.r_f
    g2 = beta2 / (plant.rho * vol2)
    J[:, P2, P1] = g2 / plant.r_f
    J[:, P2, P2] = -g2 / plant.r_f + fl.dbulk_modulus(p2, pf) * in2 / (plant.rho * vol2)
    dA = dia.darea(x2, pd)
    J[:, P2, X2] = -g2 * in2 * aeff / vol2 - g2 * plant.rho * dA * v2
    J[:, P2, V2] = -g2 * plant.rho * aeff
    J[:, X2, V2] = 1.0
    J[:, V2, P2] = aeff / plant.m_r
    J[:, V2, X2] = (dA * net - aeff * dia.dpressure(x2, pd)) / plant.m_r
    J[:, V2, V2] = -plant.c_r / plant.m_r
    return f, J
