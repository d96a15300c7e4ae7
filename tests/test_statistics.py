"""Known answers for fitjax.analysis.statistics: every verdict is tried on data where it must say no."""

import numpy as np
import pytest
import scipy.stats

from fitjax.analysis import statistics as S

N = 100
n = np.arange(1, N + 1, dtype=np.float64)


def test_sample_std_and_iqm():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    assert S.sample_std(x) == pytest.approx(np.std(x, ddof=1))
    assert np.isnan(S.sample_std([3.0]))
    y = np.random.default_rng(0).normal(size=40)
    assert S.iqm(y) == pytest.approx(scipy.stats.trim_mean(y, 0.25))  # whole counts at the cuts
    # fractional cut points: n = 5 keeps ranks 2..4 with weights 0.75, 1, 0.75 around 2.5 values
    assert S.iqm([1, 2, 3, 4, 100]) == pytest.approx((0.75 * 2 + 3 + 0.75 * 4) / 2.5)
    rows = np.asarray([[1, 2, 3, 4, 100], [5, 1, 9, 7, 3]], np.float64)
    np.testing.assert_allclose(S.iqm(rows, axis=-1), [S.iqm(r) for r in rows])  # one per row, as the bootstrap needs


def test_iqm_matches_rliable_if_installed():
    metrics = pytest.importorskip("rliable.metrics")
    y = np.random.default_rng(1).normal(size=(10, 3))
    assert S.iqm(y) == pytest.approx(metrics.aggregate_iqm(y))


def test_growth_ratio_reference_values():
    assert S.growth_ratio(1.0) == pytest.approx(1.0)
    assert S.growth_ratio(0.5) == pytest.approx(0.647, abs=1e-3)
    assert S.growth_ratio(0.0) == pytest.approx(0.415, abs=1e-3)
    assert S.growth_ratio(0.9) == pytest.approx(S.LINEAR_RHO)


def test_growth_verdict_offset_line_is_linear():
    """The case a log-log slope over the second half gets wrong: a line with an early offset."""
    curve = 20.0 + 0.16 * n
    slope = np.polyfit(np.log(n[N // 2 :]), np.log(curve[N // 2 :]), 1)[0]
    assert slope < 0.8  # a log-log slope calls this sublinear
    g = S.growth_verdict(curve)
    assert g.verdict == "linear", g
    assert g.rho.estimate == pytest.approx(1.0)


def test_growth_verdict_noisy_lines_never_sublinear():
    rng = np.random.default_rng(0)
    for trial in range(5):
        curves = np.cumsum(0.16 + 0.05 * rng.normal(size=(3, N)), axis=1) + 5.0
        assert S.growth_verdict(curves, reps=2000, seed=trial).verdict in ("linear", "inconclusive")


@pytest.mark.parametrize("curve", [3.0 * np.sqrt(n), 3.0 * np.log1p(n)])
def test_growth_verdict_sqrt_and_log_are_sublinear(curve):
    assert S.growth_verdict(curve).verdict == "sublinear"


def test_growth_verdict_constant_is_bounded():
    curve = np.minimum(n, 10.0) * 0.5  # grows for 10 iterations, then stays
    g = S.growth_verdict(curve)
    assert g.verdict == "bounded" and g.last_quarter_share.high == 0.0


def test_growth_verdict_at_points():
    """The regret analysis evaluates R_n at ten points, not every iteration."""
    points = np.unique(np.round(np.linspace(10, N, 10)).astype(int))
    assert S.growth_verdict(20.0 + 0.16 * points, n=points).verdict == "linear"
    assert S.growth_verdict(3.0 * np.sqrt(points), n=points).verdict == "sublinear"
    assert S.growth_verdict(np.full(points.shape, 4.0), n=points).verdict == "bounded"
    with pytest.raises(ValueError, match="every quarter"):
        S.growth_verdict(np.arange(3.0), n=[1, 2, 100])
    with pytest.raises(ValueError, match="increasing"):
        S.growth_verdict(np.arange(3.0), n=[3, 2, 100])


def test_claim_verdicts_three_ways():
    iv = S.Interval(1.0, 0.5, 1.5)
    assert S.claim_verdict(iv, 0.2) == S.HOLDS
    assert S.claim_verdict(iv, 2.0) == S.FAILS
    assert S.claim_verdict(iv, 1.2) == S.INCONCLUSIVE
    assert S.claim_verdict(iv, 2.0, greater=False) == S.HOLDS
    assert S.claim_verdict(iv, 0.2, greater=False) == S.FAILS


def test_paired_claim_on_data_that_refutes_the_mean():
    """MLP - linear per seed: better at 2 of 3 seeds by ~10, worse at one by 40: "MLP is better"
    (difference > 0) cannot hold; on a clearly better learner it holds."""
    mlp = np.array([-100.0, -90.0, -60.0])
    linear = mlp - np.array([-8.9, -10.6, 39.9])
    iv = S.paired_difference(mlp, linear)
    assert iv.low < 0 < iv.high
    assert S.claim_verdict(iv, 0.0) == S.INCONCLUSIVE
    better = S.paired_difference(linear + 5.0 + np.array([0.1, -0.2, 0.1]), linear)
    assert S.claim_verdict(better, 0.0) == S.HOLDS
    with pytest.raises(ValueError, match="one shape"):
        S.paired_difference(mlp, linear[:2])


def test_paired_ratio_within_threshold():
    """ "within 16% of PETS" per seed: ratios 1.107, 1.25, 1.101 -> the interval reaches past 1.16."""
    pets = np.array([-40.0, -40.0, -40.0])
    learner = pets * np.array([1.107, 1.25, 1.101])
    iv = S.paired_ratio(learner, pets)
    assert iv.estimate == pytest.approx(np.mean(learner) / np.mean(pets))
    assert S.claim_verdict(iv, 1.16, greater=False) == S.INCONCLUSIVE
    assert S.claim_verdict(S.paired_ratio(pets * 1.05, pets), 1.16, greater=False) == S.HOLDS


def test_stratified_bootstrap_resamples_within_strata():
    """Two strata of constant values: the mean of stratum means has no spread."""
    iv = S.stratified_bootstrap([np.ones(5), 3 * np.ones(7)], lambda s: (s[0].mean(1) + s[1].mean(1)) / 2, reps=200)
    assert (iv.low, iv.estimate, iv.high) == (2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="at least one row"):
        S.stratified_bootstrap([np.ones(3), np.ones(0)], lambda s: 0.0)


def test_a_bootstrap_interval_of_a_ratio_with_zero_denominators_is_open_ended():
    """Resamples whose denominator is 0 give an infinite ratio: the interval reaches inf, without
    the nan (and numpy's warning) that interpolating between two infinite draws would give."""
    den = np.array([0.0, 0.0, 0.0, 1.0])  # most resamples' mean is 0 or small

    def ratio(s):
        d = s[0].mean(axis=1)
        return np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), np.inf)

    with np.errstate(all="raise"):
        iv = S.stratified_bootstrap([den], ratio, reps=500)
    assert iv.high == np.inf and np.isfinite(iv.low) and iv.estimate == 4.0
    ones = S.stratified_bootstrap([np.ones(4)], ratio, reps=50)  # finite draws: interpolated as before
    assert (ones.low, ones.high) == (1.0, 1.0)
