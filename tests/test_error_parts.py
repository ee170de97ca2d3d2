"""agents/benchmark/error_parts.py: the split of the settled error into edges, plateau offset and
ripple, and ambient bands, on rollouts whose parts are known."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.agents.benchmark.error_parts import error_parts
from piezohyd_gym.agents.evaluation.rollout import Rollout


def _rollout(error, target, ambient):
    T, n = error.shape
    z = np.zeros((T, n))
    return Rollout(
        error=error,
        opening=z,
        target=target,
        voltage=z,
        dv=z,
        reward=z,
        active=np.ones((T, n), bool),
        length=np.full(n, T),
        terminated=np.zeros(n, bool),
        violations=[[] for _ in range(n)],
        ambient=np.asarray(ambient, float),
        seeds=np.arange(n),
        predict_s=0.0,
        wall_s=0.0,
    )


def test_known_parts_are_recovered():
    T, settle, edge = 200, 20, 5
    target = np.zeros((T, 2))
    target[50:100] = 0.5  # changes at 50 and 100 (and 150 below)
    target[150:] = 0.8
    err = np.full((T, 2), 0.1)  # a plateau offset of 0.1 ...
    err[1::2] += 0.05  # ... and a ripple of 0.05 RMS on top, alternating
    err[::2] -= 0.05
    for c in (50, 100, 150):
        err[c : c + edge] = 0.3  # edges
    p = error_parts(_rollout(err, target, [100e3, 500e3]), settle=settle, edge_steps=edge)
    assert p["edges"] == pytest.approx(0.3)
    assert p["offset"] == pytest.approx(0.1, abs=2e-3)
    assert p["ripple"] == pytest.approx(0.05, abs=2e-3)
    assert p["plateaus"] ** 2 == pytest.approx(p["offset"] ** 2 + p["ripple"] ** 2)
    n_edge, n_win = 3 * edge, T - settle
    assert p["edge_steps_share"] == pytest.approx(n_edge / n_win)
    want = (n_edge * 0.09) / (n_edge * 0.09 + (n_win - n_edge) * p["plateaus"] ** 2)
    assert p["edge_share"] == pytest.approx(want)
    assert p["settled"] ** 2 == pytest.approx(
        p["edge_steps_share"] * p["edges"] ** 2 + (1 - p["edge_steps_share"]) * p["plateaus"] ** 2
    )


def test_ambient_bands_split_the_episodes():
    T = 150
    target = np.zeros((T, 2))
    err = np.stack([np.full(T, 0.1), np.full(T, 0.4)], axis=1)
    p = error_parts(_rollout(err, target, [100e3, 600e3]), settle=10)
    assert p["ambient_0_230kPa"] == pytest.approx(0.1)
    assert p["ambient_460_690kPa"] == pytest.approx(0.4)
    assert np.isnan(p["ambient_230_460kPa"])
