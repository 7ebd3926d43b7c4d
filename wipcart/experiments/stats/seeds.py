"""Leaderboard statistics over training seeds × evaluation episodes × scenarios.

Scores are per-episode tracking-error RMS in metres, or :func:`normalized_scores`: lower is
better. One controller on one scenario gives a matrix ``scores[seed, episode]``, a row per
training seed (one for a classical controller), column ``j`` the same episode for every seed
and controller. A mapping ``scenario -> matrix`` holds one controller's scenarios.

Intervals follow rliable (Agarwal et al. 2021): percentile intervals (linear quantiles, as
``arch``'s ``'percentile'``) of a bootstrap stratified by scenario, drawn by the package's one
engine, :mod:`.resampling` on :func:`scipy.stats.bootstrap`. A scenario's replicate is the
two-way resample ``scores[rows][:, cols]`` of ``S`` rows and ``E`` columns drawn with
replacement: all drawn seeds are read on the same drawn episodes, keeping the pairing. The
columns of all scenarios are drawn first (the engine gives the order), so one ``seed`` gives
controllers on the same episodes the same episode resamples whatever their seed counts, and a
one-row matrix the draws and interval of :func:`.stats.bootstrap_ci`.

Unlike rliable, episodes are resampled as well as runs (a one-seed controller would get a
zero-width interval), strata are a mapping's scenarios rather than the task columns of one
array (the same design, without ``task_bootstrap``), profiles count ``score <= tau`` rather
than ``> tau``, and a seeded ``Generator`` replaces numpy's global random state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wipcart.experiments.stats.paired import Statistic, _mean_and_iqm, iqm
from wipcart.experiments.stats.resampling import (
    Replicates,
    flat_statistic,
    per_replicate,
    percentile_interval,
    takes_axis,
)

Matrix = NDArray[np.float64]
Scores = Mapping[Any, ArrayLike] | ArrayLike


def _as_matrix(scores: ArrayLike, name: str = "scores") -> Matrix:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(
            f"{name} must be a 2-D array [seed, episode], got shape {x.shape}; "
            "give a single seed's episodes as one row, e.g. values[None, :]"
        )
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"{name} has shape {x.shape}; at least one seed and one episode needed")
    if np.isnan(x).any():
        i, j = np.argwhere(np.isnan(x))[0]
        raise ValueError(f"{name} has NaN at seed {i}, episode {j}; finished episodes never do")
    return x


def _as_matrices(scores: Scores) -> list[Matrix]:
    if isinstance(scores, Mapping):
        if not scores:
            raise ValueError("score_dict is empty; give at least one scenario -> scores matrix")
        return [_as_matrix(m, f"score_dict[{key!r}]") for key, m in scores.items()]
    return [_as_matrix(scores)]


def cvar(values: ArrayLike, fraction: float = 0.1) -> float:
    """Return the mean of the worst ``fraction`` of values: the largest, lower being better.

    Parameters
    ----------
    values : array_like
        Metrics without NaN, e.g. RMS errors in metres; any shape, pooled.
    fraction : float, default 0.1
        Share kept, in (0, 1]: 0.1 is CVaR 90 % (worst decile), 1 the mean.

    Returns
    -------
    float
        Mean of the ``k`` largest values, in the units of ``values``.

    Raises
    ------
    ValueError
        If ``values`` is empty or contains NaN, or ``fraction`` is not in (0, 1].

    Notes
    -----
    ``k = max(1, ceil(fraction * n))``, ``fraction * n`` first rounded to 9 decimals so that
    float noise adds no value (``(1 - 0.7) * 10 = 3.0000000000000004`` gives 3). CVaR 90 % is the
    maximum for ``n = 7`` and ``n = 10``, the mean of the two largest for ``n = 15``. Keeping
    at least the fraction makes it at most the exact (fractionally weighted) empirical CVaR.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("values is empty; at least one metric is needed")
    if np.isnan(x).any():
        raise ValueError(f"values has NaN at flat index {np.flatnonzero(np.isnan(x))[0]}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], e.g. 0.1 for CVaR 90 %, got {fraction}")
    k = max(1, math.ceil(round(fraction * x.size, 9)))
    return float(np.mean(np.partition(x, x.size - k)[x.size - k :]))


def seed_means(scores: ArrayLike) -> NDArray[np.float64]:
    """Return each training seed's mean over its episodes, a 1-D array of length ``S``.

    Raises
    ------
    ValueError
        If ``scores`` is not 2-D, has no seed or no episode, or contains NaN.
    """
    return _as_matrix(scores).mean(axis=1)


def normalized_scores(scores: ArrayLike, reference_scores: ArrayLike) -> Matrix:
    """Return ``scores`` divided by the reference controller's score on the same episode.

    Parameters
    ----------
    scores : array_like
        Matrix ``scores[seed, episode]`` without NaN, e.g. RMS errors in metres.
    reference_scores : array_like
        The reference's scores on the same episodes, shape ``(1, E)`` or ``(E,)``,
        finite and positive; its one row is broadcast over the seeds.

    Returns
    -------
    numpy.ndarray
        Dimensionless, shaped as ``scores``; below 1 is better than the reference.

    Raises
    ------
    ValueError
        If an input is malformed (see :func:`seed_means`), the reference has more
        than one row, the episode counts differ, or a reference value is not > 0.
    """
    x = _as_matrix(scores)
    ref = _as_matrix(np.atleast_2d(reference_scores), "reference_scores")
    if ref.shape[0] != 1:
        raise ValueError(f"reference_scores must have one row, got {ref.shape[0]} rows")
    if ref.shape[1] != x.shape[1]:
        raise ValueError(
            f"scores has {x.shape[1]} episodes but reference_scores {ref.shape[1]}; "
            "normalising pairs episodes, so evaluate both on the same episodes"
        )
    bad = np.flatnonzero(~(np.isfinite(ref[0]) & (ref[0] > 0.0)))
    if bad.size:
        raise ValueError(
            f"reference_scores must be finite and > 0 to divide by, got {ref[0, bad[0]]} at "
            f"episode {bad[0]}; choose a reference controller that never tracks exactly"
        )
    return x / ref


def aggregate_mean(
    matrices: Sequence[ArrayLike], *, axis: int | None = None
) -> float | NDArray[np.float64]:
    """Return the mean of the scenarios' means, each weighing the same, as rliable's.

    With ``axis``, each matrix holds its values along that axis and the others index a batch
    (e.g. bootstrap replicates): one aggregate per batch index, as numpy's reductions."""
    if axis is None:
        return float(np.mean([np.mean(m) for m in matrices]))
    return np.mean([np.mean(m, axis=axis) for m in matrices], axis=0)


def aggregate_iqm(
    matrices: Sequence[ArrayLike], *, axis: int | None = None
) -> float | NDArray[np.float64]:
    """Return the IQM of all (scenario, seed, episode) values pooled, as rliable's.

    ``axis`` as in :func:`aggregate_mean`: the values pooled along it, one IQM per batch index."""
    if axis is None:
        return iqm(np.concatenate([np.ravel(m) for m in matrices]))
    return iqm(np.concatenate(matrices, axis=axis), axis=axis)


def bootstrap_matrix_ci(
    scores: ArrayLike,
    statistic: Statistic,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Return the two-way (seeds × episodes) percentile bootstrap interval of a statistic.

    ``statistic`` gets each replicate ``scores[rows][:, cols]`` (module docstring)
    flattened seed by seed (all of them at once, ``axis=-1``, if it takes ``axis``, as
    :func:`.stats.bootstrap_ci`); one row gives :func:`.stats.bootstrap_ci` exactly.

    Parameters
    ----------
    scores : array_like
        Matrix ``scores[seed, episode]`` without NaN, e.g. RMS errors in metres.
    statistic : callable
        Maps a 1-D replicate to a scalar, e.g. :func:`numpy.mean` or :func:`.stats.iqm`.
    n_resamples, confidence, seed
        Replicates (at least 1), coverage in (0, 1), seed of ``default_rng``.

    Returns
    -------
    tuple of float
        ``(low, high)``, in the units of the statistic.

    Raises
    ------
    ValueError
        If ``scores`` is malformed (see :func:`seed_means`) or a setting is out of range.
    """
    low, high = percentile_interval(
        [_as_matrix(scores)],
        flat_statistic(statistic),
        n_resamples=n_resamples,
        confidence=confidence,
        seed=seed,
    )
    return float(low), float(high)


def _paired(scores: ArrayLike, reference_scores: ArrayLike) -> tuple[Matrix, Matrix]:
    x, ref = _as_matrix(scores), _as_matrix(reference_scores, "reference_scores")
    if ref.shape != (1, x.shape[1]):
        raise ValueError(
            f"reference_scores must be one row on the same {x.shape[1]} episodes, got shape "
            f"{ref.shape}"
        )
    return x, ref


def relative_improvement(scores: ArrayLike, reference_scores: ArrayLike) -> NDArray[np.float64]:
    """Per training seed, ``1 - seed mean / reference mean`` on the same episodes.

    ``scores`` is a matrix ``[seed, episode]``, ``reference_scores`` a one-row matrix (a
    classical controller) on the same episodes; a positive value is the fraction of the
    reference's mean that the seed removes."""
    x, ref = _paired(scores, reference_scores)
    return 1.0 - x.mean(axis=1) / ref.mean()


def relative_improvement_ci(
    scores: ArrayLike,
    reference_scores: ArrayLike,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Two-way percentile interval of the mean over seeds of :func:`relative_improvement`.

    Each replicate draws seeds and episodes with replacement, the reference read on the
    drawn episodes (the pairing kept), so the interval holds both what another training
    seed and what other episodes would change; a one-seed row gets the episodes' spread,
    not a point. Settings and errors as in :func:`bootstrap_matrix_ci`."""
    x, ref = _paired(scores, reference_scores)
    # The two-way draw indexes seeds and episodes of one (seed, episode, 2) array whose
    # last axis carries each episode's reference score along.
    paired = np.stack([x, np.broadcast_to(ref, x.shape)], axis=-1)

    def mean_gain(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        b = blocks[0]  # (replicate, seed, episode, [score, reference])
        seed_gain = 1.0 - b[..., 0].mean(axis=-1) / b[:, 0, :, 1].mean(axis=-1)[:, None]
        return seed_gain.mean(axis=-1)

    low, high = percentile_interval(
        [paired], mean_gain, n_resamples=n_resamples, confidence=confidence, seed=seed
    )
    return float(low), float(high)


def stratified_bootstrap_ci(
    score_dict: Mapping[Any, ArrayLike],
    aggregate: Callable[[Sequence[Matrix]], float],
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Return the stratified bootstrap interval of an aggregate over scenarios.

    rliable's ``StratifiedBootstrap`` with scenarios as strata, each resampled independently as
    by :func:`bootstrap_matrix_ci`; the point estimate is ``aggregate(list(score_dict.values()))``.

    Parameters
    ----------
    score_dict : mapping
        Scenario -> matrix ``scores[seed, episode]`` without NaN, one controller's.
    aggregate : callable
        Maps the list of resampled matrices, in ``score_dict`` order, to a scalar, e.g.
        :func:`aggregate_mean` or :func:`aggregate_iqm`. If it takes ``axis``, as those two,
        it is called once on all replicates: each scenario's flattened to
        ``(n_resamples, S * E)``, ``axis=-1``; otherwise on each replicate.
    n_resamples, confidence, seed
        As in :func:`bootstrap_matrix_ci`.

    Returns
    -------
    tuple of float
        ``(low, high)``, in the units of the aggregate.

    Raises
    ------
    ValueError
        If ``score_dict`` is empty, a matrix is malformed (the message names its scenario), or
        a bootstrap setting is invalid.
    """
    low, high = percentile_interval(
        _as_matrices(score_dict),
        _aggregate_statistic(aggregate),
        n_resamples=n_resamples,
        confidence=confidence,
        seed=seed,
    )
    return float(low), float(high)


def _aggregate_statistic(aggregate: Callable[..., Any]) -> Replicates:
    if not takes_axis(aggregate):
        return per_replicate(aggregate)

    def on_replicates(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        flat = [b.reshape(len(b), -1) for b in blocks]
        return np.asarray(aggregate(flat, axis=-1), dtype=np.float64)

    return on_replicates


def _profile(matrices: Sequence[Matrix], taus: NDArray[np.float64]) -> NDArray[np.float64]:
    pooled = np.sort(np.concatenate([m.ravel() for m in matrices]))
    return np.searchsorted(pooled, taus, side="right") / pooled.size


def performance_profile(scores: Scores, taus: ArrayLike) -> NDArray[np.float64]:
    """Return the fraction of values at or below each threshold (lower is better).

    rliable's score distribution (``create_performance_profile``) is the fraction ``score > tau``
    (higher is better): this is 1 minus it, and its value for ``-score`` at ``-tau`` but on ties.

    Parameters
    ----------
    scores : array_like or mapping
        Matrix ``scores[seed, episode]`` or scenario -> matrix, without NaN; all
        (scenario, seed, episode) values are pooled, each weighing the same.
    taus : array_like
        1-D thresholds in the units of ``scores`` (metres, or 1 if normalised).

    Returns
    -------
    numpy.ndarray
        One fraction in [0, 1] per ``tau``, non-decreasing in ``tau``.

    Raises
    ------
    ValueError
        If a matrix is malformed, the mapping empty, or ``taus`` not 1-D, empty or NaN.
    """
    t = np.asarray(taus, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or np.isnan(t).any():
        raise ValueError(f"taus must be a non-empty 1-D array without NaN, got {taus!r}")
    return _profile(_as_matrices(scores), t)


def performance_profile_ci(
    scores: Scores,
    taus: ArrayLike,
    *,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return pointwise bootstrap intervals ``(low, high)`` of :func:`performance_profile`.

    A matrix is resampled as by :func:`bootstrap_matrix_ci`, a mapping as by
    :func:`stratified_bootstrap_ci`, all ``taus`` on the same replicates; the
    arguments are as there. ``low`` and ``high`` hold one fraction per ``tau``.

    Raises
    ------
    ValueError
        As :func:`performance_profile`, or for invalid bootstrap settings.
    """
    performance_profile(scores, taus)  # validates both
    t = np.asarray(taus, dtype=np.float64)

    return percentile_interval(
        _as_matrices(scores),
        per_replicate(lambda ms: _profile(ms, t)),
        n_resamples=n_resamples,
        confidence=confidence,
        seed=seed,
    )


def summarize_matrix(
    scores: ArrayLike, *, n_resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> dict[str, Any]:
    """Summarize a matrix ``scores[seed, episode]``; settings as in :func:`bootstrap_matrix_ci`.

    Returns
    -------
    dict
        ``mean`` and ``iqm`` of all values pooled, with their two-way intervals
        ``mean_ci_low``, ``mean_ci_high``, ``iqm_ci_low`` and ``iqm_ci_high``
        (one set of replicates, as :func:`bootstrap_matrix_ci` with this ``seed``);
        ``cvar90`` (:func:`cvar`); ``seeds``, ``episodes`` (ints); ``seed_means`` (list).

    Raises
    ------
    ValueError
        As :func:`bootstrap_matrix_ci`.
    """
    x = _as_matrix(scores)
    low, high = percentile_interval(
        [x], _mean_and_iqm, n_resamples=n_resamples, confidence=confidence, seed=seed
    )
    return {
        "mean": float(np.mean(x)),
        "mean_ci_low": float(low[0]),
        "mean_ci_high": float(high[0]),
        "iqm": iqm(x.ravel()),
        "iqm_ci_low": float(low[1]),
        "iqm_ci_high": float(high[1]),
        "cvar90": cvar(x, 0.1),
        "seeds": int(x.shape[0]),
        "episodes": int(x.shape[1]),
        "seed_means": [float(v) for v in x.mean(axis=1)],
    }
