"""Statistics for paired, lower-is-better episode metrics (tracking errors in metres).

The harness evaluates every controller on the same episodes (same seeds and
sampled parameters), so two controllers' metrics are paired samples: episode
``i`` of the candidate and episode ``i`` of the baseline faced the same
conditions. Comparisons therefore work on per-episode differences and resample
episode indices jointly, which removes the between-episode variance that an
unpaired comparison would carry.

Confidence intervals are percentile bootstrap intervals (Efron & Tibshirani
1993), :func:`scipy.stats.bootstrap`'s with ``method='percentile'``: ``n_resamples``
resamples of the episodes with replacement, the statistic on each, and the
``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of those values
(linear interpolation). They are drawn by the package's one engine
(:mod:`.resampling`), a 1-D sample being one row of its two-way resample, and are
deterministic for a given ``seed``.

Robust aggregates follow rliable (Agarwal et al. 2021, "Deep Reinforcement
Learning at the Edge of the Statistical Precipice"): the interquartile mean
and the probability of improvement.

Inputs are 1-D arrays of finite episode metrics. A NaN raises
:class:`ValueError` rather than being dropped: metrics of finished episodes are
never NaN, so one indicates a bug upstream, and dropping it would silently
break the pairing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.stats
from numpy.typing import ArrayLike, NDArray

from wipcart.experiments.stats.resampling import flat_statistic, percentile_interval

Statistic = Callable[[NDArray[np.float64]], float]


def _as_sample(values: ArrayLike, name: str, *, one_d: bool = True) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 and (one_d or x.ndim == 0):
        raise ValueError(f"{name} must be a 1-D array of episode metrics, got shape {x.shape}")
    if x.size == 0:
        raise ValueError(f"{name} is empty; at least one episode metric is needed")
    if np.isnan(x).any():
        raise ValueError(
            f"{name} contains NaN at index {int(np.flatnonzero(np.isnan(x))[0])}; "
            "metrics of finished episodes are never NaN"
        )
    return x


def _as_pair(
    a: ArrayLike, b: ArrayLike, name_a: str, name_b: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x = _as_sample(a, name_a)
    y = _as_sample(b, name_b)
    if x.size != y.size:
        raise ValueError(
            f"paired samples need equal lengths, got len({name_a}) = {x.size} "
            f"and len({name_b}) = {y.size}"
        )
    return x, y


def _improvement_scores(
    candidate: NDArray[np.float64], baseline: NDArray[np.float64]
) -> NDArray[np.float64]:
    # Per-episode score whose mean is the probability of improvement; keeping it
    # per episode lets the bootstrap resample it like any other paired metric.
    return (candidate < baseline) + 0.5 * (candidate == baseline)


def iqm(values: ArrayLike, *, axis: int | None = None) -> float | NDArray[np.float64]:
    """Return the interquartile mean (IQM) of ``values``: ``scipy.stats.trim_mean(values, 0.25)``.

    The IQM is the mean of the middle 50 % of the sorted values, as in rliable
    (Agarwal et al. 2021).

    Parameters
    ----------
    values : array_like
        1-D sample without NaN; with ``axis``, an array of samples along that axis.
    axis : int, optional
        The axis holding each sample: one IQM per index of the other axes, as
        :func:`scipy.stats.trim_mean`; taking it makes :func:`iqm` a vectorized
        statistic of :func:`bootstrap_ci`.

    Returns
    -------
    float or numpy.ndarray
        Mean of the values left after trimming; an array if ``axis`` is given.

    Raises
    ------
    ValueError
        If ``values`` is not 1-D (without ``axis``), is empty or contains NaN.

    Notes
    -----
    ``k = int(0.25 * n)`` values are trimmed from each end of the sorted
    sample, so exactly the middle half is kept only when ``n`` is divisible by
    4; otherwise slightly more than half is kept. For example ``n = 5, 6, 7``
    trim one value from each end (keeping 3, 4 and 5 values), and ``n < 4``
    trims nothing, so the IQM is then the plain mean.

    Examples
    --------
    >>> iqm([1, 2, 3, 100])
    2.5
    """
    x = _as_sample(values, "values", one_d=axis is None)
    if axis is None:
        return float(scipy.stats.trim_mean(x, 0.25))
    return np.asarray(scipy.stats.trim_mean(x, 0.25, axis=axis), dtype=np.float64)


def bootstrap_ci(
    values: ArrayLike,
    statistic: Statistic,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Return the percentile bootstrap confidence interval of ``statistic(values)``.

    Parameters
    ----------
    values : array_like
        1-D sample without NaN, one value per episode.
    statistic : callable
        Maps a 1-D float array to a scalar, e.g. :func:`numpy.mean` or :func:`iqm`.
        If it takes ``axis`` (scipy.stats.bootstrap's rule), it is called once on
        all resamples, ``axis=-1``, and must give each row what it gives that row
        alone; otherwise it is called on each resample.
    n_resamples : int, default 2000
        Number of bootstrap resamples, each of ``len(values)`` values drawn with
        replacement.
    confidence : float, default 0.95
        Coverage of the interval, in the open interval (0, 1).
    seed : int, default 0
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same
        interval.

    Returns
    -------
    tuple of float
        ``(low, high)``, the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2``
        quantiles of the bootstrap distribution of the statistic.

    Raises
    ------
    ValueError
        If ``values`` is not 1-D, is empty or contains NaN, if ``confidence`` is
        not in (0, 1), or if ``n_resamples < 1``.

    Notes
    -----
    For a constant sample every resample equals the sample, so the interval is
    ``(s, s)`` with ``s = statistic(values)``, i.e. ``(c, c)`` for the constant
    ``c`` up to the rounding of the statistic.
    """
    x = _as_sample(values, "values")
    low, high = percentile_interval(
        [x[None, :]],
        flat_statistic(statistic),
        n_resamples=n_resamples,
        confidence=confidence,
        seed=seed,
    )
    return float(low), float(high)


def _mean_and_iqm(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """The replicate statistic of :func:`summarize`: ``(mean, IQM)`` of each one-stratum
    replicate flattened, so both intervals come from one set of resamples (:mod:`.resampling`)."""
    flat = blocks[0].reshape(len(blocks[0]), -1)
    return np.stack([np.mean(flat, axis=-1), iqm(flat, axis=-1)], axis=-1)


def paired_bootstrap_ci(
    a: ArrayLike,
    b: ArrayLike,
    statistic: Statistic = np.mean,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Return the percentile bootstrap confidence interval of ``statistic(a - b)``.

    Episode ``i`` of ``a`` and of ``b`` are a pair; resampling draws episode
    indices and keeps both members of each drawn pair.

    Parameters
    ----------
    a, b : array_like
        1-D samples without NaN of equal length, paired by index.
    statistic : callable, default numpy.mean
        Maps the 1-D array of per-episode differences to a scalar.
    n_resamples : int, default 2000
        Number of bootstrap resamples.
    confidence : float, default 0.95
        Coverage of the interval, in the open interval (0, 1).
    seed : int, default 0
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    tuple of float
        ``(low, high)`` of the statistic of the differences ``a - b``.

    Raises
    ------
    ValueError
        If ``a`` or ``b`` is not 1-D, is empty or contains NaN, if their lengths
        differ, or for invalid ``confidence`` or ``n_resamples`` (see
        :func:`bootstrap_ci`).
    """
    x, y = _as_pair(a, b, "a", "b")
    # Drawing index i for both samples and then subtracting is the same as
    # drawing the i-th difference, so resampling the differences is the joint resampling.
    return bootstrap_ci(x - y, statistic, n_resamples=n_resamples, confidence=confidence, seed=seed)


def probability_of_improvement(candidate: ArrayLike, baseline: ArrayLike) -> float:
    """Return the fraction of paired episodes where ``candidate`` beats ``baseline``.

    Lower is better: an episode counts 1 if ``candidate < baseline``, 1/2 on a
    tie and 0 otherwise. This is rliable's probability of improvement
    restricted to paired episodes.

    Parameters
    ----------
    candidate, baseline : array_like
        1-D samples without NaN of equal length, paired by index.

    Returns
    -------
    float
        Value in [0, 1]; 0.5 means no preference.

    Raises
    ------
    ValueError
        If an input is not 1-D, is empty or contains NaN, or if the lengths differ.

    Examples
    --------
    >>> probability_of_improvement([1, 2, 3, 4], [2, 2, 1, 5])
    0.625
    """
    x, y = _as_pair(candidate, baseline, "candidate", "baseline")
    return float(np.mean(_improvement_scores(x, y)))


def summarize(
    values: ArrayLike,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, float]:
    """Summarize one controller's episode metrics.

    Parameters
    ----------
    values : array_like
        1-D sample without NaN, one value per episode.
    n_resamples, confidence, seed
        Bootstrap settings, as in :func:`bootstrap_ci`.

    Returns
    -------
    dict of str to float
        ``mean``, ``mean_ci_low``, ``mean_ci_high``, ``iqm``, ``iqm_ci_low``,
        ``iqm_ci_high``, ``std`` (sample standard deviation, ``ddof=1``; NaN for
        a single episode), ``median`` and ``n`` (the number of episodes, an int).

    Raises
    ------
    ValueError
        As :func:`bootstrap_ci`.
    """
    x = _as_sample(values, "values")
    low, high = percentile_interval(
        [x[None, :]], _mean_and_iqm, n_resamples=n_resamples, confidence=confidence, seed=seed
    )
    return {
        "mean": float(np.mean(x)),
        "mean_ci_low": float(low[0]),
        "mean_ci_high": float(high[0]),
        "iqm": iqm(x),
        "iqm_ci_low": float(low[1]),
        "iqm_ci_high": float(high[1]),
        # ddof=1 is undefined for one episode; report NaN without numpy's warning.
        "std": float(np.std(x, ddof=1)) if x.size > 1 else math.nan,
        "median": float(np.median(x)),
        "n": int(x.size),
    }


def compare(
    candidate: ArrayLike,
    baseline: ArrayLike,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, float]:
    """Compare a candidate controller with a baseline on paired episodes (lower is better).

    Parameters
    ----------
    candidate, baseline : array_like
        1-D samples without NaN of equal length, paired by index.
    n_resamples, confidence, seed
        Bootstrap settings, as in :func:`bootstrap_ci`.

    Returns
    -------
    dict of str to float
        - ``mean_difference``: ``mean(candidate - baseline)``; negative means
          the candidate is better.
        - ``difference_ci_low``, ``difference_ci_high``: paired bootstrap
          interval of the mean difference.
        - ``relative_change``: ``mean_difference / mean(baseline)``, NaN if the
          baseline mean is 0.
        - ``probability_of_improvement``: see :func:`probability_of_improvement`.
        - ``probability_of_improvement_ci_low``, ``probability_of_improvement_ci_high``:
          its bootstrap interval over paired episodes.
        - ``significant``: a bool, True if the difference interval excludes 0.

    Raises
    ------
    ValueError
        If an input is not 1-D, is empty or contains NaN, if the lengths differ,
        or for invalid bootstrap settings.
    """
    x, y = _as_pair(candidate, baseline, "candidate", "baseline")
    # The same seed draws the same episode indices for both intervals, so they
    # come from the same resamples of the pairs.
    diff_low, diff_high = paired_bootstrap_ci(
        x, y, np.mean, n_resamples=n_resamples, confidence=confidence, seed=seed
    )
    scores = _improvement_scores(x, y)
    poi_low, poi_high = bootstrap_ci(
        scores, np.mean, n_resamples=n_resamples, confidence=confidence, seed=seed
    )
    mean_difference = float(np.mean(x - y))
    baseline_mean = float(np.mean(y))
    return {
        "mean_difference": mean_difference,
        "difference_ci_low": diff_low,
        "difference_ci_high": diff_high,
        "relative_change": mean_difference / baseline_mean if baseline_mean != 0.0 else math.nan,
        "probability_of_improvement": float(np.mean(scores)),
        "probability_of_improvement_ci_low": poi_low,
        "probability_of_improvement_ci_high": poi_high,
        "significant": bool(diff_low > 0.0 or diff_high < 0.0),
    }


def paired_failures(candidate: ArrayLike, baseline: ArrayLike) -> dict[str, float]:
    """Exact paired test of failures (0/1 per episode) on paired episodes.

    Failures are too rare for a bootstrap of their mean. McNemar's exact test uses the
    discordant pairs: if neither controller fails more often, an episode failed by just one
    of them is as likely to be failed by either, so ``b ~ Binomial(b + c, 1/2)``.

    Parameters
    ----------
    candidate, baseline : array_like
        1-D samples of 0/1 (or bool) per episode, paired by index; 1 = failed.

    Returns
    -------
    dict of str to float
        ``only_candidate`` b and ``only_baseline`` c (failed by one of the two), ``both``,
        ``p_value``: exact two-sided McNemar, :func:`scipy.stats.binomtest` of b in b + c at
        1/2, i.e. ``min(1, 2 P(X <= min(b, c)))``; 1 if b = c = 0.

    Raises
    ------
    ValueError
        As :func:`compare` for the shapes, or if a value is not 0 or 1.

    Examples
    --------
    >>> paired_failures([1, 1, 0, 0], [0, 1, 0, 0])
    {'only_candidate': 1, 'only_baseline': 0, 'both': 1, 'p_value': 1.0}
    """
    x, y = _as_pair(candidate, baseline, "candidate", "baseline")
    for name, v in (("candidate", x), ("baseline", y)):
        if (bad := np.flatnonzero((v != 0.0) & (v != 1.0))).size:
            raise ValueError(
                f"{name} must hold 0 (episode ran) or 1 (episode failed) per episode, "
                f"got {float(v[bad[0]])!r} at index {int(bad[0])}"
            )
    b, c = int(np.sum(x > y)), int(np.sum(x < y))
    # binomtest needs at least one trial; without discordant pairs nothing differs.
    p_value = float(scipy.stats.binomtest(b, b + c, 0.5).pvalue) if b + c else 1.0
    return {"only_candidate": b, "only_baseline": c, "both": int(np.sum(x * y)), "p_value": p_value}


# Safety as non-inferiority (docs/design.md): at most this many more safety events per
# episode (the paired bootstrap's 95 % upper bound) and this many more failures per 1000
# episodes than the reference; judged on 1000 paired episodes.
SAFETY_EVENTS_MARGIN = 0.03
FAILURES_MARGIN_PER_1000 = 2
NON_INFERIORITY_EPISODES = 1000


def safety_non_inferiority(
    candidate_events: ArrayLike,
    reference_events: ArrayLike,
    candidate_failed: ArrayLike,
    reference_failed: ArrayLike,
    *,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, float | bool]:
    """Whether a candidate is as safe as the reference, within margins, on paired episodes.

    Non-inferior means both: the upper end of the paired bootstrap 95 % interval of
    ``mean(candidate_events - reference_events)`` (the two-sided interval's, i.e. a
    one-sided 97.5 % bound) is at most :data:`SAFETY_EVENTS_MARGIN`, and the candidate's
    failures are at most the reference's plus :data:`FAILURES_MARGIN_PER_1000` per 1000
    episodes (2 on 1000). "No more events" on 100 episodes decides nothing; this bounds the
    size of a difference instead.

    Parameters
    ----------
    candidate_events, reference_events : array_like
        Safety events per episode, paired by index.
    candidate_failed, reference_failed : array_like
        0/1 per episode (1 = failed), paired by index.
    n_resamples, seed
        Bootstrap settings, as in :func:`bootstrap_ci`.

    Returns
    -------
    dict
        ``events_difference`` (mean), ``events_upper_bound``, ``events_margin``,
        ``failures`` and ``reference_failures`` (counts), ``failures_allowed`` (the
        reference's plus the margin for this many episodes), ``episodes``,
        ``non_inferior`` (bool) and ``enough_episodes`` (at least
        :data:`NON_INFERIORITY_EPISODES`).

    Raises
    ------
    ValueError
        As :func:`paired_bootstrap_ci` and :func:`paired_failures` for the inputs.

    Examples
    --------
    >>> r = safety_non_inferiority([0, 1] * 500, [0, 1] * 500, [0] * 1000, [0] * 1000)
    >>> r["events_upper_bound"], r["failures_allowed"], r["non_inferior"]
    (0.0, 2.0, True)
    """
    x, y = _as_pair(candidate_events, reference_events, "candidate_events", "reference_events")
    failed = paired_failures(candidate_failed, reference_failed)
    if len(np.asarray(candidate_failed)) != x.size:
        raise ValueError(
            f"the failures ({len(np.asarray(candidate_failed))}) and the events ({x.size}) "
            "must describe the same episodes"
        )
    _, upper = paired_bootstrap_ci(x, y, n_resamples=n_resamples, seed=seed)
    n_fail = failed["only_candidate"] + failed["both"]
    n_ref = failed["only_baseline"] + failed["both"]
    allowed = n_ref + FAILURES_MARGIN_PER_1000 * x.size / 1000
    return {
        "events_difference": float(np.mean(x - y)),
        "events_upper_bound": upper,
        "events_margin": SAFETY_EVENTS_MARGIN,
        "failures": n_fail,
        "reference_failures": n_ref,
        "failures_allowed": allowed,
        "episodes": int(x.size),
        "non_inferior": bool(upper <= SAFETY_EVENTS_MARGIN and n_fail <= allowed),
        "enough_episodes": bool(x.size >= NON_INFERIORITY_EPISODES),
    }
