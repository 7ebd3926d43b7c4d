"""Tests of wipcart.experiments.stats.seeds against hand values and rliable's definitions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from wipcart.experiments.stats import paired as stats
from wipcart.experiments.stats.seeds import (
    aggregate_iqm,
    aggregate_mean,
    bootstrap_matrix_ci,
    cvar,
    normalized_scores,
    performance_profile,
    performance_profile_ci,
    relative_improvement,
    relative_improvement_ci,
    seed_means,
    stratified_bootstrap_ci,
    summarize_matrix,
)


def _lognormal(shape, seed=0):
    return np.random.default_rng(seed).lognormal(mean=-2.0, sigma=0.5, size=shape)


# --- cvar ------------------------------------------------------------------------------------


def test_cvar90_of_ten_values_is_the_worst_one():
    values = np.random.default_rng(3).permutation(np.arange(1.0, 11.0))
    assert cvar(values) == 10.0  # ceil(0.1 * 10) = 1
    assert cvar(values, 0.2) == 9.5  # mean(9, 10)
    assert cvar(values, 0.3) == 9.0  # mean(8, 9, 10)
    assert cvar(values, 1.0) == 5.5  # the plain mean


def test_cvar_rounds_the_kept_count_up():
    values = [0.3, 0.1, 0.7, 0.2, 0.5, 0.4, 0.6]  # n = 7
    assert cvar(values, 0.1) == 0.7  # ceil(0.7) = 1: the maximum
    assert cvar(values, 0.3) == pytest.approx((0.7 + 0.6 + 0.5) / 3)  # ceil(2.1) = 3
    assert cvar(np.arange(15.0)) == 13.5  # ceil(1.5) = 2: mean(13, 14)


def test_cvar_ignores_float_noise_in_fraction_times_n():
    # (1 - 0.7) * 10 = 3.0000000000000004 in floats; a bare ceil would keep 4 values.
    assert (1 - 0.7) * 10 > 3
    assert cvar(np.arange(10.0), 1 - 0.7) == 8.0  # mean(7, 8, 9)
    assert 0.55 * 100 > 55
    assert cvar(np.arange(100.0), 0.55) == np.mean(np.arange(45.0, 100.0))


def test_cvar_worst_means_largest_and_pools_matrices():
    m = np.array([[0.1, 5.0, 0.2], [0.3, 0.4, 4.0]])
    assert cvar(m, 2 / 6) == 4.5  # the two largest errors, from two seeds
    assert cvar(m, 0.5) == cvar(m.ravel(), 0.5) == pytest.approx(9.4 / 3)  # 5, 4, 0.4


@pytest.mark.parametrize(
    ("values", "fraction", "match"),
    [
        ([], 0.1, "empty"),
        ([1.0, np.nan], 0.1, "NaN at flat index 1"),
        ([1.0, 2.0], 0.0, "fraction"),
        ([1.0, 2.0], 1.5, "fraction"),
    ],
)
def test_cvar_rejects_bad_input(values, fraction, match):
    with pytest.raises(ValueError, match=match):
        cvar(values, fraction)


# --- matrix validation, seed means -------------------------------------------------------------


def test_seed_means_are_row_means():
    np.testing.assert_array_equal(seed_means([[1.0, 2.0, 3.0], [4.0, 6.0, 8.0]]), [2.0, 6.0])


@pytest.mark.parametrize(
    ("scores", "match"),
    [
        (np.ones(4), "2-D.*one row"),
        (np.ones((2, 2, 2)), "2-D"),
        (np.ones((0, 3)), "at least one seed"),
        (np.ones((3, 0)), "one episode"),
        ([[1.0, 2.0, 3.0], [1.0, 2.0, np.nan]], "NaN at seed 1, episode 2"),
    ],
)
def test_matrix_validation(scores, match):
    with pytest.raises(ValueError, match=match):
        seed_means(scores)
    with pytest.raises(ValueError, match=match):
        bootstrap_matrix_ci(scores, np.mean, n_resamples=10)


def test_mapping_validation_names_the_scenario():
    with pytest.raises(ValueError, match="empty"):
        stratified_bootstrap_ci({}, aggregate_mean)
    with pytest.raises(ValueError, match=r"score_dict\['gust'\] has NaN"):
        stratified_bootstrap_ci({"flat": np.ones((1, 3)), "gust": [[1.0, np.nan]]}, aggregate_mean)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"confidence": 0.0}, "confidence"),
        ({"confidence": 1.0}, "confidence"),
        ({"n_resamples": 0}, "n_resamples"),
    ],
)
def test_bootstrap_settings_validation(kwargs, match):
    m = _lognormal((2, 5))
    for call in (
        lambda: bootstrap_matrix_ci(m, np.mean, **kwargs),
        lambda: stratified_bootstrap_ci({"a": m}, aggregate_mean, **kwargs),
        lambda: performance_profile_ci(m, [0.1], **kwargs),
        lambda: summarize_matrix(m, **kwargs),
    ):
        with pytest.raises(ValueError, match=match):
            call()


# --- bootstrap_matrix_ci ---------------------------------------------------------------------


def _scipy_percentile_ci(samples, statistic, n_resamples, seed, **options):
    """scipy's percentile bootstrap of 1-D samples, resampling the values themselves."""
    ci = scipy.stats.bootstrap(
        samples,
        statistic,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
        **options,
    ).confidence_interval
    return ci.low, ci.high


def _trim_mean_25(x, axis):
    return scipy.stats.trim_mean(x, 0.25, axis=axis)


@pytest.mark.parametrize(("statistic", "theirs"), [(np.mean, np.mean), (stats.iqm, _trim_mean_25)])
@pytest.mark.parametrize("seed", [0, 1, 42])
def test_one_row_is_exactly_the_episode_bootstrap(statistic, theirs, seed):
    row = _lognormal(37, seed)
    ours = bootstrap_matrix_ci(row[None, :], statistic, n_resamples=500, seed=seed)
    assert ours == _scipy_percentile_ci((row,), theirs, 500, seed)


@pytest.mark.parametrize(("confidence", "low", "high"), [(None, 0.91, 0.99), (0.8, 0.72, 0.86)])
def test_the_percentile_interval_covers_the_mean_as_often_as_its_level(confidence, low, high):
    # 300 normal samples of 40 episodes with a known mean: the default interval (the "95 %"
    # the tables print) covers it in about 95 % of them, an 80 % one in about 80 % (the
    # bounds are 3 binomial standard errors and the percentile method's small undercover).
    level = {} if confidence is None else {"confidence": confidence}
    covered = 0
    for k in range(300):
        x = np.random.default_rng(1000 + k).normal(1.0, 0.5, 40)
        lo, hi = stats.bootstrap_ci(x, np.mean, n_resamples=1000, seed=k, **level)
        covered += lo <= 1.0 <= hi
    assert low <= covered / 300 <= high


def test_one_column_is_exactly_the_seed_bootstrap():
    column = _lognormal(9, 5)
    ours = bootstrap_matrix_ci(column[:, None], np.mean, n_resamples=500, seed=5)
    assert ours == _scipy_percentile_ci((column,), np.mean, 500, 5)


def test_chunked_resampling_matches_unchunked_draws():
    # 300 000 values: three replicates are built per chunk, so 7 replicates take 3 chunks;
    # scipy builds all 7 at once.
    row = _lognormal(300_000, 2)
    ours = bootstrap_matrix_ci(row[None, :], np.mean, n_resamples=7, seed=3)
    assert ours == _scipy_percentile_ci((row,), np.mean, 7, 3)


@pytest.mark.parametrize("statistic", [np.mean, stats.iqm, np.median])
def test_constant_matrix_gives_a_degenerate_interval(statistic):
    assert bootstrap_matrix_ci(np.full((4, 6), 0.25), statistic, n_resamples=200) == (0.25, 0.25)


def test_replicates_keep_episode_pairing_across_seeds():
    # Row 1 is row 0 + 100 on every episode. If every drawn seed is read on the same drawn
    # episodes, the two halves of a flattened replicate differ by 0 or +-100 everywhere.
    base = np.arange(20.0)
    scores = np.stack([base, base + 100.0])

    def paired(flat):
        first, second = flat[:20], flat[20:]
        return float(np.all(np.isin(np.abs(second - first), [0.0, 100.0])))

    assert bootstrap_matrix_ci(scores, paired, n_resamples=300) == (1.0, 1.0)

    # Seeds are resampled too: the share of values from seed 1 is 0, 1/2 or 1.
    def share_of_seed_one(flat):
        return float(np.mean(flat >= 100.0))

    assert bootstrap_matrix_ci(scores, share_of_seed_one, n_resamples=300) == (0.0, 1.0)


def test_two_way_interval_is_wider_when_seeds_differ_systematically():
    rng = np.random.default_rng(11)
    offsets = np.array([0.0, 0.05, 0.10, 0.15, 0.20])[:, None]
    scores = 0.3 + offsets + 0.01 * rng.standard_normal((5, 100))
    low, high = bootstrap_matrix_ci(scores, np.mean, n_resamples=1000, seed=1)

    # Episode-only bootstrap: resample columns, keep every seed.
    draws = np.random.default_rng(1).integers(0, 100, size=(1000, 100))
    episode_only = np.quantile([scores[:, c].mean() for c in draws], [0.025, 0.975])
    pooled_low, pooled_high = stats.bootstrap_ci(scores.ravel(), np.mean, n_resamples=1000)

    assert high - low > 5 * (episode_only[1] - episode_only[0])
    assert high - low > 3 * (pooled_high - pooled_low)
    # The seed spread is what it reflects: a 5-seed mean of offsets with sd 0.079.
    assert 0.08 < high - low < 0.20
    assert low < scores.mean() < high


def test_interval_is_deterministic_for_a_seed():
    m = _lognormal((3, 40))
    assert bootstrap_matrix_ci(m, stats.iqm, seed=4) == bootstrap_matrix_ci(m, stats.iqm, seed=4)
    assert bootstrap_matrix_ci(m, stats.iqm, seed=4) != bootstrap_matrix_ci(m, stats.iqm, seed=5)


# --- aggregates and the stratified bootstrap ---------------------------------------------------


def test_aggregates_of_a_hand_case():
    a = np.array([[1.0, 2.0], [3.0, 4.0]])  # mean 2.5
    b = np.array([[10.0, 20.0, 30.0]])  # mean 20
    assert aggregate_mean([a, b]) == 11.25  # scenarios weigh the same
    # Pooled 1, 2, 3, 4, 10, 20, 30: n = 7 trims one value per end.
    assert aggregate_iqm([a, b]) == pytest.approx(7.8)


@pytest.mark.parametrize("aggregate", [aggregate_mean, aggregate_iqm])
def test_an_aggregate_along_an_axis_is_each_batch_elements_own(aggregate):
    # The bootstrap calls the aggregates once on all replicates (axis=-1): each replicate
    # must get, to the last bit, what it gets alone.
    a, b = _lognormal((7, 3, 20), 1), _lognormal((7, 1, 13), 2)
    batched = aggregate([a.reshape(7, -1), b.reshape(7, -1)], axis=-1)
    assert batched.tolist() == [aggregate([a[i], b[i]]) for i in range(7)]


@pytest.mark.parametrize("aggregate", [aggregate_mean, aggregate_iqm])
def test_a_vectorized_aggregate_gives_the_per_replicate_interval(aggregate):
    score_dict = {"a": _lognormal((3, 20), 1), "b": _lognormal((1, 13), 2)}
    per_replicate = stratified_bootstrap_ci(score_dict, lambda ms: aggregate(ms), seed=3)
    assert stratified_bootstrap_ci(score_dict, aggregate, seed=3) == per_replicate


@pytest.mark.filterwarnings("error")  # one replicate has no standard error: nothing warns
def test_stratified_single_replicate_by_hand():
    a = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    b = np.array([[10.0, 20.0, 30.0, 40.0]])
    # The documented draw order: every scenario's columns, then every scenario's rows.
    rng = np.random.default_rng(7)
    cols_a, cols_b = rng.integers(0, 3, size=3), rng.integers(0, 4, size=4)
    rows_a, rows_b = rng.integers(0, 2, size=2), rng.integers(0, 1, size=1)
    replicate = [a[rows_a][:, cols_a], b[rows_b][:, cols_b]]
    for aggregate in (aggregate_mean, aggregate_iqm):
        value = aggregate(replicate)
        ci = stratified_bootstrap_ci({"a": a, "b": b}, aggregate, n_resamples=1, seed=7)
        assert ci == (value, value)


@pytest.mark.parametrize(("aggregate", "point"), [(aggregate_mean, 11.25), (aggregate_iqm, 7.8)])
def test_stratified_interval_contains_the_hand_point_estimate(aggregate, point):
    score_dict = {"a": [[1.0, 2.0], [3.0, 4.0]], "b": [[10.0, 20.0, 30.0]]}
    assert aggregate(list(score_dict.values())) == pytest.approx(point)
    low, high = stratified_bootstrap_ci(score_dict, aggregate, n_resamples=2000)
    assert low < point < high


def test_stratified_with_one_scenario_is_the_matrix_bootstrap():
    m = _lognormal((4, 30), 8)
    assert stratified_bootstrap_ci({"a": m}, aggregate_iqm, seed=2) == bootstrap_matrix_ci(
        m, stats.iqm, seed=2
    )


def test_stratified_resamples_each_scenario_on_its_own():
    # A 1x1 scenario is fixed in every replicate (and draws nothing), so the interval of the
    # mean of the two scenario means is (c + interval of b) / 2.
    b = _lognormal((3, 25), 9)
    low_b, high_b = bootstrap_matrix_ci(b, np.mean, seed=6)
    low, high = stratified_bootstrap_ci({"a": [[0.5]], "b": b}, aggregate_mean, seed=6)
    assert low == pytest.approx((0.5 + low_b) / 2, rel=1e-12)
    assert high == pytest.approx((0.5 + high_b) / 2, rel=1e-12)


# --- normalized scores -----------------------------------------------------------------------


def test_normalized_scores_divide_by_the_reference_on_the_same_episode():
    scores = [[1.0, 2.0, 4.0], [2.0, 2.0, 2.0]]
    expected = [[0.5, 0.5, 0.5], [1.0, 0.5, 0.25]]
    np.testing.assert_array_equal(normalized_scores(scores, [[2.0, 4.0, 8.0]]), expected)
    np.testing.assert_array_equal(normalized_scores(scores, [2.0, 4.0, 8.0]), expected)


@pytest.mark.parametrize(
    ("reference", "match"),
    [
        ([[2.0, 0.0, 8.0]], "finite and > 0.*episode 1"),
        ([[2.0, 4.0, -1.0]], "finite and > 0.*episode 2"),
        ([[np.inf, 4.0, 8.0]], "finite and > 0.*episode 0"),
        ([[2.0, 4.0]], "3 episodes but reference_scores 2"),
        ([[2.0, 4.0, 8.0], [2.0, 4.0, 8.0]], "one row"),
        ([[2.0, np.nan, 8.0]], r"reference_scores has NaN"),
    ],
)
def test_normalized_scores_reject_bad_references(reference, match):
    with pytest.raises(ValueError, match=match):
        normalized_scores([[1.0, 2.0, 4.0]], reference)


# --- performance profiles --------------------------------------------------------------------

PROFILE_TABLE = np.array([[0.1, 0.2, 0.3], [0.2, 0.4, 0.5]])


def test_performance_profile_of_a_hand_table():
    profile = performance_profile(PROFILE_TABLE, [0.05, 0.2, 0.3, 0.45, 1.0])
    np.testing.assert_array_equal(profile, [0.0, 3 / 6, 4 / 6, 5 / 6, 1.0])  # ties count


def test_performance_profile_pools_scenarios():
    score_dict = {"a": PROFILE_TABLE, "b": [[0.25, 0.6]]}
    np.testing.assert_array_equal(performance_profile(score_dict, [0.25, 0.5]), [4 / 8, 7 / 8])


def test_performance_profile_is_one_minus_rliables_score_distribution():
    x = np.round(_lognormal((3, 50), 4), 2)  # rounding makes ties with tau
    taus = np.linspace(0.0, 0.5, 26)
    rliable = np.array([np.mean(x > tau) for tau in taus])  # rliable's run_score_deviation
    np.testing.assert_allclose(performance_profile(x, taus), 1.0 - rliable)


def test_performance_profile_ci_of_one_row_is_the_episode_bootstrap_of_the_indicator():
    row = _lognormal(40, 6)
    low, high = performance_profile_ci(row[None, :], [0.1, 0.15], n_resamples=500, seed=3)
    for k, tau in enumerate([0.1, 0.15]):
        assert (low[k], high[k]) == _scipy_percentile_ci((row <= tau,), np.mean, 500, 3)


def test_performance_profile_ci_brackets_the_profile_and_is_monotone():
    score_dict = {"a": _lognormal((5, 30), 1), "b": _lognormal((1, 30), 2)}
    taus = np.linspace(0.05, 0.3, 11)
    profile = performance_profile(score_dict, taus)
    low, high = performance_profile_ci(score_dict, taus, n_resamples=500)
    assert np.all(low <= profile) and np.all(profile <= high)
    assert np.all(np.diff(low) >= 0) and np.all(np.diff(high) >= 0)
    single_low, _ = performance_profile_ci({"a": score_dict["a"]}, taus, n_resamples=500)
    np.testing.assert_array_equal(
        single_low, performance_profile_ci(score_dict["a"], taus, n_resamples=500)[0]
    )


def test_performance_profile_ci_of_a_constant_matrix_is_degenerate():
    low, high = performance_profile_ci(np.full((3, 8), 0.2), [0.1, 0.2, 0.3], n_resamples=100)
    np.testing.assert_array_equal(low, [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(high, [0.0, 1.0, 1.0])


@pytest.mark.parametrize("taus", [[], [[0.1, 0.2]], [0.1, np.nan]])
def test_performance_profile_rejects_bad_taus(taus):
    with pytest.raises(ValueError, match="taus"):
        performance_profile(PROFILE_TABLE, taus)
    with pytest.raises(ValueError, match="taus"):
        performance_profile_ci(PROFILE_TABLE, taus, n_resamples=10)


# --- summarize_matrix ------------------------------------------------------------------------


def test_summarize_matrix_fields():
    m = np.array([[0.1, 0.2, 0.3, 0.4], [0.5, 0.6, 0.7, 2.0]])
    s = summarize_matrix(m, n_resamples=300, seed=2)
    assert s["mean"] == pytest.approx(0.6)
    assert s["iqm"] == pytest.approx(0.45)  # mean(0.3, 0.4, 0.5, 0.6)
    assert s["cvar90"] == 2.0  # ceil(0.8) = 1 value
    assert (s["seeds"], s["episodes"]) == (2, 4)
    assert s["seed_means"] == pytest.approx([0.25, 0.95])
    assert s["mean_ci_low"] <= s["mean"] <= s["mean_ci_high"]
    assert s["iqm_ci_low"] <= s["iqm"] <= s["iqm_ci_high"]


def test_summarize_matrix_intervals_of_two_constant_seeds_are_exact():
    # Seeds constant at 1 and 3: a replicate draws both rows equal (probability 1/4 each) or
    # one of each (1/2), so its mean and its IQM (the middle of 1, 1, 1, 1, 3, 3, 3, 3) are
    # 1, 2 or 3 with probabilities 1/4, 1/2, 1/4. With 20 000 replicates the 2.5 % and 97.5 %
    # quantiles lie deep in the runs of 1s and 3s, the 30 % and 70 % ones in the run of 2s
    # (both ~15 standard deviations of the empirical share inside).
    m = np.array([[1.0] * 4, [3.0] * 4])
    for confidence, interval in ((0.95, (1.0, 3.0)), (0.4, (2.0, 2.0))):
        s = summarize_matrix(m, n_resamples=20_000, confidence=confidence)
        assert (s["mean_ci_low"], s["mean_ci_high"]) == interval
        assert (s["iqm_ci_low"], s["iqm_ci_high"]) == interval


def test_summarize_one_row_is_scipys_episode_bootstrap():
    row = _lognormal(30, 12)
    s = summarize_matrix(row[None, :], n_resamples=400)
    for key, statistic in (("mean", np.mean), ("iqm", _trim_mean_25)):
        assert (s[f"{key}_ci_low"], s[f"{key}_ci_high"]) == _scipy_percentile_ci(
            (row,), statistic, 400, 0
        )


def test_the_improvement_interval_of_one_row_is_the_paired_episode_bootstrap():
    rng = np.random.default_rng(5)
    ref = rng.uniform(0.2, 1.0, size=(1, 30))
    x = ref * rng.uniform(0.3, 1.2, size=(1, 30))
    idx = np.arange(30, dtype=float)

    def gain(draw: np.ndarray) -> float:  # the statistic on a resample of episode indices
        i = draw.astype(int)
        return 1.0 - x[0, i].mean() / ref[0, i].mean()

    assert relative_improvement(x, ref) == pytest.approx([gain(idx)])
    assert relative_improvement_ci(x, ref, seed=3) == pytest.approx(
        stats.bootstrap_ci(idx, gain, seed=3)
    )

    # scipy's own paired bootstrap of the two rows, one gain per resample.
    def gain_along(a, b, axis):
        return 1.0 - a.mean(axis=axis) / b.mean(axis=axis)

    expected = _scipy_percentile_ci((x[0], ref[0]), gain_along, 2000, 3, paired=True)
    assert relative_improvement_ci(x, ref, seed=3) == expected


def test_the_improvement_interval_of_proportional_seeds_is_the_seeds_range():
    # Each seed a constant fraction of the reference on every episode: drawing episodes
    # changes no gain, and two seeds give both-equal draws with probability 1/4 each.
    ref = np.array([[1.0, 2.0, 3.0, 4.0]])
    x = np.vstack([0.5 * ref, 1.0 * ref])
    assert relative_improvement(x, ref) == pytest.approx([0.5, 0.0])
    assert relative_improvement_ci(x, ref) == pytest.approx((0.0, 0.5))
    with pytest.raises(ValueError, match=r"one row on the same 4 episodes"):
        relative_improvement_ci(x, np.ones((1, 3)))
