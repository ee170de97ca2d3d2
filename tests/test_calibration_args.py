"""The arguments of the calibration's entry points, checked through the API as the CLI checks them.

``calibrate(chamber2_fraction=2)`` was refused after the stack fit, blaming ``chamber1_volume_m3``;
``loop_target=-1`` ran the fit and wrote a parameter file.  Both are fractions in (0, 1), refused
by name before anything is fitted or written (the CLI reads them with the same range).
"""

from __future__ import annotations

import re

import pytest

from piezohyd_gym.cli.main import build_parser
from piezohyd_gym.studies.calibration import calibrate, calibration_check

BAD = [
    ("chamber2_fraction", 2, "2"),
    ("chamber2_fraction", 0.0, "0.0"),
    ("chamber2_fraction", 1, "1"),
    ("chamber2_fraction", float("nan"), "nan"),
    ("chamber2_fraction", "0.3", "'0.3'"),
    ("loop_target", -1, "-1"),
    ("loop_target", 1.5, "1.5"),
    ("loop_target", True, "True"),
]


@pytest.mark.parametrize("entry", [calibrate, calibration_check], ids=["calibrate", "calibration_check"])
@pytest.mark.parametrize(("name", "value", "shown"), BAD, ids=[f"{n}={s}" for n, _, s in BAD])
def test_a_fraction_out_of_0_1_is_refused_by_name_before_any_work(tmp_path, entry, name, value, shown):
    out = {"out_config": tmp_path / "p.toml"} if entry is calibrate else {}
    with pytest.raises(ValueError, match=f"^{re.escape(f'{name} must be a number in (0, 1), got {shown}')}$"):
        entry(results_dir=tmp_path / "r", verbose=False, **out, **{name: value})
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("flag", ["--chamber2-fraction", "--loop-target"])
@pytest.mark.parametrize("text", ["2", "0", "1", "-1", "nan"])
def test_the_cli_reads_the_same_range(flag, text, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["calibrate", flag, text])
    assert f"argument {flag}: expected a number in (0, 1), got '{text}'" in capsys.readouterr().err
