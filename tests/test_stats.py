"""The benchmark's statistics: settle-window split, IQM, stratified bootstrap, P(improvement)."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.agents.evaluation.stats import (
    iqm,
    paired_rmse_ratio,
    probability_of_improvement,
    stratified_bootstrap_ci,
    window_rmse,
    window_sums,
)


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


def test_paired_rmse_ratio_point_and_paired_interval():
    rng = np.random.default_rng(3)
    cnt = np.full(80, 900.0)
    hard = rng.lognormal(0.0, 1.0, 80)  # episodes differ a lot in difficulty ...
    sq_ref = hard * cnt
    # ... a controller 10 % better on every episode: the ratio is 0.9 whatever episodes are drawn
    r, lo, hi = paired_rmse_ratio((0.81 * sq_ref)[None], cnt[None], sq_ref, cnt)
    assert (r, lo, hi) == pytest.approx((0.9, 0.9, 0.9))
    # two runs: the mean of their pooled RMSEs over the reference's
    r, _, _ = paired_rmse_ratio(np.stack([0.81 * sq_ref, 1.21 * sq_ref]), np.stack([cnt, cnt]), sq_ref, cnt)
    assert r == pytest.approx((0.9 + 1.1) / 2)
    # better on average, but not on each episode: the interval straddles the point and contains it
    noisy = sq_ref * rng.lognormal(np.log(0.81), 0.3, 80)
    r, lo, hi = paired_rmse_ratio(noisy[None], cnt[None], sq_ref, cnt, reps=1000)
    assert lo < r < hi and hi - lo > 0.02
    # paired: resampling drew the same episodes for both, so the shared difficulty (a 1-sd
    # lognormal) cancels; drawn independently, the interval would be far wider
    idx = rng.integers(0, 80, size=(1000, 2, 80))
    unpaired = np.sqrt(noisy[idx[:, 0]].sum(1) / sq_ref[idx[:, 1]].sum(1))
    lo_u, hi_u = np.quantile(unpaired, [0.025, 0.975])
    assert hi - lo < 0.5 * (hi_u - lo_u)


def test_paired_rmse_ratio_matches_window_rmse_and_refuses_bad_shapes():
    rng = np.random.default_rng(0)
    err, ref = rng.normal(size=(50, 6)), rng.normal(scale=2.0, size=(50, 6))
    active = np.ones((50, 6), bool)
    active[40:, 2] = False
    sq, cnt = window_sums(err, active, 10)
    sq_r, cnt_r = window_sums(ref, active, 10)
    r, _, _ = paired_rmse_ratio(sq[None], cnt[None], sq_r, cnt_r, reps=50)
    assert r == pytest.approx(window_rmse(err, active, 10)[1] / window_rmse(ref, active, 10)[1])
    with pytest.raises(ValueError, match=r"sq, cnt must be \(runs, tasks\) and sq_ref, cnt_ref \(tasks,\)"):
        paired_rmse_ratio(sq[None], cnt[None], sq_r[:5], cnt_r[:5])
    with pytest.raises(ValueError, match="at least one counted step"):
        paired_rmse_ratio(sq[None], 0 * cnt[None], sq_r, cnt_r)
