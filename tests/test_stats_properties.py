"""Properties of the statistics that mutation testing found unchecked: the settings a caller
passes reach every interval, the counts of paired failures, a margin's boundary, and
references below 1 m. Public functions of wipcart.experiments.stats only."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from wipcart.experiments.stats.paired import (
    SAFETY_EVENTS_MARGIN,
    bootstrap_ci,
    compare,
    iqm,
    paired_bootstrap_ci,
    safety_non_inferiority,
    summarize,
)
from wipcart.experiments.stats.seeds import normalized_scores

# Settings unlike every default, so that an interval which dropped one of them differs.
SETTINGS = {"n_resamples": 300, "confidence": 0.8, "seed": 7}
RNG = np.random.default_rng(11)
BASELINE = RNG.gamma(4.0, 0.05, size=40)  # RMS errors (m)
CANDIDATE = BASELINE * RNG.uniform(0.6, 1.1, size=40)


def test_the_paired_interval_is_the_interval_of_the_differences_for_any_settings():
    # Drawing pair i keeps both members, so it is drawing the i-th difference.
    for statistic in (np.mean, iqm):
        paired = paired_bootstrap_ci(CANDIDATE, BASELINE, statistic, **SETTINGS)
        assert paired == bootstrap_ci(CANDIDATE - BASELINE, statistic, **SETTINGS)
    # A lower confidence gives an interval inside the higher one's, on the same resamples.
    low = paired_bootstrap_ci(CANDIDATE, BASELINE, n_resamples=300, confidence=0.5, seed=7)
    high = paired_bootstrap_ci(CANDIDATE, BASELINE, n_resamples=300, confidence=0.99, seed=7)
    assert high[0] < low[0] < low[1] < high[1]


def test_summarize_gives_both_intervals_the_settings_it_was_given():
    s = summarize(BASELINE, **SETTINGS)
    assert (s["mean_ci_low"], s["mean_ci_high"]) == bootstrap_ci(BASELINE, np.mean, **SETTINGS)
    assert (s["iqm_ci_low"], s["iqm_ci_high"]) == bootstrap_ci(BASELINE, iqm, **SETTINGS)


def test_summarize_std_is_the_sample_deviation_from_two_episodes_and_nan_for_one():
    assert summarize([1.0, 3.0])["std"] == pytest.approx(math.sqrt(2.0), rel=1e-15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # documented: NaN without numpy's ddof warning
        assert math.isnan(summarize([2.5])["std"])


def test_compare_gives_both_intervals_the_settings_it_was_given():
    r = compare(CANDIDATE, BASELINE, **SETTINGS)
    difference = paired_bootstrap_ci(CANDIDATE, BASELINE, np.mean, **SETTINGS)
    assert (r["difference_ci_low"], r["difference_ci_high"]) == difference
    # The probability of improvement is the mean of a per-episode score: 1 if the
    # candidate is lower, 1/2 on a tie; its interval resamples that score. Its resample
    # means are multiples of 1/40, so few resamples make the interval tell the settings
    # apart (with many, the quantiles land on the same multiple whatever the seed).
    few = {"n_resamples": 7, "confidence": 0.8, "seed": 7}
    r = compare(CANDIDATE, BASELINE, **few)
    score = (CANDIDATE < BASELINE) + 0.5 * (CANDIDATE == BASELINE)
    poi = bootstrap_ci(score, np.mean, **few)
    assert (r["probability_of_improvement_ci_low"], r["probability_of_improvement_ci_high"]) == poi
    assert poi != bootstrap_ci(score, np.mean, **{**few, "seed": 8})
    assert poi != bootstrap_ci(score, np.mean, **{**few, "n_resamples": 2000})
    assert poi != bootstrap_ci(score, np.mean, **{**few, "confidence": 0.95})


def test_non_inferiority_counts_failures_shared_by_both_controllers():
    candidate_failed = [1, 1, 0, 0, 1, 0]
    reference_failed = [1, 0, 1, 0, 0, 0]
    events = [0.0] * 6
    r = safety_non_inferiority(events, events, candidate_failed, reference_failed)
    assert (r["failures"], r["reference_failures"]) == (3, 2)
    assert r["failures_allowed"] == pytest.approx(2 + 2 * 6 / 1000, rel=1e-15)
    assert not r["non_inferior"]  # 3 failures against at most 2.012


def test_non_inferiority_reports_the_events_difference_and_the_bound_of_its_settings():
    candidate_events = np.array([2.0, 1.0, 0.0, 3.0, 1.0, 1.0, 0.0, 2.0])
    reference_events = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0])
    none = [0] * 8
    r = safety_non_inferiority(
        candidate_events, reference_events, none, none, n_resamples=7, seed=7
    )
    # The candidate has 5 more events over 8 episodes: a positive difference.
    assert r["events_difference"] == 5 / 8

    # Resample means are multiples of 1/8: few resamples make the bound tell settings apart.
    def bound(n_resamples, seed):
        return paired_bootstrap_ci(
            candidate_events, reference_events, n_resamples=n_resamples, seed=seed
        )[1]

    assert r["events_upper_bound"] == bound(7, 7)
    assert bound(7, 7) not in (bound(7, 8), bound(2000, 7))
    assert r["episodes"] == 8 and r["events_margin"] == SAFETY_EVENTS_MARGIN
    assert set(r) == {
        "events_difference",
        "events_upper_bound",
        "events_margin",
        "failures",
        "reference_failures",
        "failures_allowed",
        "episodes",
        "non_inferior",
        "enough_episodes",
    }


def test_an_upper_bound_exactly_at_the_events_margin_is_non_inferior():
    # One episode: every resample is that episode, so the bound is its difference, the
    # margin itself, and "at most the margin" holds.
    r = safety_non_inferiority([SAFETY_EVENTS_MARGIN], [0.0], [0], [0])
    assert r["events_upper_bound"] == SAFETY_EVENTS_MARGIN
    assert r["non_inferior"]


def test_normalized_scores_accept_references_below_one_metre():
    # Tracking RMS errors are centimetres: a reference below 1 is the usual case.
    scores = [[0.02, 0.09], [0.04, 0.03]]
    normalized = normalized_scores(scores, [[0.04, 0.06]])
    np.testing.assert_allclose(normalized, [[0.5, 1.5], [1.0, 0.5]], rtol=1e-15)
