"""Temperature of the device: the stack's self-heating, the sealed oil's expansion, and the
temperature coefficients of the materials (``[thermal] model = "lumped"``).

Temperatures are offsets ``theta`` [K] from ``[thermal] reference_temperature_k``, the
temperature at which the device was charged with oil and Table 2 was measured.  All
functions are pure and vectorised over rows (arrays of shape (N,)).

**Self-heating** (:func:`loss_energy`, :class:`LossMemory`).  The stack's dielectric loss per cycle of a drive
of peak-to-peak amplitude ``U_pp`` is ``(pi/4) tan(delta) C U_pp^2`` (the datasheet rule
``P = (pi/4) tan(delta) f C U_pp^2`` of PI's actuator tutorial): rate independent, as a
loss factor constant over frequency.  Written per step, a half cycle that travels ``s``
volts from its reversal point ``V_r`` dissipates ``(pi/8) tan(delta) C s^2``, so a
step from ``V_k`` to ``V_k+1`` in the same direction costs
``(pi/8) tan(delta) C ((V_k+1 - V_r)^2 - (V_k - V_r)^2)``; a reversal at ``V_k`` makes it
the new ``V_r``, and passing the reversal point before last closes a minor loop (return-point
memory, the rule of a Preisach operator, as the stack's hysteresis).  A sinusoid and a pulse
train of the same ``U_pp`` both give the datasheet's loss per cycle, and a small loop on top
of a large one adds its own small share.

**Two thermal nodes** (:func:`network`, :func:`advance_temperatures`)::

    C_s theta_s' = P_loss - G_sb (theta_s - theta_b)
    C_b theta_b' = G_sb (theta_s - theta_b) - G_ba (theta_b - theta_a)

the stack ``s`` and the body ``b`` (the oil and the aluminium cylinder head it wets), with
the surroundings at ``theta_a``.  Time constants are seconds to minutes, the env step is
20 us: the update is the exact exponential of the linear network over a step with the
step's mean loss power (:func:`network` precomputes it once per step size).

**The oil's expansion behind the check valve** (:func:`ratchet`, :func:`thermal_volume`).
The bias is held by an accumulator behind a check valve: oil may enter the device, not
leave it.  When the body cools, the oil contracts and the accumulator refills it at the
bias pressure; when it warms, the oil is sealed and its expansion
``(alpha_oil - alpha_housing) V_oil (theta_b - theta_min)`` must be taken up by the
membrane and the oil's compression, ``theta_min`` the coldest body temperature since
charging.  The expansion acts on the hydraulics as a volume source: in each chamber the
pressure rises by ``beta(P) alpha_net d(theta_exp)`` (:func:`pressure_rise`), and at rest
the quasi-static balance of :func:`~piezohyd_gym.physics.statics.quasi_static_peaks` takes
the extra volume.

**Temperature coefficients** (:func:`scaled_params`): the rubber's moduli, the stack's
force coefficient and the coercive fields, each ``x (1 + c theta)`` with the coefficients of
``[thermal]`` (estimates with ranges; docs/design/temperature.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.params import ActuatorParams, ThermalParams

__all__ = [
    "LOSS_MEMORY_DEPTH",
    "LossMemory",
    "loss_energy",
    "mean_loss_power",
    "ThermalNetwork",
    "network",
    "advance_temperatures",
    "ratchet",
    "oil_volume_m3",
    "thermal_volume",
    "pressure_rise",
    "scaled_params",
]


#: reversal points a row remembers (deeper nesting forgets the oldest, a small undercount)
LOSS_MEMORY_DEPTH = 16


@dataclass(frozen=True)
class LossMemory:
    """The reversal points of each row's voltage path (return-point memory), for
    :func:`loss_energy`: ``points`` (N, depth) [V], the first ``count`` of a row in use (the
    last is the start of the current half cycle), and ``direction`` (+1, -1, 0 before the
    first move) of the row's last nonzero step."""

    points: np.ndarray
    count: np.ndarray
    direction: np.ndarray

    @classmethod
    def start(cls, voltage_v, depth: int = LOSS_MEMORY_DEPTH) -> LossMemory:
        """The memory of rows that rest at ``voltage_v`` [V] (N,)."""
        v = np.atleast_1d(np.asarray(voltage_v, float))
        pts = np.zeros((v.shape[0], depth))
        pts[:, 0] = v
        return cls(pts, np.ones(v.shape[0], dtype=np.int64), np.zeros(v.shape[0]))


def loss_energy(tp: ThermalParams, v_from_v, v_to_v, memory: LossMemory) -> tuple[np.ndarray, LossMemory]:
    """Dielectric loss [J] of the voltage steps ``v_from -> v_to`` (N,), and the memory after them.

    A half cycle from its reversal point ``V_r`` to ``V`` has cost ``(pi/8) tan(delta) C
    (V - V_r)^2``; a step that turns back makes ``v_from`` a new reversal point; a step that
    passes the reversal point before last closes that minor loop (both points are
    forgotten and the enclosing half cycle goes on, as in a Preisach operator), so the
    loss of a path is the sum of its loops, each ``(pi/4) tan(delta) C U_pp^2``."""
    v0 = np.asarray(v_from_v, float)
    v1 = np.asarray(v_to_v, float)
    pts = memory.points.copy()
    cnt = memory.count.copy()
    rows = np.arange(v0.shape[0])
    d_new = np.sign(v1 - v0)
    turned = (d_new != 0.0) & (memory.direction != 0.0) & (d_new != memory.direction)
    full = turned & (cnt == pts.shape[1])
    if np.any(full):  # forget the oldest point
        pts[full, :-1] = pts[full, 1:]
        cnt[full] -= 1
    pts[rows[turned], cnt[turned]] = v0[turned]
    cnt[turned] += 1
    k = 0.125 * math.pi * tp.loss_tangent * tp.stack_capacitance_f
    energy = np.zeros_like(v0)
    pos = v0.copy()  # where each row's step has got to
    while True:
        origin = pts[rows, cnt - 1]
        prev = np.where(cnt >= 2, pts[rows, np.maximum(cnt - 2, 0)], np.nan)
        passes = (cnt >= 2) & (d_new * (v1 - prev) > 0.0) & (d_new != 0.0)
        if not np.any(passes):
            break
        inner = passes & (cnt >= 3)  # a closed minor loop: up to its start, then the enclosing half cycle
        c = prev
        energy = np.where(inner, energy + k * ((c - origin) ** 2 - (pos - origin) ** 2), energy)
        pos = np.where(inner, c, pos)
        cnt = np.where(inner, cnt - 2, cnt)
        first = passes & (cnt == 2) & ~inner  # past the starting point: it was no reversal
        if np.any(first):
            pts[first, 0] = pts[first, 1]
            cnt = np.where(first, 1, cnt)
    origin = pts[rows, cnt - 1]
    energy = energy + k * ((v1 - origin) ** 2 - (pos - origin) ** 2)
    return energy, LossMemory(pts, cnt, np.where(d_new != 0.0, d_new, memory.direction))


def mean_loss_power(tp: ThermalParams, frequency_hz: float, peak_to_peak_v: float) -> float:
    """[W] the datasheet rule ``(pi/4) tan(delta) f C U_pp^2`` for a periodic drive."""
    return 0.25 * math.pi * tp.loss_tangent * frequency_hz * tp.stack_capacitance_f * peak_to_peak_v**2


@dataclass(frozen=True)
class ThermalNetwork:
    """The two-node network discretised exactly over one step ``dt_s``:
    ``theta_next = phi theta + gamma_loss P + gamma_amb theta_a`` (theta = (stack, body))."""

    dt_s: float
    phi: np.ndarray  # (2, 2)
    gamma_loss: np.ndarray  # (2,) [K/W]
    gamma_amb: np.ndarray  # (2,) [-]


def _matrix(tp: ThermalParams) -> np.ndarray:
    cs, cb = tp.stack_heat_capacity_j_per_k, tp.body_heat_capacity_j_per_k
    gsb, gba = tp.stack_body_conductance_w_per_k, tp.body_ambient_conductance_w_per_k
    return np.array([[-gsb / cs, gsb / cs], [gsb / cb, -(gsb + gba) / cb]])


def network(tp: ThermalParams, dt_s: float) -> ThermalNetwork:
    """The exact step of the network over ``dt_s`` [s] (input held over the step)."""
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a finite number > 0, got {dt_s!r}")
    a = _matrix(tp)
    b = np.array(
        [
            [1.0 / tp.stack_heat_capacity_j_per_k, 0.0],
            [0.0, tp.body_ambient_conductance_w_per_k / tp.body_heat_capacity_j_per_k],
        ]
    )
    # augmented exponential: [[A, B], [0, 0]] gives phi and int_0^dt e^(A s) ds B exactly
    m = np.zeros((4, 4))
    m[:2, :2] = a * dt_s
    m[:2, 2:] = b * dt_s
    e = expm(m)
    return ThermalNetwork(float(dt_s), e[:2, :2], e[:2, 2].copy(), e[:2, 3].copy())


def advance_temperatures(net: ThermalNetwork, theta_k: np.ndarray, power_w, theta_ambient_k=0.0) -> np.ndarray:
    """``theta`` (N, 2) [K] one step on, with the loss power ``power_w`` [W] (N,) held over it."""
    th = np.asarray(theta_k, float)
    p = np.asarray(power_w, float)
    ta = np.asarray(theta_ambient_k, float)
    return th @ net.phi.T + p[..., None] * net.gamma_loss + ta[..., None] * net.gamma_amb


def ratchet(theta_body_k, theta_min_k):
    """(expansion temperature [K] >= 0, new coldest temperature [K]) behind the check valve."""
    tb = np.asarray(theta_body_k, float)
    tmin = np.minimum(np.asarray(theta_min_k, float), tb)
    return tb - tmin, tmin


def oil_volume_m3(params: ActuatorParams) -> float:
    """[m^3] the oil charge ``V1 + V20``."""
    return params.fluid.chamber1_volume_m3 + params.fluid.chamber2_volume_m3


def thermal_volume(params: ActuatorParams, theta_expansion_k) -> np.ndarray:
    """[m^3] the sealed oil's expansion over its cavity at the expansion temperature."""
    return params.thermal.net_expansion_per_k * oil_volume_m3(params) * np.asarray(theta_expansion_k, float)


def pressure_rise(params: ActuatorParams, pressure_pa, d_theta_expansion_k, air_fraction=None) -> np.ndarray:
    """[Pa] the rise of a chamber's pressure when its sealed oil warms by ``d_theta_expansion_k``
    (``beta(P) alpha_net d theta``: the volume source over the chamber's own compliance)."""
    beta = fl.bulk_modulus(pressure_pa, params.fluid, air_fraction)
    return beta * params.thermal.net_expansion_per_k * np.asarray(d_theta_expansion_k, float)


def scaled_params(params: ActuatorParams, theta_k: float) -> ActuatorParams:
    """The parameter set at the uniform temperature offset ``theta_k`` [K]: the Ogden moduli,
    the stack's force coefficient (``a1`` and, for the linear stack, ``d33``) and the coercive
    fields (``E_c`` and the interaction spread) scaled by ``1 + c theta``.

    ``ValueError`` names the coefficient if a factor is not positive (far beyond any
    temperature the estimates hold for)."""
    tp = params.thermal
    th = float(theta_k)
    factors = {
        "rubber_modulus_per_k": 1.0 + tp.rubber_modulus_per_k * th,
        "piezo_coefficient_per_k": 1.0 + tp.piezo_coefficient_per_k * th,
        "coercive_field_per_k": 1.0 + tp.coercive_field_per_k * th,
    }
    for key, f in factors.items():
        if not f > 0.0:
            raise ValueError(f"[thermal] {key} = {getattr(tp, key)!r} gives a factor {f:.3g} <= 0 at {th:+g} K")
    if th == 0.0:
        return params
    fm, fp, fc = factors.values()
    d, h, s = params.diaphragm, params.hysteresis, params.stack
    return params.replace(
        diaphragm={"ogden_mu_pa": tuple(m * fm for m in d.ogden_mu_pa)},
        hysteresis={
            "force_coeff_n_m2_per_c": h.force_coeff_n_m2_per_c * fp,
            "coercive_field_v_per_m": h.coercive_field_v_per_m * fc,
            "interaction_spread_v_per_m": h.interaction_spread_v_per_m * fc,
        },
        stack={"d33_m_per_v": s.d33_m_per_v * fp},
    )
