"""The robust-preset sensitivity study (piezohyd_gym/studies/sensitivity.py)."""

import json

import numpy as np
import pytest

from piezohyd_gym.envs.randomization import preset
from piezohyd_gym.studies import sensitivity as sens


@pytest.mark.slow
def test_each_parameter_at_both_ends_alone():
    out = sens.sensitivity(episodes=2, max_episode_steps=150)
    specs = preset("robust")
    assert [(r["parameter"], r["value"]) for r in out["rows"]] == [
        (k, pytest.approx(v)) for k, (_, lo, hi) in specs.items() for v in (lo, hi)
    ]
    vals = np.array([r["settled_rmse"] for r in out["rows"]] + [out["nominal"], out["preset"]])
    assert np.isfinite(vals).all() and (vals > 0).all()
    # a closer seat (smaller gap) throttles the jet at a given displacement: the plant differs
    gap_rows = [r["settled_rmse"] for r in out["rows"] if r["parameter"] == "seat_gap_m"]
    assert all(abs(g - out["nominal"]) > 1e-4 for g in gap_rows)
    md = sens.to_markdown(out, "cmd")
    assert md.count("| `") == len(out["rows"]) and "Regenerate: `cmd`" in md


@pytest.mark.slow
def test_the_command_writes_json_and_markdown(tmp_path, monkeypatch):
    real = sens.sensitivity
    monkeypatch.setattr(sens, "sensitivity", lambda c, e, p: real(c, e, p, max_episode_steps=120))
    from piezohyd_gym.cli.main import main

    assert main(["sensitivity", "--episodes", "1", "--results", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "robust_sensitivity.json").read_text())
    assert data["episodes"] == 1 and len(data["rows"]) == 2 * len(preset("robust"))
    assert "`piezohyd sensitivity --episodes 1" in (tmp_path / "robust_sensitivity.md").read_text()


def test_unknown_controller_is_named():
    with pytest.raises(ValueError, match=r"unknown controller 'pid'"):
        sens.sensitivity("pid", episodes=1, max_episode_steps=120)
