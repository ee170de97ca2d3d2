"""PZT stack: linear piezoelectric and ferroelectric (homogenized energy model) force laws.

The stack enters the piston equation through its *blocked force* ``F_act`` [N]:

* linear (paper eqs. 1, 4): ``F_act = c V`` with ``c = n d33 k_p`` [N/V];
* ferroelectric (paper eq. 5): ``F_act = a1 (P~(E) - P~_0)``, ``E = V n / L`` the layer
  field, ``P~`` the homogenized polarization and ``P~_0`` its value at the poled rest
  state (so that the force is zero at rest).

Homogenized energy model (Smith's framework) in the relay limit: each hysteron has a
coercive field ``E_c`` and an interaction field ``E_I``; its state ``x_plus`` in {0, 1}
switches up when ``E + E_I >= E_c`` and down when ``E + E_I <= -E_c``; its polarization is
``E/eta + P_R (2 x_plus - 1)``.  ``P~`` is the density-weighted average over a
Gauss-Legendre grid (log-normal in ``E_c``, normal in ``E_I``; weights renormalised).
The relay form is a Preisach operator: closed major loop, minor loops, return-point
memory.  With ``kinetic_time_s > 0`` the hysteron fraction relaxes towards the relay
state with that time constant (a first-order stand-in for Smith's thermally activated
switching rates): the loops then widen with rate.

State of the HEM: one switching threshold per coercive node, an array ``(N, n_coercive)``
(see :class:`HEMGrid`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erfc

from piezohyd_gym.physics.params import HysteresisParams, StackParams

__all__ = ["HEMGrid", "hem_grid", "linear_force", "field_from_voltage"]


def field_from_voltage(voltage_v: np.ndarray, stack: StackParams) -> np.ndarray:
    """Layer field E = V / (L/n) [V/m]."""
    return np.asarray(voltage_v, float) / stack.layer_thickness_m


def linear_force(voltage_v: np.ndarray, stack: StackParams) -> np.ndarray:
    """Blocked force of the linear stack, ``c V`` [N]."""
    return stack.force_per_volt * np.asarray(voltage_v, float)


@dataclass(frozen=True)
class HEMGrid:
    """The HEM on a quadrature grid in ``E_c``, integrated exactly along ``E_I``.

    For a fixed coercive field, hysterons that differ only in ``E_I`` have shifted
    thresholds of equal width, so after any field history the switched-up ones are exactly
    those with ``E_I > s``: one threshold ``s(E_c)`` per coercive node is the whole memory
    (a memory curve of the Preisach operator).  Rising field: ``s <- min(s, E_c - E)``;
    falling field: ``s <- max(s, -E_c - E)``.  The up fraction is then the normal tail
    ``Phi(s) = erfc(s / (sqrt(2) b)) / 2`` -- the E_I integral is exact, only ``E_c`` is
    discretised (Gauss-Legendre in ``ln E_c``).  The state array holds ``s`` [V/m].
    """

    coercive: np.ndarray  # [V/m] E_c nodes, shape (M,)
    weight: np.ndarray  # [-] weights in E_c, sum 1, shape (M,)
    params: HysteresisParams

    @property
    def size(self) -> int:
        return int(self.weight.size)

    # -- states ---------------------------------------------------------------------
    def nodes(self, coercive_scale=None) -> np.ndarray:
        """Coercive nodes [V/m]: ``(M,)``, or ``(N, M)`` scaled per row by ``coercive_scale`` (N,)."""
        if coercive_scale is None:
            return self.coercive
        return np.asarray(coercive_scale, float)[:, None] * self.coercive[None, :]

    def poled_state(self, n: int, coercive_scale=None) -> np.ndarray:
        """Thresholds after poling with a large positive field, then removing it: ``s = -E_c``
        (per row ``-scale E_c`` with ``coercive_scale`` (n,))."""
        if coercive_scale is None:
            return np.tile(-self.coercive, (n, 1))
        return -self.nodes(np.broadcast_to(np.asarray(coercive_scale, float), (n,)))

    def relay_target(self, field_v_per_m: np.ndarray, state: np.ndarray, coercive_scale=None) -> np.ndarray:
        """Relay update of the thresholds for the field moving to ``field_v_per_m``
        (coercive fields scaled per row by ``coercive_scale`` (N,), if given)."""
        e = np.asarray(field_v_per_m, float)[:, None]
        ec = self.nodes(coercive_scale)
        s = np.minimum(state, ec - e)  # switch-up of E_I >= E_c - E
        return np.maximum(s, -ec - e)  # switch-down of E_I <= -E_c - E

    def update(self, field_v_per_m: np.ndarray, state: np.ndarray, dt: float, coercive_scale=None) -> np.ndarray:
        """New thresholds after the field moved (monotonically) to ``field_v_per_m``."""
        target = self.relay_target(field_v_per_m, state, coercive_scale)
        tau = self.params.kinetic_time_s
        if tau <= 0.0:
            return target
        return target + (state - target) * np.exp(-dt / tau)

    def up_fraction(self, state: np.ndarray) -> np.ndarray:
        """Switched-up fraction (N,), density-averaged."""
        b = self.params.interaction_spread_v_per_m
        return (0.5 * erfc(state / (np.sqrt(2.0) * b))) @ self.weight

    def polarization(self, field_v_per_m: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Homogenized polarization P~ [C/m^2], shape (N,)."""
        p = self.params
        return np.asarray(field_v_per_m, float) * p.inv_eta_f_per_m + p.remanent_polarization_c_per_m2 * (
            2.0 * self.up_fraction(state) - 1.0
        )

    def force(self, field_v_per_m: np.ndarray, state: np.ndarray, p0) -> np.ndarray:
        """Blocked force a1 (P~ - P~_0) [N] (``p0`` [C/m^2] a scalar or per row (N,))."""
        return self.params.force_coeff_n_m2_per_c * (self.polarization(field_v_per_m, state) - p0)

    def rest_polarization(self) -> float:
        return float(self.polarization(np.zeros(1), self.poled_state(1))[0])


def hem_grid(p: HysteresisParams) -> HEMGrid:
    """Build the Gauss-Legendre grid in ``E_c`` of a parameter set.

    Nodes in ``ln E_c`` over ``ln E_c_mean +- 8c`` (the density is Gaussian in ``ln E_c``
    with standard deviation ``sqrt(2) c``); weight ``nu(E_c) E_c`` (``nu`` is a density in
    ``E_c``), renormalised to sum to one.
    """
    c = p.lognormal_spread
    xc, wc = np.polynomial.legendre.leggauss(p.n_coercive)
    mid = np.log(p.coercive_field_v_per_m)
    ln_ec = 8.0 * c * xc + mid
    ec = np.exp(ln_ec)
    w = wc * np.exp(-(((ln_ec - mid) / (2.0 * c)) ** 2)) * ec
    return HEMGrid(coercive=ec, weight=w / w.sum(), params=p)
