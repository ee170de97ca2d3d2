"""Parameters of the piezohydraulic actuator model, as frozen dataclasses.

Every quantity is SI; the field name or its comment gives the unit.  A parameter set is
read from a TOML file in ``configs/`` by :func:`load_params` and validated on
construction: an unknown key, a missing section, a non-finite number or an impossible
value (negative volume, zero mass, ...) raises ``ValueError`` naming the offending field.

The sections mirror the physical sub-systems (see ``docs`` in the README and
``shared/docs/model-notes.md``):

* ``stack``      -- PZT stack and piston (linear piezoelectric or ferroelectric HEM),
* ``hysteresis`` -- the homogenized energy model (HEM) of the stack,
* ``fluid``      -- two lumped oil chambers, nozzle resistance, bulk modulus law,
* ``diaphragm``  -- Ogden rubber diaphragm and its kinematics,
* ``operating``  -- bias pressure and how it follows the ambient pressure.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from . import choices as ch
from .choices import Choice

__all__ = [
    "StackParams",
    "HysteresisParams",
    "FluidParams",
    "DiaphragmParams",
    "OperatingParams",
    "ActuatorParams",
    "load_params",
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


def _check_finite(obj: Any) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be finite, got {v!r}")


def _check_positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v > 0:
            raise ValueError(f"{type(obj).__name__}.{n} must be > 0, got {v!r}")


def _check_nonneg(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v >= 0:
            raise ValueError(f"{type(obj).__name__}.{n} must be >= 0, got {v!r}")


def _check_choice(obj: Any, choice: Choice) -> None:
    """``[section] field must be one of (...)`` unless the field's value is in its table."""
    choice.check(getattr(obj, choice.field))


@dataclass(frozen=True)
class StackParams:
    """PZT stack and piston (paper eqs. 1-5, Table 3)."""

    model: str = "ferroelectric"  # "linear" | "ferroelectric"
    length_m: float = 22e-3  # [m] stack length L
    n_layers: int = 44  # [-] inferred: 0.5 mm layers, 1000 V -> 2 MV/m
    stiffness_n_per_m: float = 1.026e9  # [N/m] k_p
    damping_n_s_per_m: float = 1.026e5  # [N s/m] c_p
    mass_kg: float = 58e-3  # [kg] m_p
    d33_m_per_v: float = 525e-12  # [m/V] effective d33
    piston_area_m2: float = math.pi * 22.2e-3**2  # [m^2] A_pi (44.4 mm piston)

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_choice(self, ch.STACK_MODEL)
        _check_positive(
            self,
            "length_m",
            "n_layers",
            "stiffness_n_per_m",
            "mass_kg",
            "d33_m_per_v",
            "piston_area_m2",
        )
        _check_nonneg(self, "damping_n_s_per_m")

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

    coercive_field_v_per_m: float = 1.0e6  # [V/m] median E_c (Table 4)
    interaction_spread_v_per_m: float = 0.8e6  # [V/m] b (Table 4)
    lognormal_spread: float = 0.5  # [-] c (Table 4 prints 5e5; read as 0.5)
    inv_eta_f_per_m: float = 1.6e-8  # [F/m] reversible susceptibility 1/eta
    remanent_polarization_c_per_m2: float = 0.3  # [C/m^2] P_R
    force_coeff_n_m2_per_c: float = 6.2e4  # [N m^2/C] a1 (Table 4; calibrated)
    n_coercive: int = 32  # [-] Gauss-Legendre points in E_c (E_I is integrated exactly)
    kinetic_time_s: float = 0.0  # [s] 0 -> rate-independent relay; >0 -> kinetic relaxation

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive(
            self,
            "coercive_field_v_per_m",
            "interaction_spread_v_per_m",
            "lognormal_spread",
            "remanent_polarization_c_per_m2",
            "force_coeff_n_m2_per_c",
            "n_coercive",
        )
        _check_nonneg(self, "inv_eta_f_per_m", "kinetic_time_s")


@dataclass(frozen=True)
class FluidParams:
    """Two lumped oil elements joined by the nozzle resistance (paper eqs. 8-15)."""

    density_kg_per_m3: float = 760.0  # [kg/m^3] DC200 0.65 cSt
    viscosity_pa_s: float = 4.94e-4  # [Pa s]
    chamber1_volume_m3: float = 3.0e-6  # [m^3] V1, cylinder head (not in paper: calibrated)
    chamber2_volume_m3: float = 1.0e-6  # [m^3] V20, element at the diaphragm (calibrated)
    bulk_modulus_pa: float = 70e6  # [Pa] beta_eff at the reference absolute pressure
    oil_bulk_modulus_pa: float = 1150e6  # [Pa] published pure-oil value
    bulk_modulus_model: str = "entrained_air"  # "constant" | "entrained_air"
    air_compliance_fraction: float = 0.5  # [-] share of the excess compliance that is free air
    reference_abs_pressure_pa: float = 507e3  # [Pa] absolute pressure where beta = bulk_modulus_pa
    atmospheric_pressure_pa: float = 101.325e3  # [Pa] offset of the model datum to absolute
    orifice_diameter_m: float = 2.1e-3  # [m] A_o in the nozzle loss
    loss_coefficient: float = 0.5  # [-] K_L, sharp corner
    nominal_flow_m3_per_s: float = 2.0e-5  # [m^3/s] flow at which R_f is frozen

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_choice(self, ch.BULK_MODULUS_MODEL)
        _check_positive(
            self,
            "density_kg_per_m3",
            "chamber1_volume_m3",
            "chamber2_volume_m3",
            "bulk_modulus_pa",
            "oil_bulk_modulus_pa",
            "reference_abs_pressure_pa",
            "orifice_diameter_m",
            "nominal_flow_m3_per_s",
        )
        _check_nonneg(self, "viscosity_pa_s", "loss_coefficient", "atmospheric_pressure_pa")
        if not 0.0 <= self.air_compliance_fraction <= 1.0:
            raise ValueError(
                "FluidParams.air_compliance_fraction must be in [0, 1], "
                f"got {self.air_compliance_fraction!r}"
            )
        if self.bulk_modulus_pa > self.oil_bulk_modulus_pa:
            raise ValueError(
                "FluidParams.bulk_modulus_pa must not exceed oil_bulk_modulus_pa "
                f"({self.bulk_modulus_pa!r} > {self.oil_bulk_modulus_pa!r})"
            )


@dataclass(frozen=True)
class DiaphragmParams:
    """Ogden rubber diaphragm (paper eqs. 16-18, Table 5).

    ``kinematics``:

    * ``"free_sphere"`` -- the paper's form: a thin sphere of radius R, stretch
      ``lambda = 1 + x2/R``, volume change ``A_r x2``.  Snaps through near lambda 1.4.
    * ``"clamped_cavity"`` -- a membrane clamped on a circle of radius R bulges as a
      spherical cap of apex height ``x2`` until it is a hemisphere, then extrudes up the
      cylindrical cavity of radius R as a hemispherical cap on a cylindrical skirt
      (the paper's own suspicion for its misfit at low voltage).
    """

    kinematics: str = "clamped_cavity"  # "free_sphere" | "clamped_cavity"
    radius_m: float = 1.25e-3  # [m] R
    thickness_m: float = 0.8e-3  # [m] H
    density_kg_per_m3: float = 1346.0  # [kg/m^3]
    damping_n_s_per_m: float = 1e-4  # [N s/m] c_r (Kelvin-Voigt)
    added_mass_kg: float = 0.0  # [kg] e.g. the 1 g probe pin of the experiments
    ogden_mu_pa: tuple[float, ...] = (1680e3, 239e3, -0.239e3)  # [Pa] mu_p
    ogden_alpha: tuple[float, ...] = (0.30, 2.00, -5.55)  # [-] alpha_p

    def __post_init__(self) -> None:
        object.__setattr__(self, "ogden_mu_pa", tuple(float(v) for v in self.ogden_mu_pa))
        object.__setattr__(self, "ogden_alpha", tuple(float(v) for v in self.ogden_alpha))
        _check_finite(self)
        _check_choice(self, ch.KINEMATICS)
        _check_positive(self, "radius_m", "thickness_m", "density_kg_per_m3")
        _check_nonneg(self, "damping_n_s_per_m", "added_mass_kg")
        if len(self.ogden_mu_pa) != len(self.ogden_alpha) or not self.ogden_mu_pa:
            raise ValueError(
                "DiaphragmParams.ogden_mu_pa and ogden_alpha must have the same non-zero "
                f"length, got {len(self.ogden_mu_pa)} and {len(self.ogden_alpha)}"
            )
        for name in ("ogden_mu_pa", "ogden_alpha"):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                raise ValueError(f"DiaphragmParams.{name} must be finite")
        shear = 0.5 * sum(m * a for m, a in zip(self.ogden_mu_pa, self.ogden_alpha))
        if not shear > 0:
            raise ValueError(
                "DiaphragmParams: Ogden initial shear modulus sum(mu*alpha)/2 must be > 0, "
                f"got {shear!r}"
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

    ``bias_mode``:

    * ``"tracks_ambient"`` (default) -- the accumulator is referenced to the microjet
      supply, so the internal rest pressure is ``P0 + bias_pressure_pa``: the diaphragm's
      net load at rest does not change with P0.  Ambient pressure then acts through the
      absolute pressure of the oil (entrained-air bulk modulus) -- a real but moderate
      change of the plant, in line with the paper's "same maximum amplification".
    * ``"absolute"`` -- the accumulator holds ``bias_pressure_pa`` in the model datum
      whatever P0 is: the rest load ``bias - P0`` changes with P0 (large effect).
    """

    bias_pressure_pa: float = 406e3  # [Pa]
    bias_mode: str = "tracks_ambient"  # "tracks_ambient" | "absolute"

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_choice(self, ch.BIAS_MODE)


@dataclass(frozen=True)
class ActuatorParams:
    """The whole parameter set of one actuator model."""

    name: str = "default"
    stack: StackParams = field(default_factory=StackParams)
    hysteresis: HysteresisParams = field(default_factory=HysteresisParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    diaphragm: DiaphragmParams = field(default_factory=DiaphragmParams)
    operating: OperatingParams = field(default_factory=OperatingParams)

    def replace(self, **sections: dict[str, Any] | Any) -> "ActuatorParams":
        """Copy with some fields replaced: ``p.replace(fluid={"chamber1_volume_m3": 2e-6})``."""
        kw: dict[str, Any] = {}
        for sec, val in sections.items():
            if sec not in _SECTIONS and sec != "name":
                raise ValueError(f"unknown parameter section {sec!r}")
            if isinstance(val, dict):
                cur = getattr(self, sec)
                known = {f.name for f in fields(cur)}
                for k in val:
                    if k not in known:
                        raise ValueError(f"unknown key {k!r} in section [{sec}]")
                kw[sec] = dataclasses.replace(cur, **val)
            else:
                kw[sec] = val
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for sec in _SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "<dict>") -> "ActuatorParams":
        data = dict(data)
        name = data.pop("name", "custom")
        kw: dict[str, Any] = {}
        for sec, val in data.items():
            if sec not in _SECTIONS:
                raise ValueError(
                    f"unknown config key {sec!r} in {source}; expected sections "
                    f"{sorted(_SECTIONS)}"
                )
            if not isinstance(val, dict):
                raise ValueError(f"config key {sec!r} in {source} must be a table")
            klass = _SECTIONS[sec]
            known = {f.name: f for f in fields(klass)}
            args: dict[str, Any] = {}
            for k, v in val.items():
                if k not in known:
                    raise ValueError(
                        f"unknown config key {sec}.{k!r} in {source}; known keys: "
                        f"{sorted(known)}"
                    )
                args[k] = _coerce(klass, k, known[k], v, source)
            kw[sec] = klass(**args)
        return cls(name=str(name), **kw)


_SECTIONS: dict[str, type] = {
    "stack": StackParams,
    "hysteresis": HysteresisParams,
    "fluid": FluidParams,
    "diaphragm": DiaphragmParams,
    "operating": OperatingParams,
}


def _coerce(klass: type, key: str, f: dataclasses.Field, v: Any, source: str) -> Any:
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, bool) or isinstance(default, str):
        if not isinstance(v, type(default)):
            raise ValueError(f"{klass.__name__}.{key} in {source} must be a string, got {v!r}")
        return v
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{klass.__name__}.{key} in {source} must be an integer, got {v!r}")
        return v
    if isinstance(default, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{klass.__name__}.{key} in {source} must be a number, got {v!r}")
        return float(v)
    if isinstance(default, tuple) or f.default_factory is not dataclasses.MISSING:
        if not isinstance(v, (list, tuple)):
            raise ValueError(f"{klass.__name__}.{key} in {source} must be a list, got {v!r}")
        return tuple(float(x) for x in v)
    return v


def available_params() -> list[str]:
    """Names of the shipped parameter sets (``configs/actuator_<name>.toml``, package data)."""
    return sorted(_shipped_sets())


def _read(name_or_path: str | Path) -> tuple[str, bytes]:
    """``(source, TOML bytes)`` of a set name or a ``.toml`` path."""
    p = Path(name_or_path)
    if p.suffix == ".toml":
        if not p.is_file():
            raise ValueError(f"parameter file {str(p)!r} does not exist")
        return str(p), p.read_bytes()
    shipped = _shipped_sets()
    if str(name_or_path) in shipped:
        return f"<{CONFIG_PACKAGE}>/actuator_{name_or_path}.toml", shipped[str(name_or_path)].read_bytes()
    raise ValueError(
        f"unknown parameter set {str(name_or_path)!r}: not a .toml file and not one of "
        f"{available_params()}"
    )


def load_params(name_or_path: str | Path | None = None) -> ActuatorParams:
    """Load a parameter set by name (``"calibrated"``, ``"paper"``, ...) or TOML path.

    ``None`` gives the default set, the calibrated one.  The named sets are package data
    (``configs/actuator_<name>.toml`` in the project), read with :mod:`importlib.resources`.
    """
    if isinstance(name_or_path, ActuatorParams):
        return name_or_path
    source, raw = _read("calibrated" if name_or_path is None else name_or_path)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot parse parameter file {source}: {exc}") from exc
    return ActuatorParams.from_dict(data, source=source)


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
