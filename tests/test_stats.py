"""Tests of wipcart.experiments.stats.paired against hand-computed values."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.stats

from wipcart.experiments.stats import paired as stats
from wipcart.experiments.stats.paired import (
    bootstrap_ci,
    compare,
    iqm,
    paired_bootstrap_ci,
    paired_failures,
    probability_of_improvement,
    summarize,
)


def _trim_mean_25(x, axis):
    return scipy.stats.trim_mean(x, 0.25, axis=axis)


# --- iqm -------------------------------------------------------------------------------------


def test_iqm_of_one_to_eight_is_mean_of_middle_four():
    assert iqm(np.arange(1, 9)) == 4.5  # mean(3, 4, 5, 6)


def test_iqm_of_four_values_keeps_middle_two():
    assert iqm([1, 2, 3, 100]) == 2.5  # mean(2, 3)


def test_iqm_ignores_one_huge_outlier_unlike_mean():
    values = [1, 2, 3, 4, 5, 6, 7, 1e6]
    assert iqm(values) == 4.5
    assert np.mean(values) > 1e5


def test_iqm_is_order_independent():
    assert iqm([100, 3, 1, 2]) == 2.5


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ([1, 2, 30], 11.0),  # n < 4 trims nothing: the plain mean
        ([1, 2, 3, 4, 50], 3.0),  # int(1.25) = 1 trimmed per end: mean(2, 3, 4)
        ([1, 2, 3, 4, 5, 60], 3.5),  # int(1.5) = 1 per end: mean(2, 3, 4, 5)
        ([-70, 2, 3, 4, 5, 6, 70], 4.0),  # int(1.75) = 1 per end: mean(2, ..., 6)
    ],
)
def test_iqm_trimming_when_n_not_divisible_by_four(values, expected):
    assert iqm(values) == expected


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8, 9, 50, 101])
def test_iqm_along_an_axis_is_each_samples_own_iqm(n):
    # The bootstrap calls iqm once on all resamples (axis=-1): each row must get, to the last
    # bit, what it gets alone, or the vectorized interval would not be the per-resample one.
    m = np.random.default_rng(n).lognormal(size=(6, n))
    assert iqm(m, axis=-1).tolist() == [iqm(row) for row in m]
    assert iqm(m, axis=0).tolist() == [iqm(col) for col in m.T]


# --- bootstrap_ci ----------------------------------------------------------------------------
# For values [0, 1] the resampled means are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4.
# With 20000 resamples the empirical share of 0s (and of 1s) is 0.25 +- 0.003 (one sd), so:
# - confidence 0.95 asks for the 2.5 % and 97.5 % quantiles, which lie deep inside the
#   runs of 0s and of 1s: the CI is exactly (0, 1);
# - confidence 0.4 asks for the 30 % and 70 % quantiles, both more than 15 sd inside the
#   run of 0.5s (which spans about 25 % .. 75 %): the CI is exactly (0.5, 0.5).


def test_bootstrap_ci_two_point_sample_wide_interval_is_exact():
    assert bootstrap_ci([0.0, 1.0], np.mean, n_resamples=20000, confidence=0.95) == (0.0, 1.0)


def test_bootstrap_ci_splits_the_tail_mass_evenly():
    # confidence 0.6 asks for the 20 % and 80 % quantiles, ~16 sd inside the runs of 0s and
    # of 1s: (0, 1). Cutting the whole 40 % from each tail would give (0.5, 0.5) instead.
    assert bootstrap_ci([0.0, 1.0], np.mean, n_resamples=20000, confidence=0.6) == (0.0, 1.0)


def test_bootstrap_ci_two_point_sample_narrow_interval_is_exact():
    assert bootstrap_ci([0.0, 1.0], np.mean, n_resamples=20000, confidence=0.4) == (0.5, 0.5)


def test_bootstrap_ci_contains_sample_mean_of_normal_sample():
    x = np.random.default_rng(1).normal(3.0, 1.0, size=200)
    low, high = bootstrap_ci(x, np.mean)
    assert low < np.mean(x) < high
    # The normal-theory 95 % half-width, 1.96 s / sqrt(n), within 5 % (a 90 % interval
    # would be 16 % narrower): the default level is 95 %.
    assert (high - low) / 2.0 == pytest.approx(1.96 * np.std(x) / np.sqrt(len(x)), rel=0.05)


def test_bootstrap_ci_width_shrinks_like_inverse_sqrt_n():
    rng = np.random.default_rng(2)
    low_100, high_100 = bootstrap_ci(rng.normal(size=100), np.mean)
    low_400, high_400 = bootstrap_ci(rng.normal(size=400), np.mean)
    ratio = (high_100 - low_100) / (high_400 - low_400)
    assert 1.6 < ratio < 2.4  # sqrt(400 / 100) = 2


def test_bootstrap_ci_same_seed_same_interval_other_seed_differs():
    x = np.random.default_rng(3).normal(size=50)
    assert bootstrap_ci(x, iqm, seed=7) == bootstrap_ci(x, iqm, seed=7)
    assert bootstrap_ci(x, iqm, seed=7) != bootstrap_ci(x, iqm, seed=8)


def test_bootstrap_ci_of_constant_sample_is_degenerate():
    assert bootstrap_ci([2.5] * 9, np.mean) == (2.5, 2.5)
    low, high = bootstrap_ci([0.1] * 7, iqm)
    assert low == high == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("statistic", "theirs"),
    [
        (np.mean, np.mean),
        (iqm, _trim_mean_25),
        (lambda v: float(np.max(v) - np.min(v)), lambda x, axis: np.ptp(x, axis=axis)),
    ],
)
def test_bootstrap_ci_is_scipys_percentile_bootstrap_of_the_sample(statistic, theirs):
    # scipy resampling the values themselves with the same Generator: the same interval to
    # the last bit, whether ours is called once on all resamples (it takes axis) or on each.
    x = np.random.default_rng(5).lognormal(size=41)
    expected = scipy.stats.bootstrap(
        (x,), theirs, n_resamples=700, method="percentile", rng=np.random.default_rng(9)
    ).confidence_interval
    assert bootstrap_ci(x, statistic, n_resamples=700, seed=9) == (expected.low, expected.high)


def test_a_statistic_without_a_signature_is_called_on_each_resample():
    # The builtin max has no inspectable signature, so it cannot be asked for axis.
    x = [0.0, 1.0, 2.0, 5.0]
    assert bootstrap_ci(x, max, n_resamples=300) == bootstrap_ci(x, np.max, n_resamples=300)


def test_bootstrap_ci_accepts_any_scalar_statistic():
    # The maximum of a resample of [0, 1, 2] is 0 with probability 1/27, 1 with 7/27 and
    # 2 with 19/27, so the 10 % quantile is 1 and the 90 % quantile is 2 (both far from
    # the run boundaries at 3.7 % and 29.6 % compared with the sampling noise).
    assert bootstrap_ci([0.0, 1.0, 2.0], np.max, n_resamples=5000, confidence=0.8) == (1.0, 2.0)


# --- paired_bootstrap_ci ---------------------------------------------------------------------


def test_paired_ci_of_constant_shift_is_the_shift():
    b = np.arange(10) * 0.25
    assert paired_bootstrap_ci(b + 1.0, b) == (1.0, 1.0)


def test_paired_ci_resamples_pairs_jointly():
    # a and b vary a lot across episodes but their difference is constant; an unpaired
    # resampling would give a wide interval, the paired one must be degenerate.
    b = np.random.default_rng(4).uniform(0.0, 10.0, size=30).round(2)
    a = b + 0.5
    low, high = paired_bootstrap_ci(a, b)
    assert low == pytest.approx(0.5) and high == pytest.approx(0.5)


def test_paired_ci_uses_the_given_statistic():
    # Differences [0, 0, 0, 0, 0, 0, 0, 10]: the IQM of any resample ignores a single 10
    # unless it is drawn at least 3 times of 8, which the 2.5 % quantile never sees.
    # The mean's interval reaches higher (a single 10 moves it by 1.25).
    a = [1, 2, 3, 4, 5, 6, 7, 18]
    b = [1, 2, 3, 4, 5, 6, 7, 8]
    ci = paired_bootstrap_ci(a, b, iqm)
    assert ci[0] == 0.0
    assert ci[1] < paired_bootstrap_ci(a, b, np.mean)[1]


def test_paired_ci_is_scipys_paired_bootstrap():
    rng = np.random.default_rng(6)
    b = rng.uniform(0.2, 1.0, size=25)
    a = b * rng.uniform(0.5, 1.5, size=25)
    expected = scipy.stats.bootstrap(
        (a, b),
        lambda x, y, axis: np.mean(x - y, axis=axis),
        paired=True,
        n_resamples=2000,
        method="percentile",
        rng=np.random.default_rng(2),
    ).confidence_interval
    assert paired_bootstrap_ci(a, b, seed=2) == (expected.low, expected.high)


# --- probability_of_improvement --------------------------------------------------------------


def test_probability_of_improvement_counts_ties_as_half():
    # Episodes: 1 < 2 wins, 2 = 2 ties, 3 > 1 loses, 4 < 5 wins.
    assert probability_of_improvement([1, 2, 3, 4], [2, 2, 1, 5]) == 0.625


def test_probability_of_improvement_is_complementary():
    c, b = [1, 2, 3, 4], [2, 2, 1, 5]
    assert probability_of_improvement(b, c) == 1.0 - probability_of_improvement(c, b)


def test_probability_of_improvement_extremes():
    assert probability_of_improvement([1, 1], [2, 2]) == 1.0
    assert probability_of_improvement([3, 3], [2, 2]) == 0.0
    assert probability_of_improvement([2, 2], [2, 2]) == 0.5


# --- summarize -------------------------------------------------------------------------------


def test_summarize_hand_values():
    s = summarize([1.0, 2.0, 3.0, 4.0, 100.0], n_resamples=200)
    assert set(s) == {
        "mean",
        "mean_ci_low",
        "mean_ci_high",
        "iqm",
        "iqm_ci_low",
        "iqm_ci_high",
        "std",
        "median",
        "n",
    }
    assert s["mean"] == 22.0
    assert s["iqm"] == 3.0  # one value trimmed per end: mean(2, 3, 4)
    assert s["median"] == 3.0
    assert s["n"] == 5
    # Deviations from 22: -21, -20, -19, -18, 78; squares sum to 7610; / 4 = 1902.5.
    assert s["std"] == pytest.approx(math.sqrt(1902.5))
    assert s["mean_ci_low"] <= s["mean"] <= s["mean_ci_high"]
    assert s["iqm_ci_low"] <= s["iqm"] <= s["iqm_ci_high"]


def test_summarize_single_episode():
    s = summarize([0.3])
    assert s["mean"] == s["mean_ci_low"] == s["mean_ci_high"] == 0.3
    assert s["iqm"] == s["iqm_ci_low"] == s["iqm_ci_high"] == 0.3
    assert math.isnan(s["std"])
    assert s["n"] == 1


def test_summarize_intervals_are_scipys_on_the_same_resamples():
    x = np.random.default_rng(8).lognormal(size=60)
    s = summarize(x, n_resamples=500, seed=4)
    for key, statistic in (("mean", np.mean), ("iqm", _trim_mean_25)):
        ci = scipy.stats.bootstrap(
            (x,), statistic, n_resamples=500, method="percentile", rng=np.random.default_rng(4)
        ).confidence_interval
        assert (s[f"{key}_ci_low"], s[f"{key}_ci_high"]) == (ci.low, ci.high)


# --- compare ---------------------------------------------------------------------------------


def test_compare_clearly_better_candidate():
    baseline = [1.0, 2.0, 3.0, 4.0]
    candidate = [0.5, 1.0, 1.5, 2.0]  # half the error in every episode
    c = compare(candidate, baseline)
    assert c["mean_difference"] == -1.25  # mean(-0.5, -1, -1.5, -2)
    assert c["relative_change"] == -0.5  # -1.25 / 2.5
    # Every difference is negative, so every resampled mean is in [-2, -0.5].
    assert -2.0 <= c["difference_ci_low"] <= c["difference_ci_high"] <= -0.5
    assert c["probability_of_improvement"] == 1.0
    assert c["probability_of_improvement_ci_low"] == c["probability_of_improvement_ci_high"] == 1.0
    assert c["significant"] is True


def test_compare_identical_arrays_not_significant():
    x = [0.2, 0.4, 0.1, 0.3]
    c = compare(x, x)
    assert c["mean_difference"] == 0.0
    assert (c["difference_ci_low"], c["difference_ci_high"]) == (0.0, 0.0)
    assert c["relative_change"] == 0.0
    assert c["probability_of_improvement"] == 0.5
    assert c["significant"] is False


def test_compare_ci_straddling_zero_not_significant():
    # Differences [-1, 1, -1, 1, ...]: the interval of the mean is symmetric about 0.
    baseline = [2.0] * 20
    candidate = [1.0, 3.0] * 10
    c = compare(candidate, baseline)
    assert c["difference_ci_low"] < 0.0 < c["difference_ci_high"]
    assert c["probability_of_improvement"] == 0.5
    assert c["probability_of_improvement_ci_low"] < 0.5 < c["probability_of_improvement_ci_high"]
    assert c["significant"] is False


def test_compare_worse_candidate_is_significant_with_positive_difference():
    c = compare([2.0, 3.0, 4.0], [1.0, 1.0, 1.0])
    assert c["mean_difference"] == 2.0
    assert c["relative_change"] == 2.0
    assert c["difference_ci_low"] >= 1.0
    assert c["probability_of_improvement"] == 0.0
    assert c["significant"] is True


def test_compare_relative_change_nan_for_zero_baseline_mean():
    c = compare([1.0, 1.0], [0.0, 0.0])
    assert c["mean_difference"] == 1.0
    assert math.isnan(c["relative_change"])


# --- paired_failures -------------------------------------------------------------------------


def test_paired_failures_hand_value():
    # 9 episodes failed only by the candidate, 4 only by the baseline, 2 by both, 85 by
    # neither: p = 2 (C(13,0) + ... + C(13,4)) / 2^13 = 2 * 1093 / 8192.
    candidate = [1] * 9 + [0] * 4 + [1] * 2 + [0] * 85
    baseline = [0] * 9 + [1] * 4 + [1] * 2 + [0] * 85
    result = paired_failures(candidate, baseline)
    assert result == {
        "only_candidate": 9,
        "only_baseline": 4,
        "both": 2,
        "p_value": 2 * 1093 / 8192,
    }


@pytest.mark.parametrize(("b", "c"), [(1, 0), (5, 0), (3, 7), (12, 7), (20, 20), (600, 500)])
def test_paired_failures_is_the_exact_binomial_tail_and_is_symmetric(b, c):
    x = [1] * b + [0] * c + [0] * 10
    y = [0] * b + [1] * c + [0] * 10
    # The closed form in exact rationals: min(1, 2 P(X <= min(b, c))), X ~ Binomial(b + c, 1/2).
    tail = Fraction(sum(math.comb(b + c, i) for i in range(min(b, c) + 1)), 2 ** (b + c))
    # scipy sums the binomial pmf in floats: equal up to a few roundings, not to the bit.
    assert paired_failures(x, y)["p_value"] == pytest.approx(float(min(1, 2 * tail)), rel=1e-12)
    assert paired_failures(y, x)["p_value"] == paired_failures(x, y)["p_value"]


def test_paired_failures_without_discordant_pairs_is_one():
    assert paired_failures([0, 1, 0], [0, 1, 0])["p_value"] == 1.0
    assert paired_failures([False] * 4, [False] * 4)["p_value"] == 1.0


def test_paired_failures_rejects_non_binary_values():
    with pytest.raises(ValueError, match=r"baseline must hold 0 .* got 2.0 at index 1"):
        paired_failures([0, 1], [0, 2])


# --- errors ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda: iqm([]),
        lambda: bootstrap_ci([], np.mean),
        lambda: summarize([]),
    ],
)
def test_empty_input_raises(call):
    with pytest.raises(ValueError, match="values is empty"):
        call()


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5, -0.1, math.nan])
def test_bad_confidence_raises(confidence):
    with pytest.raises(ValueError, match=r"confidence must be in the open interval \(0, 1\)"):
        bootstrap_ci([1.0, 2.0], np.mean, confidence=confidence)


@pytest.mark.parametrize("n_resamples", [0, -5])
def test_bad_n_resamples_raises(n_resamples):
    with pytest.raises(ValueError, match="n_resamples must be at least 1"):
        bootstrap_ci([1.0, 2.0], np.mean, n_resamples=n_resamples)


def test_not_one_dimensional_raises():
    with pytest.raises(ValueError, match=r"values must be a 1-D array.*\(2, 2\)"):
        bootstrap_ci([[1.0, 2.0], [3.0, 4.0]], np.mean)


def test_iqm_without_axis_needs_a_one_dimensional_sample():
    with pytest.raises(ValueError, match=r"values must be a 1-D array.*\(2, 2\)"):
        iqm([[1.0, 2.0], [3.0, 4.0]])


def test_nan_in_values_raises():
    with pytest.raises(ValueError, match="values contains NaN at index 1"):
        bootstrap_ci([1.0, math.nan, 2.0], np.mean)
    with pytest.raises(ValueError, match="values contains NaN"):
        iqm([math.nan])


@pytest.mark.parametrize(
    ("candidate", "baseline", "name"),
    [([1.0, math.nan], [1.0, 2.0], "candidate"), ([1.0, 2.0], [math.nan, 2.0], "baseline")],
)
def test_nan_names_the_offending_input(candidate, baseline, name):
    with pytest.raises(ValueError, match=f"^{name} contains NaN"):
        compare(candidate, baseline)
    with pytest.raises(ValueError, match=f"^{name} contains NaN"):
        probability_of_improvement(candidate, baseline)


def test_nan_in_paired_ci_names_b():
    with pytest.raises(ValueError, match=r"^b contains NaN at index 0"):
        paired_bootstrap_ci([1.0], [math.nan])


def test_length_mismatch_raises_with_both_lengths():
    with pytest.raises(ValueError, match=r"len\(a\) = 3 and len\(b\) = 2"):
        paired_bootstrap_ci([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"len\(candidate\) = 1 and len\(baseline\) = 2"):
        probability_of_improvement([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"len\(candidate\) = 2 and len\(baseline\) = 3"):
        compare([1.0, 2.0], [1.0, 2.0, 3.0])


def test_non_inferiority_holds_at_the_margins_and_fails_just_past_them():
    n = stats.NON_INFERIORITY_EPISODES
    ref_events = np.zeros(n)
    ref_failed = np.zeros(n)
    # Two more failures in 1000 episodes are allowed, three are not.
    for extra, ok in ((2, True), (3, False)):
        failed = np.zeros(n)
        failed[:extra] = 1
        r = stats.safety_non_inferiority(ref_events, ref_events, failed, ref_failed)
        assert r["failures"] == extra and r["failures_allowed"] == 2.0
        assert r["non_inferior"] is ok and r["enough_episodes"]
    # A constant difference of events has a degenerate bootstrap: the bound is the
    # difference itself: 0.029 passes the 0.03 margin and 0.031 fails it.
    for delta, ok in ((0.029, True), (0.031, False)):
        r = stats.safety_non_inferiority(ref_events + delta, ref_events, ref_failed, ref_failed)
        assert r["events_upper_bound"] == pytest.approx(delta, abs=1e-12)
        assert r["non_inferior"] is ok


def test_non_inferiority_scales_the_failure_margin_and_says_when_episodes_are_too_few():
    r = stats.safety_non_inferiority([0.0] * 100, [0.0] * 100, [0] * 100, [0] * 100)
    assert r["failures_allowed"] == pytest.approx(0.2) and not r["enough_episodes"]
    with pytest.raises(ValueError, match="same episodes"):
        stats.safety_non_inferiority([0.0] * 100, [0.0] * 100, [0] * 99, [0] * 99)
