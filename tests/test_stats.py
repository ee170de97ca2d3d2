"""The benchmark's statistics: settle-window split, IQM, stratified bootstrap, P(improvement)."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.agents.stats import iqm, probability_of_improvement, stratified_bootstrap_ci, window_rmse


def test_settle_window_split_on_a_hand_made_trace():
    # 2 episodes x 6 steps; episode 1 ends after 4 steps
    err = np.array([[3.0, 1.0], [3.0, 1.0], [1.0, 2.0], [1.0, 2.0], [2.0, 9.0], [2.0, 9.0]])
    active = np.ones_like(err, bool)
    active[4:, 1] = False
    per, tot = window_rmse(err, active, 2)  # settled: steps 2..5
    assert per[0] == pytest.approx(np.sqrt((1 + 1 + 4 + 4) / 4))
    assert per[1] == pytest.approx(2.0)  # inactive steps 4, 5 left out
    assert tot == pytest.approx(np.sqrt((10 + 8) / 6))
    per, tot = window_rmse(err, active, 0, 2)  # start-up
    assert per.tolist() == [3.0, 1.0] and tot == pytest.approx(np.sqrt(20 / 4))
    per, tot = window_rmse(err, active, 5)  # episode 1 has no step there
    assert per[0] == 2.0 and np.isnan(per[1]) and tot == 2.0


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.array([100.0, 1, 2, 3, 4, 5, 6, -100])) == pytest.approx(3.5)
    assert iqm(np.arange(8.0).reshape(2, 4)) == pytest.approx(3.5)


def test_stratified_bootstrap_interval_on_known_data():
    # identical runs: nothing to resample, the interval is the point
    same = np.tile(np.arange(10.0), (5, 1))
    assert stratified_bootstrap_ci(same) == pytest.approx((iqm(same), iqm(same)))
    # runs of N(mu, 1) on 50 tasks: the 95 % interval of the mean covers mu about 95 % of the time
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(60):
        s = rng.normal(0.3, 1.0, size=(5, 50))
        lo, hi = stratified_bootstrap_ci(s, statistic=np.mean, reps=400, seed=int(rng.integers(1 << 30)))
        hits += lo <= 0.3 <= hi
    assert 50 <= hits <= 60  # 95 % of 60 = 57; binomial spread
    # the width shrinks like 1/sqrt(runs x tasks)
    w = [np.diff(stratified_bootstrap_ci(rng.normal(size=(k, 40)), statistic=np.mean, reps=400))[0] for k in (2, 32)]
    assert w[1] < 0.4 * w[0]


def test_stratified_bootstrap_resamples_runs_within_each_task():
    # run 0 is always 0, run 1 always 1; each task draws its own runs, so a resample mixes them
    s = np.array([[0.0] * 200, [1.0] * 200])
    lo, hi = stratified_bootstrap_ci(s, statistic=np.mean, reps=300)
    assert 0.4 < lo < 0.5 < hi < 0.6  # not {0, 0.5, 1} as a run-level (unstratified) bootstrap gives


def test_probability_of_improvement():
    x = np.array([[1.0, 1.0, 5.0]])
    y = np.array([[2.0, 1.0, 4.0]])
    assert probability_of_improvement(x, y) == pytest.approx((1 + 0.5 + 0) / 3)
    assert probability_of_improvement(y, x) == pytest.approx((0 + 0.5 + 1) / 3)
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(x, np.ones((1, 2)))
