"""Parameters of the piezohydraulic actuator model, as frozen dataclasses.

Every quantity is SI; the field name or its comment gives the unit.  A parameter set is
read from a TOML file in ``configs/`` by :func:`piezohyd_gym.load_params` (:func:`piezohyd_gym.physics.model.load_params`); the sections mirror the
physical sub-systems (see ``shared/docs/model-notes.md``):

* ``stack``      -- PZT stack and piston (linear piezoelectric or ferroelectric HEM),
* ``hysteresis`` -- the homogenized energy model (HEM) of the stack,
* ``fluid``      -- two lumped oil chambers, nozzle resistance, bulk modulus law,
* ``diaphragm``  -- Ogden rubber diaphragm and its kinematics,
* ``operating``  -- bias pressure and how it follows the ambient pressure.

Validation.  Every field carries its check (``metadata["spec"]``, next to its default):
type, finiteness and range; the string switches take their allowed values from
:mod:`~piezohyd_gym.physics.choices`.  A bad value raises ``ValueError`` naming the key
with its section, e.g. ``[fluid] chamber1_volume_m3 must be > 0, got -1e-06`` (followed by
``in <file>`` when it came from a file).  Upper bounds marked "sanity bound" are orders of
magnitude beyond any actuator this model describes; they catch typos and unit slips (and
keep the numerics finite), they do not restrict designs.

Parameter files are complete or say what they inherit:

* a missing section or key is an error naming it (``[fluid] chamber1_volume_m3 missing in
  my.toml``) -- there is no silent fallback to the (uncalibrated) dataclass defaults;
* ``extends = "calibrated"`` (a shipped set name, or a ``.toml`` path relative to the file)
  inherits every value the file does not set; ``name`` is never inherited (default
  ``"custom"``);
* an unknown section or key is an error naming it;
* a file's set must have a rest state at ambient pressure 0 Pa (the bias below the
  membrane's instability pressure, see :meth:`~piezohyd_gym.physics.model.Plant.diaphragm_rest`).
  :meth:`ActuatorParams.replace` does not check this (the plant reports it when it is used).

(Over 500 lines on purpose: the six parameter sections, their checks and the TOML reader and
writer are one definition, the parameter file format.)
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from piezohyd_gym._fields import Spec, check_fields, spec_field
from piezohyd_gym.physics import choices as ch
from piezohyd_gym.physics.choices import Choice

__all__ = [
    "StackParams",
    "HysteresisParams",
    "FluidParams",
    "DiaphragmParams",
    "OperatingParams",
    "ThermalParams",
    "ActuatorParams",
    "read_params_and_source",
    "save_params",
    "available_params",
    "CONFIG_PACKAGE",
]

#: the package holding the shipped parameter sets (``configs/`` of the project, package data)
CONFIG_PACKAGE = "piezohyd_gym.configs"


def _shipped_sets() -> dict[str, Any]:
    """``{name: resource}`` of the shipped ``actuator_<name>.toml`` files (importlib.resources)."""
    root = resources.files(CONFIG_PACKAGE)
    return {
        p.name.removeprefix("actuator_").removesuffix(".toml"): p
        for p in root.iterdir()
        if p.name.startswith("actuator_") and p.name.endswith(".toml")
    }


# ============================================================================ field specs
# The checked-field helper shared with the seat and the env config (piezohyd_gym._fields);
# the factories below name the kinds a parameter section uses.
def _positive(default: float, hi: float) -> Any:
    """A number in ``(0, hi]`` (``hi`` a sanity bound)."""
    return spec_field(default, Spec("number", 0.0, hi, lo_open=True))


def _nonneg(default: float, hi: float) -> Any:
    """A number in ``[0, hi]`` (``hi`` a sanity bound)."""
    return spec_field(default, Spec("number", 0.0, hi))


def _number(default: float, lo: float, hi: float) -> Any:
    """A number in ``[lo, hi]`` (sanity bounds)."""
    return spec_field(default, Spec("number", lo, hi))


def _fraction(default: float) -> Any:
    return spec_field(default, Spec("fraction", 0.0, 1.0))


def _integer(default: int, lo: int, hi: int) -> Any:
    return spec_field(default, Spec("integer", lo, hi))


def _numbers(default: tuple[float, ...], bound: float, max_len: int) -> Any:
    """A non-empty list of numbers, each in ``[-bound, bound]`` (a sanity bound)."""
    return spec_field(default, Spec("numbers", -bound, bound, max_len=max_len))


def _choice(c: Choice, default: str) -> Any:
    return spec_field(default, Spec("choice", choice=c))


def _validate(obj: Any) -> None:
    """Check and normalise every field of a section dataclass (in place: frozen setattr)."""
    check_fields(obj, lambda name: f"[{obj.SECTION}] {name}")


# =============================================================================== sections
@dataclass(frozen=True)
class StackParams:
    """PZT stack and piston (paper eqs. 1-5, Table 3)."""

    SECTION: ClassVar[str] = "stack"

    model: str = _choice(ch.STACK_MODEL, "ferroelectric")  # "linear" | "ferroelectric"
    length_m: float = _positive(22e-3, 1.0)  # [m] stack length L
    n_layers: int = _integer(44, 1, 100_000)  # [-] inferred: 0.5 mm layers, 1000 V -> 2 MV/m
    stiffness_n_per_m: float = _positive(1.026e9, 1e13)  # [N/m] k_p
    damping_n_s_per_m: float = _nonneg(1.026e5, 1e10)  # [N s/m] c_p
    mass_kg: float = _positive(58e-3, 1e3)  # [kg] m_p
    d33_m_per_v: float = _positive(525e-12, 1e-6)  # [m/V] effective d33
    piston_area_m2: float = _positive(math.pi * 22.2e-3**2, 1.0)  # [m^2] A_pi (44.4 mm piston)

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def layer_thickness_m(self) -> float:  # [m]
        return self.length_m / self.n_layers

    @property
    def force_per_volt(self) -> float:  # [N/V]  c = n d33 k_p
        return self.n_layers * self.d33_m_per_v * self.stiffness_n_per_m


@dataclass(frozen=True)
class HysteresisParams:
    """Homogenized energy model (relay hysterons) of the stack (paper sec. 4, Table 4).

    Local polarization ``P = E/eta + P_R (2 x_plus - 1)``; a hysteron with coercive field
    ``E_c`` and interaction field ``E_I`` switches up when ``E + E_I >= E_c`` and down when
    ``E + E_I <= -E_c``.  Densities: log-normal in ``E_c`` (median ``coercive_field``,
    spread ``lognormal_spread``), normal in ``E_I`` (std ``interaction_spread``).
    The actuator force is ``force_coeff * (P~(E) - P~(0))`` with ``P~`` the density
    average, so the force is zero at the poled rest state.
    """

    SECTION: ClassVar[str] = "hysteresis"

    coercive_field_v_per_m: float = _positive(1.0e6, 1e9)  # [V/m] median E_c (Table 4)
    interaction_spread_v_per_m: float = _positive(0.8e6, 1e9)  # [V/m] b (Table 4)
    lognormal_spread: float = _positive(0.5, 5.0)  # [-] c (Table 4 prints 5e5; read as 0.5)
    inv_eta_f_per_m: float = _nonneg(1.6e-8, 1e-3)  # [F/m] reversible susceptibility 1/eta
    remanent_polarization_c_per_m2: float = _positive(0.3, 10.0)  # [C/m^2] P_R
    force_coeff_n_m2_per_c: float = _positive(6.2e4, 1e10)  # [N m^2/C] a1 (Table 4; calibrated)
    # [-] Gauss-Legendre points in E_c (E_I is integrated exactly); the bound keeps the grid cheap
    n_coercive: int = _integer(32, 1, 1024)
    kinetic_time_s: float = _nonneg(0.0, 1e3)  # [s] 0 -> rate-independent relay; >0 -> kinetic relaxation

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class FluidParams:
    """Two lumped oil elements joined by the nozzle resistance (paper eqs. 8-15).

    ``nozzle_inertance`` (:data:`~piezohyd_gym.physics.choices.NOZZLE_INERTANCE`):

    * ``"none"`` (default) -- the paper's nozzle: no oil inertia, the mass flow through it is
      algebraic, ``m' = (P1 - P2) / R_f`` (6 states).  The shipped sets and the calibration
      against Table 2 use it; ``orifice_length_m`` is then not read.
    * ``"slug"`` -- the oil slug in the orifice (area ``A_o``, effective length
      ``L = orifice_length_m``) has inertia: the nozzle mass flow is a 7th state,
      ``(L / A_o) dm'/dt = (P1 - P2) - R_f m'`` (volume-flow inertance ``rho L / A_o``,
      :func:`~piezohyd_gym.physics.fluid.nozzle_inertance`).  It adds the oil column's mode
      between the two chamber compliances (README, "Bandwidth").  NumPy reference path only:
      the backend ``"auto"`` runs such a plant on NumPy (one warning), ``"numba"`` refuses it.

    ``orifice_length_m`` is an *effective* length: the bore plus the end corrections plus the
    converging nozzle (a cone of length ``L_c`` from the piston to the orifice has inertance
    ``rho L_c / (pi a_pi a_o)``, i.e. ``L_c a_o / a_pi`` of orifice: 0.47 mm for 10 mm).  The
    paper gives no nozzle length; the default 4 mm is a guess of that sum (a ~2 mm bore,
    2 x 0.85 a_o = 1.8 mm of flanged end corrections, ~0.5 mm of cone) and the middle of the
    2-7 mm the bandwidth study scans (``piezohyd reproduce``).
    """

    SECTION: ClassVar[str] = "fluid"

    density_kg_per_m3: float = _positive(760.0, 1e5)  # [kg/m^3] DC200 0.65 cSt
    viscosity_pa_s: float = _nonneg(4.94e-4, 1e6)  # [Pa s]
    chamber1_volume_m3: float = _positive(3.0e-6, 1.0)  # [m^3] V1, cylinder head (not in paper: calibrated)
    chamber2_volume_m3: float = _positive(1.0e-6, 1.0)  # [m^3] V20, element at the diaphragm (calibrated)
    bulk_modulus_pa: float = _positive(70e6, 1e15)  # [Pa] beta_eff at the reference absolute pressure
    oil_bulk_modulus_pa: float = _positive(1150e6, 1e15)  # [Pa] published pure-oil value
    bulk_modulus_model: str = _choice(ch.BULK_MODULUS_MODEL, "entrained_air")  # "constant" | "entrained_air"
    air_compliance_fraction: float = _fraction(
        0.1
    )  # [-] share of the excess compliance that is free air (README: the argued default)
    reference_abs_pressure_pa: float = _positive(507e3, 1e9)  # [Pa] absolute pressure where beta = bulk_modulus_pa
    atmospheric_pressure_pa: float = _nonneg(101.325e3, 1e8)  # [Pa] offset of the model datum to absolute
    orifice_diameter_m: float = _positive(2.1e-3, 1.0)  # [m] A_o in the nozzle loss
    loss_coefficient: float = _nonneg(0.5, 1e3)  # [-] K_L, sharp corner
    # [m^3/s] flow at which R_f is frozen (nozzle_loss_model "linearized" only; "quadratic" does not read it)
    nominal_flow_m3_per_s: float = _positive(2.0e-5, 1e3)
    # "linearized" (the paper: R_f frozen at Q_nom) | "quadratic" (dP = R_lam m' + K m'|m'|, fluid.py)
    nozzle_loss_model: str = _choice(ch.NOZZLE_LOSS_MODEL, "linearized")
    nozzle_inertance: str = _choice(ch.NOZZLE_INERTANCE, "none")  # "none" (the paper) | "slug" (7th state)
    orifice_length_m: float = _positive(
        4e-3, 1.0
    )  # [m] effective length of the oil slug at A_o (read with "slug", and by the "quadratic" loss's laminar term)

    def __post_init__(self) -> None:
        _validate(self)
        if self.nozzle_loss_model == "quadratic" and not self.viscosity_pa_s > 0:
            raise ValueError(
                '[fluid] viscosity_pa_s must be > 0 with [fluid] nozzle_loss_model = "quadratic" (the laminar '
                f"term R_lam ~ viscosity keeps the nozzle's conductance finite at zero flow), got {self.viscosity_pa_s!r}"
            )
        if self.bulk_modulus_pa > self.oil_bulk_modulus_pa:
            raise ValueError(
                "[fluid] bulk_modulus_pa must not exceed [fluid] oil_bulk_modulus_pa "
                f"({self.bulk_modulus_pa!r} > {self.oil_bulk_modulus_pa!r})"
            )


@dataclass(frozen=True)
class DiaphragmParams:
    """Ogden rubber diaphragm (paper eqs. 16-18, Table 5).

    ``kinematics`` (:data:`~piezohyd_gym.physics.choices.KINEMATICS`):

    * ``"free_sphere"`` -- the paper's form: a thin sphere of radius R, stretch
      ``lambda = 1 + x2/R``, volume change ``A_r x2``.  Snaps through near lambda 1.4.
    * ``"clamped_cavity"`` -- a membrane clamped on a circle of radius R bulges as a
      spherical cap of apex height ``x2`` until it is a hemisphere, then extrudes up the
      cylindrical cavity of radius R as a hemispherical cap on a cylindrical skirt
      (the paper's own suspicion for its misfit at low voltage).  Its Laplace law uses the
      cap's meridional arc stretch, which is not the gradient of the shape's strain energy.
    * ``"clamped_cavity_energy"`` -- the same shape with the stretch of its area and the
      pressure-volume law ``dU/dV`` of its Ogden strain energy (energy-consistent;
      ``docs/design/membrane-law.md``).
    """

    SECTION: ClassVar[str] = "diaphragm"

    kinematics: str = _choice(ch.KINEMATICS, "clamped_cavity")  # one of choices.KINEMATICS
    radius_m: float = _positive(1.25e-3, 1.0)  # [m] R
    thickness_m: float = _positive(0.8e-3, 1.0)  # [m] H
    density_kg_per_m3: float = _positive(1346.0, 1e5)  # [kg/m^3]
    damping_n_s_per_m: float = _nonneg(1e-4, 1e6)  # [N s/m] c_r (Kelvin-Voigt)
    added_mass_kg: float = _nonneg(0.0, 1e3)  # [kg] e.g. the 1 g probe pin of the experiments
    # [-] rubber's loss factor eta, a Kelvin-Voigt damper eta k_m(x_rest) / (2 pi f_ref) added to c_r
    # (0: off, the paper).  0.1-0.3 for filled elastomers at room temperature and kHz (Nashif,
    # Jones & Henderson, "Vibration Damping", Wiley 1985, ch. 3; Jones, "Handbook of Viscoelastic
    # Vibration Damping", Wiley 2001): an estimate in that range, the compound is not given
    rubber_loss_factor: float = _nonneg(0.0, 2.0)
    # [Hz] f_ref, where the state-free damper has the loss factor's damping (read with eta > 0 only);
    # estimate: the calibrated set's membrane mode with the oil's added mass, ~3 kHz (docs/design/damping.md)
    rubber_loss_reference_hz: float = _positive(3.0e3, 1e7)
    # [-] C_a: oil mass C_a rho_oil R^3 moving with the membrane (0: off, the paper).  8/3 for a rigid
    # disk in a baffle with fluid on one side (potential flow: Kinsler et al., "Fundamentals of
    # Acoustics", the baffled piston's low-frequency radiation mass; Blevins, "Formulas for Natural
    # Frequency and Mode Shape", 1979, table 14-2): an estimate, range ~1-8/3 (a clamped membrane's
    # shape moves less fluid than a piston; the finite chamber more)
    oil_added_mass_coefficient: float = _nonneg(0.0, 100.0)
    ogden_mu_pa: tuple[float, ...] = _numbers((1680e3, 239e3, -0.239e3), 1e10, 16)  # [Pa] mu_p
    ogden_alpha: tuple[float, ...] = _numbers((0.30, 2.00, -5.55), 50.0, 16)  # [-] alpha_p

    def __post_init__(self) -> None:
        _validate(self)
        if len(self.ogden_mu_pa) != len(self.ogden_alpha):
            raise ValueError(
                "[diaphragm] ogden_mu_pa and ogden_alpha must have the same length, "
                f"got {len(self.ogden_mu_pa)} and {len(self.ogden_alpha)}"
            )
        shear = 0.5 * sum(m * a for m, a in zip(self.ogden_mu_pa, self.ogden_alpha))
        if not shear > 0:
            raise ValueError(
                "[diaphragm] ogden_mu_pa, ogden_alpha: the initial shear modulus sum(mu*alpha)/2 "
                f"must be > 0, got {shear!r}"
            )

    @property
    def area_m2(self) -> float:  # [m^2] A_r
        return math.pi * self.radius_m**2

    @property
    def mass_kg(self) -> float:  # [kg] m_r = rho pi R^2 H + added mass
        return self.density_kg_per_m3 * self.area_m2 * self.thickness_m + self.added_mass_kg


@dataclass(frozen=True)
class OperatingParams:
    """Bias pressure and its response to the ambient pressure P0.

    ``bias_mode`` (:data:`~piezohyd_gym.physics.choices.BIAS_MODE`):

    * ``"tracks_ambient"`` (default) -- the accumulator is referenced to the microjet
      supply, so the internal rest pressure is ``P0 + bias_pressure_pa``: the diaphragm's
      net load at rest does not change with P0.  Ambient pressure then acts through the
      absolute pressure of the oil (entrained-air bulk modulus) -- a real but moderate
      change of the plant, in line with the paper's "same maximum amplification".
    * ``"absolute"`` -- the accumulator holds ``bias_pressure_pa`` in the model datum
      whatever P0 is: the rest load ``bias - P0`` changes with P0 (large effect).
    """

    SECTION: ClassVar[str] = "operating"

    bias_pressure_pa: float = _number(406e3, -1e8, 1e8)  # [Pa]
    bias_mode: str = _choice(ch.BIAS_MODE, "tracks_ambient")  # "tracks_ambient" | "absolute"

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class ThermalParams:
    """Temperature of the device: the stack's self-heating and the sealed oil's expansion.

    ``model`` (:data:`~piezohyd_gym.physics.choices.THERMAL_MODEL`): ``"off"`` (the device at its
    charging temperature, the earlier model) or ``"lumped"`` (:mod:`~piezohyd_gym.physics.thermal`).
    Temperatures are offsets [K] from ``reference_temperature_k``, the temperature at which
    the device was charged and Table 2 measured.  Every value below is a datasheet figure or
    an estimate with its range (docs/design/temperature.md).
    """

    SECTION: ClassVar[str] = "thermal"

    model: str = _choice(ch.THERMAL_MODEL, "off")  # "off" | "lumped"
    # [K] charging / calibration temperature (a lab, 20 C; the paper gives none)
    reference_temperature_k: float = _positive(293.15, 1e4)
    # [F] stack capacitance: 44 layers of 0.5 mm, 19 mm diameter, eps33/eps0 ~ 3400 (soft PZT,
    # PZT-5H class): 0.75 uF; estimate, 0.6-1.0 uF for eps33/eps0 2700-4500
    stack_capacitance_f: float = _positive(0.75e-6, 1.0)
    # [-] dielectric loss factor tan(delta): 0.01-0.02 small-signal, up to ~0.1-0.2 at large
    # fields (PI, "Piezoelectric actuators", heat generation P = pi/4 tan(d) f C Upp^2); estimate 0.05
    loss_tangent: float = _nonneg(0.05, 10.0)
    # [J/K] stack: 6.2 cm^3 of PZT, 7.7 g/cm^3, 380 J/(kg K) -> 18 J/K; estimate, 15-22 J/K
    stack_heat_capacity_j_per_k: float = _positive(18.0, 1e6)
    # [J/K] oil (3.25 mL, 760 kg/m^3, 1.6 kJ/(kg K): 4 J/K) and the aluminium cylinder head it
    # wets (~60 g at 0.9 J/(g K)); estimate, 30-150 J/K
    body_heat_capacity_j_per_k: float = _positive(60.0, 1e6)
    # [W/K] stack -> piston and housing (end-face contact through the piston); estimate, 0.1-1 W/K
    stack_body_conductance_w_per_k: float = _positive(0.3, 1e6)
    # [W/K] housing -> surroundings (natural convection 5-15 W/(m^2 K) on ~80 cm^2, and the mount);
    # estimate, 0.04-0.3 W/K
    body_ambient_conductance_w_per_k: float = _positive(0.1, 1e6)
    # [1/K] volumetric expansion of the oil: DOWSIL 200 fluid 0.65 cSt data sheet, 1.34e-3 1/K
    oil_expansion_per_k: float = _nonneg(1.34e-3, 1.0)
    # [1/K] volumetric expansion of the cavity (aluminium, 3 x 23e-6 1/K)
    housing_expansion_per_k: float = _nonneg(6.9e-5, 1.0)
    # [1/K] relative change of the rubber's moduli: entropic elasticity G = n k T gives +1/T =
    # +3.4e-3 (Treloar, The Physics of Rubber Elasticity); filled rubbers may soften instead:
    # estimate, -5e-3 to +3.4e-3
    rubber_modulus_per_k: float = _number(3.4e-3, -0.1, 0.1)
    # [1/K] relative change of the stack's force coefficient (d33 of soft PZT rises with
    # temperature near 20 C); estimate, +1e-3 to +4e-3
    piezo_coefficient_per_k: float = _number(2.0e-3, -0.1, 0.1)
    # [1/K] relative change of the coercive fields (they fall towards the Curie point); estimate,
    # -2e-3 to -5e-3
    coercive_field_per_k: float = _number(-3.0e-3, -0.1, 0.1)

    def __post_init__(self) -> None:
        _validate(self)
        if not self.oil_expansion_per_k >= self.housing_expansion_per_k:
            raise ValueError(
                "[thermal] housing_expansion_per_k must not exceed oil_expansion_per_k "
                f"({self.housing_expansion_per_k!r} > {self.oil_expansion_per_k!r}): the oil would contract "
                "relative to its cavity on heating"
            )

    @property
    def net_expansion_per_k(self) -> float:
        """[1/K] the oil's volumetric expansion relative to its cavity."""
        return self.oil_expansion_per_k - self.housing_expansion_per_k


_SECTIONS: dict[str, type] = {
    k.SECTION: k for k in (StackParams, HysteresisParams, FluidParams, DiaphragmParams, OperatingParams, ThermalParams)
}

# every field has a check; a choice field is the one its table names
for _klass in _SECTIONS.values():
    for _f in fields(_klass):
        _s = _f.metadata.get("spec")
        assert _s is not None, f"{_klass.__name__}.{_f.name} has no spec"
        if _s.kind == "choice":
            assert (_s.choice.section, _s.choice.field) == (_klass.SECTION, _f.name), (_klass, _f.name)
assert {(c.section, c.field) for c in ch.PARAM_CHOICES} == {
    (k.SECTION, f.name) for k in _SECTIONS.values() for f in fields(k) if f.metadata["spec"].kind == "choice"
}, "choices.PARAM_CHOICES and the choice fields of the parameter sections differ"


#: section -> entries (is this part of the section at the earlier model?, the fields added
#: later that it covers): the fields that :meth:`ActuatorParams.fingerprint_repr` leaves out
#: while their predicate holds, so that a set describing the same physics keeps its
#: fingerprint.  The nozzle inertance came after the round-3 models; ``orifice_length_m`` is
#: read by the slug and by the quadratic loss, so it is left out only while both are the
#: paper's.  Issue 24 added the nozzle's loss law, the rubber's loss factor with its reference
#: frequency, and the oil's added mass.
NEUTRAL_FIELDS: dict[str, tuple[tuple[Any, tuple[str, ...]], ...]] = {
    "fluid": (
        (lambda f: f.nozzle_inertance == "none", ("nozzle_inertance",)),
        (lambda f: f.nozzle_loss_model == "linearized", ("nozzle_loss_model",)),
        (
            lambda f: f.nozzle_inertance == "none" and f.nozzle_loss_model == "linearized",
            ("orifice_length_m",),
        ),
    ),
    "diaphragm": (
        (lambda d: d.rubber_loss_factor == 0.0, ("rubber_loss_factor", "rubber_loss_reference_hz")),
        (lambda d: d.oil_added_mass_coefficient == 0.0, ("oil_added_mass_coefficient",)),
    ),
}
#: section -> is it at the earlier model?  A whole section added later, left out of
#: :meth:`ActuatorParams.fingerprint_repr` while it describes the earlier physics: the
#: temperature model (issue 24) with ``[thermal] model = "off"`` reads none of its values.
NEUTRAL_SECTIONS: dict[str, Any] = {
    "thermal": lambda t: t.model == "off",
}


def _neutral_omitted(sec: str, obj: Any) -> set[str]:
    """The fields of section ``sec`` that :meth:`ActuatorParams.fingerprint_repr` leaves out for ``obj``."""
    return {name for pred, names in NEUTRAL_FIELDS.get(sec, ()) if pred(obj) for name in names}


def nozzle_loss_factor(f: FluidParams, piston_area_m2: float) -> float:
    """The geometric factor ``(1 + K_L)/A_o^2 - 1/A_pi^2`` [1/m^4] of the nozzle's Bernoulli loss.

    Defined here, beside the parameters it checks, and used by
    :func:`piezohyd_gym.physics.fluid.nozzle_resistance` (``R_f = Q_nom`` times this factor).
    It must be positive: the orifice must be smaller than the piston.
    """
    a_o = math.pi * (0.5 * f.orifice_diameter_m) ** 2
    k = (1.0 + f.loss_coefficient) / a_o**2 - 1.0 / piston_area_m2**2
    if not k > 0:
        raise ValueError(
            f"[fluid] orifice_diameter_m = {f.orifice_diameter_m!r} gives no positive nozzle loss against "
            f"the piston ([stack] piston_area_m2 = {piston_area_m2!r}): the orifice area must be below "
            "sqrt(1 + loss_coefficient) times the piston area"
        )
    return k


def _keys(section: str) -> list[str]:
    return [f.name for f in fields(_SECTIONS[section])]


@dataclass(frozen=True)
class ActuatorParams:
    """The whole parameter set of one actuator model."""

    name: str = "default"
    stack: StackParams = field(default_factory=StackParams)
    hysteresis: HysteresisParams = field(default_factory=HysteresisParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    diaphragm: DiaphragmParams = field(default_factory=DiaphragmParams)
    operating: OperatingParams = field(default_factory=OperatingParams)
    thermal: ThermalParams = field(default_factory=ThermalParams)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")
        for sec, klass in _SECTIONS.items():
            v = getattr(self, sec)
            if not isinstance(v, klass):
                raise TypeError(f"section {sec} must be a {klass.__name__}, got {v!r}")
        nozzle_loss_factor(self.fluid, self.stack.piston_area_m2)  # raises naming both keys

    def replace(self, **sections: dict[str, Any] | Any) -> ActuatorParams:
        """Copy with some fields replaced: ``p.replace(fluid={"chamber1_volume_m3": 2e-6})``."""
        kw: dict[str, Any] = {}
        for sec, val in sections.items():
            if sec not in _SECTIONS and sec != "name":
                raise ValueError(f"unknown parameter section {sec!r}; the sections are {list(_SECTIONS)}")
            if isinstance(val, dict):
                known = _keys(sec)
                for k in val:
                    if k not in known:
                        raise ValueError(f"unknown key [{sec}] {k}; the keys of [{sec}] are {known}")
                kw[sec] = dataclasses.replace(getattr(self, sec), **val)
            else:
                kw[sec] = val
        return dataclasses.replace(self, **kw)

    def fingerprint_repr(self) -> str:
        """``repr(self)`` without the fields that are at the value of the earlier model.

        What the fingerprints of trained models and caches hash (``agents/rl/provenance.py``,
        ``agents/controllers/oracle.py``): a field added to a section later (:data:`NEUTRAL_FIELDS`) is
        left out while its section is at the model that was there before it, so that a set
        describing the same physics keeps the fingerprint it had.  Otherwise the dataclass
        ``repr``, character for character."""
        parts = [f"name={self.name!r}"]
        for sec in _SECTIONS:
            obj = getattr(self, sec)
            if sec in NEUTRAL_SECTIONS and NEUTRAL_SECTIONS[sec](obj):
                continue
            omit = _neutral_omitted(sec, obj)
            body = ", ".join(f"{f.name}={getattr(obj, f.name)!r}" for f in fields(obj) if f.repr and f.name not in omit)
            parts.append(f"{sec}={type(obj).__qualname__}({body})")
        return f"{type(self).__qualname__}({', '.join(parts)})"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for sec in _SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        return out

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "<dict>", base: ActuatorParams | None = None
    ) -> ActuatorParams:
        """Build and check a set from ``{"name": ..., "<section>": {key: value}}``.

        Every section and key must be there, unless ``base`` is given or ``data`` has
        ``"extends"`` (a shipped set name, or a ``.toml`` path relative to the working
        directory; :func:`piezohyd_gym.load_params` resolves a file's relative to the file): then the
        values ``data`` does not set are the base's.  Errors name the key and ``source``.
        """
        return _build(data, source, Path.cwd(), (source,), base)


# ============================================================================== loading
_HINT = (
    "a parameter file sets every key of every section, or declares "
    'extends = "calibrated" (a shipped set name, or a .toml path relative to the file) '
    "to inherit the values it does not set"
)


def _params_type_error(x: Any) -> TypeError:
    return TypeError(
        "params must be None (the calibrated set), the name of a shipped set "
        f"({', '.join(repr(n) for n in available_params())}), a path to a .toml file or an "
        f"ActuatorParams; got {x!r} ({type(x).__name__})"
    )


def _build(
    data: Any, source: str, base_dir: Path, chain: tuple[str, ...], base: ActuatorParams | None = None
) -> ActuatorParams:
    """Check the structure of ``data``, merge it over its base, build and check the set."""
    if not isinstance(data, Mapping):
        raise TypeError(f"a parameter set must be a mapping of sections, got {type(data).__name__} ({source})")
    data = dict(data)
    name = data.pop("name", "custom")
    if not isinstance(name, str):
        raise ValueError(f"name must be a string, got {name!r} in {source}")
    if "extends" in data:
        ext = data.pop("extends")
        if base is not None:
            raise ValueError(f"{source} has extends = {ext!r} and a base set was given too")
        base = _load_extends(ext, source, base_dir, chain)
    for sec, val in data.items():
        if sec not in _SECTIONS:
            if isinstance(val, Mapping):
                raise ValueError(f"unknown section [{sec}] in {source}; the sections are {list(_SECTIONS)}")
            raise ValueError(
                f"unknown top-level key {sec!r} in {source}; a parameter file has name, extends "
                f"and the sections {list(_SECTIONS)}"
            )
        if not isinstance(val, Mapping):
            raise ValueError(f"[{sec}] must be a table (a TOML section), got {val!r} in {source}")
        known = _keys(sec)
        for k in val:
            if k not in known:
                raise ValueError(f"unknown key [{sec}] {k} in {source}; the keys of [{sec}] are {known}")
    if base is None:
        missing: list[str] = []
        for sec in _SECTIONS:
            if sec not in data:
                missing.append(f"section [{sec}]")
            else:
                missing += [f"[{sec}] {k}" for k in _keys(sec) if k not in data[sec]]
        if missing:
            raise ValueError(f"{', '.join(missing)} missing in {source}; {_HINT}")
    kw: dict[str, Any] = {}
    try:
        for sec, klass in _SECTIONS.items():
            vals = dataclasses.asdict(getattr(base, sec)) if base is not None else {}
            vals.update(data.get(sec, {}))
            kw[sec] = klass(**vals)
        params = ActuatorParams(name=name, **kw)
    except (ValueError, TypeError) as exc:
        raise type(exc)(f"{exc} in {source}") from None
    return params


def _locate(ref: str | os.PathLike, base_dir: Path | None) -> tuple[str, bytes, Path, str]:
    """``(source, TOML bytes, folder for relative extends, identity)`` of a set name or path."""
    s = os.fspath(ref)
    if Path(s).suffix == ".toml":
        p = Path(s)
        if base_dir is not None and not p.is_absolute():
            p = base_dir / p
        if not p.is_file():
            raise ValueError(f"parameter file {str(p)!r} does not exist")
        return str(p), p.read_bytes(), p.parent, str(p.resolve())
    shipped = _shipped_sets()
    if s in shipped:
        label = f"<{CONFIG_PACKAGE}>/actuator_{s}.toml"
        return label, shipped[s].read_bytes(), Path(str(resources.files(CONFIG_PACKAGE))), label
    raise ValueError(f"unknown parameter set {s!r}: not a .toml file and not one of {available_params()}")


def _parse(source: str, raw: bytes) -> dict[str, Any]:
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot parse parameter file {source}: {exc}") from exc


def _load_extends(ext: Any, source: str, base_dir: Path, chain: tuple[str, ...]) -> ActuatorParams:
    if not isinstance(ext, str) or not ext:
        raise ValueError(
            "extends must be a shipped set name "
            f"({', '.join(repr(n) for n in available_params())}) or a .toml path relative to the "
            f"file, got {ext!r} in {source}"
        )
    try:
        src, raw, folder, ident = _locate(ext, base_dir)
    except ValueError as exc:
        raise ValueError(f"extends = {ext!r} in {source}: {exc}") from None
    if ident in chain:
        raise ValueError(f"extends cycle: {' -> '.join(chain + (ident,))}")
    return _build(_parse(src, raw), src, folder, chain + (ident,))


def available_params() -> list[str]:
    """Names of the shipped parameter sets (``configs/actuator_<name>.toml``, package data)."""
    return sorted(_shipped_sets())


def read_params_and_source(
    name_or_path: str | os.PathLike | ActuatorParams | None = None,
) -> tuple[ActuatorParams, str]:
    """Read a parameter set by name or TOML path, with every per-key check; ``(set, source)``.

    The checks that need the physics (a rest state at ambient 0 Pa) are made by
    :func:`piezohyd_gym.physics.model.load_params` (``piezohyd_gym.load_params``), which is
    what to call; this module imports nothing of the physics.
    """
    if isinstance(name_or_path, ActuatorParams):
        return name_or_path, "<ActuatorParams>"
    if name_or_path is None:
        name_or_path = "calibrated"
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise _params_type_error(name_or_path)
    source, raw, folder, ident = _locate(name_or_path, None)
    return _build(_parse(source, raw), source, folder, (ident,)), source


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def save_params(params: ActuatorParams, path: str | Path, header: str = "") -> None:
    """Write a parameter set as TOML (atomically: temp file then rename)."""
    path = Path(path)
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    d = params.to_dict()
    lines.append(f"name = {_toml_value(d.pop('name'))}")
    for sec, vals in d.items():
        lines.append("")
        lines.append(f"[{sec}]")
        for k, v in vals.items():
            lines.append(f"{k} = {_toml_value(v)}")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
