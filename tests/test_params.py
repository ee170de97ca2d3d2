"""Parameter files: refused by name when incomplete or wrong, inherited only explicitly."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics.params import ActuatorParams, available_params, load_params

SHIPPED = ("calibrated", "paper", "paper_refit", "uncalibrated")
HINT = (
    'a parameter file sets every key of every section, or declares extends = "calibrated" '
    "(a shipped set name, or a .toml path relative to the file) to inherit the values it does not set"
)


# ------------------------------------------------------------------------- TOML writing
def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def write_toml(path: Path, data: dict) -> Path:
    """``data`` as TOML: top-level non-table keys first, then one table per dict value."""
    lines = [f"{k} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for sec, vals in data.items():
        if isinstance(vals, dict):
            lines += ["", f"[{sec}]"] + [f"{k} = {_toml(v)}" for k, v in vals.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _full(name: str = "calibrated") -> dict:
    return load_params(name).to_dict()


# ------------------------------------------------------------------------- shipped sets
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_set_is_complete_and_round_trips(name, tmp_path):
    assert name in available_params()
    p = load_params(name)
    # every key is in the file itself: no value comes from the dataclass defaults
    import tomllib
    from importlib import resources

    raw = tomllib.loads(resources.files("piezohyd_gym.configs").joinpath(f"actuator_{name}.toml").read_text())
    assert "extends" not in raw
    assert {k: set(v) for k, v in raw.items() if isinstance(v, dict)} == {
        k: set(v) for k, v in p.to_dict().items() if isinstance(v, dict)
    }
    pg.save_params(p, tmp_path / "x.toml")
    assert load_params(tmp_path / "x.toml") == p


# ----------------------------------------------------------------- missing section / key
def test_missing_key_is_named(tmp_path):
    d = _full()
    del d["fluid"]["chamber1_volume_m3"]
    path = write_toml(tmp_path / "x.toml", d)
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"[fluid] chamber1_volume_m3 missing in {path}; {HINT}"


def test_several_missing_keys_are_all_named(tmp_path):
    d = _full()
    del d["fluid"]["chamber1_volume_m3"], d["diaphragm"]["ogden_alpha"]
    path = write_toml(tmp_path / "x.toml", d)
    with pytest.raises(ValueError, match=re.escape(
            f"[fluid] chamber1_volume_m3, [diaphragm] ogden_alpha missing in {path}; ")):
        load_params(path)


def test_missing_section_is_named(tmp_path):
    d = _full()
    del d["fluid"]
    path = write_toml(tmp_path / "x.toml", d)
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"section [fluid] missing in {path}; {HINT}"


def test_empty_file_is_refused(tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text("")
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == (
        "section [stack], section [hysteresis], section [fluid], section [diaphragm], "
        f"section [operating] missing in {path}; {HINT}"
    )


def test_missing_key_in_a_dict_is_named():
    d = _full()
    del d["operating"]["bias_mode"]
    with pytest.raises(ValueError, match=r"^\[operating\] bias_mode missing in <dict>; "):
        ActuatorParams.from_dict(d)


# ------------------------------------------------------------------------------ extends
def test_extends_a_shipped_set_inherits_what_the_file_does_not_set(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nextends = "calibrated"\n[fluid]\nchamber1_volume_m3 = 2e-6\n')
    p = load_params(path)
    want = load_params("calibrated").replace(name="mine", fluid={"chamber1_volume_m3": 2e-6})
    assert p == want


def test_extends_a_path_relative_to_the_file_and_chains(tmp_path):
    (tmp_path / "sub").mkdir()
    write_toml(tmp_path / "base.toml", dict(_full("paper"), name="base"))
    (tmp_path / "sub" / "mid.toml").write_text('extends = "../base.toml"\n[operating]\nbias_pressure_pa = 3e5\n')
    (tmp_path / "sub" / "top.toml").write_text('name = "top"\nextends = "mid.toml"\n[stack]\nmodel = "linear"\n')
    p = load_params(tmp_path / "sub" / "top.toml")
    assert p == load_params("paper").replace(name="top", operating={"bias_pressure_pa": 3e5}, stack={"model": "linear"})
    assert load_params(tmp_path / "sub" / "mid.toml").name == "custom"  # the name is never inherited


def test_extends_refuses_cycles_unknown_bases_and_unknown_keys(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('extends = "b.toml"\n')
    b.write_text('extends = "a.toml"\n')
    with pytest.raises(ValueError, match=r"^extends cycle: .*a\.toml -> .*b\.toml -> .*a\.toml$"):
        load_params(a)
    a.write_text('extends = "nonexistent"\n')
    with pytest.raises(ValueError, match=r"^extends = 'nonexistent' in .*a\.toml: unknown parameter set 'nonexistent'"):
        load_params(a)
    a.write_text('extends = "missing.toml"\n')
    with pytest.raises(ValueError, match=r"^extends = 'missing.toml' in .*a\.toml: parameter file .*missing\.toml' does not exist"):
        load_params(a)
    a.write_text("extends = 3\n")
    with pytest.raises(ValueError, match=r"^extends must be a shipped set name \('calibrated', .*got 3 in .*a\.toml$"):
        load_params(a)
    a.write_text('extends = "calibrated"\n[fluid]\nchamber_volume_m3 = 1e-6\n')
    with pytest.raises(ValueError, match=r"^unknown key \[fluid\] chamber_volume_m3 in .*a\.toml; the keys of \[fluid\] are"):
        load_params(a)
    a.write_text('extends = "calibrated"\nrate = 1.0\n')
    with pytest.raises(ValueError, match=r"^unknown top-level key 'rate' in .*a\.toml"):
        load_params(a)
    a.write_text('extends = "calibrated"\nfluid = 1.0\n')
    with pytest.raises(ValueError, match=r"^\[fluid\] must be a table \(a TOML section\), got 1.0 in .*a\.toml$"):
        load_params(a)


# --------------------------------------------------------------------- types and ranges
BAD_VALUES = [
    # (section, key, value, message without " in <file>")
    ("diaphragm", "ogden_mu_pa", ["a"], "[diaphragm] ogden_mu_pa must be a list of numbers, got ['a']"),
    ("diaphragm", "ogden_mu_pa", 3.0, "[diaphragm] ogden_mu_pa must be a list of numbers, got 3.0"),
    ("diaphragm", "ogden_mu_pa", [], "[diaphragm] ogden_mu_pa must have 1 to 16 entries, got 0"),
    ("diaphragm", "ogden_alpha", [0.3, float("nan"), -5.55],
     "[diaphragm] ogden_alpha must hold finite numbers, got [0.3, nan, -5.55]"),
    ("diaphragm", "ogden_alpha", [0.3, 2.0],
     "[diaphragm] ogden_mu_pa and ogden_alpha must have the same length, got 3 and 2"),
    ("diaphragm", "ogden_mu_pa", [-1e6, -2e5, 231.0],
     "[diaphragm] ogden_mu_pa, ogden_alpha: the initial shear modulus sum(mu*alpha)/2 must be > 0, "
     "got -350641.025"),
    ("diaphragm", "kinematics", "hinged",
     "[diaphragm] kinematics must be one of ('free_sphere', 'clamped_cavity'), got 'hinged'"),
    ("diaphragm", "radius_m", -1.25e-3, "[diaphragm] radius_m must be > 0, got -0.00125"),
    ("fluid", "chamber1_volume_m3", "big", "[fluid] chamber1_volume_m3 must be a number, got 'big'"),
    ("fluid", "chamber1_volume_m3", True, "[fluid] chamber1_volume_m3 must be a number, got True"),
    ("fluid", "chamber1_volume_m3", 0.0, "[fluid] chamber1_volume_m3 must be > 0, got 0.0"),
    ("fluid", "chamber1_volume_m3", float("inf"), "[fluid] chamber1_volume_m3 must be finite, got inf"),
    ("fluid", "chamber1_volume_m3", 1e30, "[fluid] chamber1_volume_m3 must be <= 1 (sanity bound), got 1e+30"),
    ("fluid", "air_compliance_fraction", 1.5, "[fluid] air_compliance_fraction must be in [0, 1], got 1.5"),
    ("fluid", "viscosity_pa_s", -1.0, "[fluid] viscosity_pa_s must be >= 0, got -1.0"),
    ("fluid", "bulk_modulus_pa", 2e9,
     "[fluid] bulk_modulus_pa must not exceed [fluid] oil_bulk_modulus_pa (2000000000.0 > 1150000000.0)"),
    ("fluid", "orifice_diameter_m", 0.1,
     "[fluid] orifice_diameter_m = 0.1 gives no positive nozzle loss against the piston ([stack] "
     "piston_area_m2 = 0.0015483025233951938): the orifice area must be below sqrt(1 + loss_coefficient) "
     "times the piston area"),
    ("fluid", "bulk_modulus_model", 1, "[fluid] bulk_modulus_model must be one of ('constant', 'entrained_air'), got 1"),
    ("stack", "n_layers", 44.0, "[stack] n_layers must be an integer, got 44.0"),
    ("stack", "n_layers", 0, "[stack] n_layers must be >= 1, got 0"),
    ("stack", "mass_kg", float("nan"), "[stack] mass_kg must be finite, got nan"),
    ("hysteresis", "n_coercive", 10**6, "[hysteresis] n_coercive must be <= 1024 (sanity bound), got 1000000"),
    ("hysteresis", "kinetic_time_s", -1e-5, "[hysteresis] kinetic_time_s must be >= 0, got -1e-05"),
    ("operating", "bias_mode", "gauge", "[operating] bias_mode must be one of ('tracks_ambient', 'absolute'), got 'gauge'"),
    ("operating", "bias_pressure_pa", "406 kPa", "[operating] bias_pressure_pa must be a number, got '406 kPa'"),
]


@pytest.mark.parametrize("section, key, value, message", BAD_VALUES, ids=[f"{s}.{k}={v!r}" for s, k, v, _ in BAD_VALUES])
def test_bad_value_is_refused_naming_the_key(tmp_path, section, key, value, message):
    path = tmp_path / "x.toml"
    write_toml(path, {"extends": "calibrated", section: {key: value}})
    with pytest.raises(ValueError) as err:
        load_params(path)
    assert str(err.value) == f"{message} in {path}"
    # the same value in a complete file and from a dict: the same message
    d = _full()
    d[section][key] = value
    with pytest.raises(ValueError) as err:
        load_params(write_toml(tmp_path / "full.toml", d))
    assert str(err.value) == f"{message} in {tmp_path / 'full.toml'}"
    with pytest.raises(ValueError) as err:
        ActuatorParams.from_dict(d)
    assert str(err.value) == f"{message} in <dict>"


def test_name_must_be_a_string(tmp_path):
    path = write_toml(tmp_path / "x.toml", {"name": 3, "extends": "calibrated"})
    with pytest.raises(ValueError, match=rf"^name must be a string, got 3 in {re.escape(str(path))}$"):
        load_params(path)


def test_bias_without_a_rest_state_is_refused_at_load(tmp_path):
    """The paper's free sphere snaps at 420.7 kPa: a 450 kPa bias has no rest state."""
    path = write_toml(tmp_path / "x.toml", {"extends": "paper", "operating": {"bias_pressure_pa": 450e3}})
    with pytest.raises(ValueError) as err:
        load_params(path)
    msg = str(err.value)
    assert msg.startswith(
        f"[operating] bias_pressure_pa = 450000.0 (tracks_ambient) leaves no rest state at ambient "
        f"pressure 0 Pa in {path}: net rest pressure on the diaphragm 4.5e+05 Pa is at or above the "
        "instability pressure 4.207e+05 Pa of the membrane"
    ), msg
    assert msg.endswith(
        "the rest state is set by [operating] bias_pressure_pa, bias_mode and the membrane law "
        "([diaphragm] kinematics, radius_m, thickness_m, ogden_mu_pa, ogden_alpha)"
    ), msg


# ------------------------------------------------------------------------ params types
@pytest.mark.parametrize("bad", [3, 3.5, ["calibrated"], b"calibrated"])
def test_params_of_a_wrong_type_say_what_params_may_be(bad):
    want = (
        "params must be None (the calibrated set), the name of a shipped set ('calibrated', 'paper', "
        "'paper_refit', 'uncalibrated'), a path to a .toml file or an ActuatorParams; "
        f"got {bad!r} ({type(bad).__name__})"
    )
    with pytest.raises(TypeError) as err:
        load_params(bad)
    assert str(err.value) == want
    with pytest.raises(TypeError) as err:
        pg.simulate(np.zeros(3), 2e-5, params=bad)
    assert str(err.value) == want


def test_params_may_be_a_path_object_or_a_string_path(tmp_path):
    path = write_toml(tmp_path / "x.toml", {"extends": "paper"})
    assert load_params(path) == load_params(str(path)) == load_params("paper").replace(name="custom")
