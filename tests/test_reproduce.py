"""`piezohyd reproduce --quick` end to end: every file written, the paper's landmarks hold."""

from __future__ import annotations

import json

import pytest

from piezohyd_gym.studies.reproduce import reproduce

FILES = (
    "table2_comparison.csv",
    "table2_comparison.md",
    "fig_ogden.png",
    "fig_stack.png",
    "fig_diaphragm_vs_voltage.png",
    "fig_ambient.png",
    "fig_frequency_response.png",
    "reproduce.json",
    "reproduce.md",
)


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("repro")
    reproduce(d, quick=True)
    return d


@pytest.mark.slow
def test_every_file_is_written(out):
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob("*.tmp"))


@pytest.mark.slow
def test_snap_through_and_ogden_landmarks(out):
    og = json.loads((out / "reproduce.json").read_text())["ogden"]
    assert og["lambda_max"] == pytest.approx(1.394, abs=2e-3) and og["p_max_pa"] == pytest.approx(420.7e3, rel=2e-3)
    assert og["lambda_min"] == pytest.approx(1.870, abs=2e-3)
    assert og["sweep_lambda_before_snap"] < 1.5 < 1.8 < og["sweep_lambda_final"]  # the simulated snap


@pytest.mark.slow
def test_table2_and_small_signal_checks(out):
    d = json.loads((out / "reproduce.json").read_text())
    for row in d["table2"]:  # coarse dt in quick mode: 5 % still holds
        assert abs(row["calibrated_error_pct"]) < 5.0
        assert abs(row["paper_form_refit_error_pct"]) > 20.0  # the paper's form cannot follow Table 2
    fr = d["frequency_response"]
    sim = fr["simulated_check_500V"]["50Hz_um_per_v"]
    assert sim == pytest.approx(fr["500V"]["dc_gain_um_per_v"], rel=0.03)  # simulation agrees with the linearisation
    assert 1e3 < fr["0V"]["bandwidth_hz"] < 1e4
    amb = d["ambient"]
    assert amb["0kPa"]["peak_1000V_um"] < amb["207kPa"]["peak_1000V_um"] < amb["690kPa"]["peak_1000V_um"]
