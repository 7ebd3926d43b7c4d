"""The one bootstrap engine: every interval of :mod:`.paired` and :mod:`.seeds` is drawn here.

Data come as strata (scenarios), each an array ``data[seed, episode, ...]``; a 1-D sample of
episodes is one row. A stratum's replicate is the two-way resample ``data[rows][:, cols]`` of its
``S`` rows and ``E`` columns drawn with replacement: every drawn seed is read on the same drawn
episodes, which keeps the pairing (rliable's stratified bootstrap, Agarwal et al. 2021, with
episodes resampled as well as runs).

The resampling and the interval are :func:`scipy.stats.bootstrap`'s (``method='percentile'``,
unpaired samples, linear quantiles): its samples are the index sets ``arange(E)`` of every
stratum, then ``arange(S)`` of every stratum, each resampled on its own by
``default_rng(seed).integers(0, n, (n_resamples, n))`` in that order. So one ``seed`` gives
controllers evaluated on the same episodes the same episode draws whatever their seed counts,
and a one-row stratum exactly the draws of a 1-D sample. scipy needs at least two elements per
sample: a one-element index set is left out, its only draw being 0, which numpy draws without
consuming the stream, so the other sets' draws are unchanged.

Only the two-way indexing is ours: scipy hands the statistic the drawn index sets, and the
statistic reads the replicates from them, a chunk of replicates at a time to bound memory.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.stats
from numpy.typing import NDArray

Replicates = Callable[[list[NDArray[np.float64]]], NDArray[np.float64]]

# Replicates built at once: 2**20 float64 values, 8 MiB.
_CHUNK_VALUES = 1 << 20


def takes_axis(statistic: Callable[..., Any]) -> bool:
    """Whether ``statistic`` is vectorized: it takes ``axis``, scipy.stats.bootstrap's rule."""
    try:
        return "axis" in inspect.signature(statistic).parameters
    except (TypeError, ValueError):  # a builtin without a signature: called per replicate
        return False


def per_replicate(statistic: Callable[[list[NDArray[np.float64]]], Any]) -> Replicates:
    """The replicate statistic that calls ``statistic`` on each replicate in turn, with the list
    of its matrices ``(S, E, ...)``, one per stratum."""

    def on_replicates(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        values = [statistic([b[i] for b in blocks]) for i in range(len(blocks[0]))]
        return np.array(values, dtype=np.float64)

    return on_replicates


def flat_statistic(statistic: Callable[..., Any]) -> Replicates:
    """The replicate statistic that applies ``statistic`` to each one-stratum replicate flattened
    seed by seed: once to all of them with ``axis=-1`` if it takes ``axis``, else one by one."""
    if not takes_axis(statistic):
        return per_replicate(lambda ms: statistic(ms[0].ravel()))

    def on_replicates(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        return np.asarray(statistic(blocks[0].reshape(len(blocks[0]), -1), axis=-1), np.float64)

    return on_replicates


def _replicates(
    strata: Sequence[NDArray[np.float64]],
    rows: list[NDArray[np.intp]],
    cols: list[NDArray[np.intp]],
    part: slice,
) -> list[NDArray[np.float64]]:
    # One fancy-indexing call per stratum builds the chunk's (b, S, E, ...) replicates.
    return [
        m[r[part, :, None], c[part, None, :]] for m, r, c in zip(strata, rows, cols, strict=True)
    ]


def percentile_interval(
    strata: Sequence[NDArray[np.float64]],
    statistic: Replicates,
    *,
    n_resamples: int,
    confidence: float,
    seed: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the percentile bootstrap interval of ``statistic`` over two-way stratified replicates.

    Parameters
    ----------
    strata : sequence of numpy.ndarray
        Arrays ``data[seed, episode, ...]`` without NaN, at least one seed and one episode each.
    statistic : callable
        Maps the list of a chunk's replicates, one array ``(b, S, E, ...)`` per stratum, to an
        array ``(b, ...)``: one value (or one array of values) per replicate.
    n_resamples : int
        Number of replicates, at least 1.
    confidence : float
        Coverage of the interval, in (0, 1).
    seed : int
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same interval.

    Returns
    -------
    tuple of numpy.ndarray
        ``(low, high)``, the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of
        the statistic over the replicates, shaped as one replicate's value.

    Raises
    ------
    ValueError
        If ``n_resamples < 1`` or ``confidence`` is not in (0, 1).

    Notes
    -----
    If every stratum is a single value there is one possible replicate, the data themselves,
    and the interval is its statistic at both ends.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in the open interval (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be at least 1, got {n_resamples}")
    sizes = [m.shape[1] for m in strata] + [m.shape[0] for m in strata]
    drawn = [k for k, n in enumerate(sizes) if n > 1]
    if not drawn:
        value = statistic([m[None] for m in strata])[0]
        return value, value
    chunk = max(1, _CHUNK_VALUES // sum(m.size for m in strata))

    # scipy calls it once (no batch), each drawn set as (n_resamples, n); `axis` (the draws'
    # last axis) is part of its call of a vectorized statistic.
    def on_draws(*index_sets: NDArray[np.intp], axis: int = -1) -> NDArray[np.float64]:
        draws = [np.zeros((n_resamples, 1), dtype=np.intp)] * len(sizes)
        for k, i in zip(drawn, index_sets, strict=True):
            draws[k] = i
        cols, rows = draws[: len(strata)], draws[len(strata) :]
        parts = [slice(start, start + chunk) for start in range(0, n_resamples, chunk)]
        values = [statistic(_replicates(strata, rows, cols, part)) for part in parts]
        return np.moveaxis(np.concatenate(values), 0, -1)  # scipy wants the resamples last

    with warnings.catch_warnings():
        if n_resamples == 1:  # scipy's standard error of one replicate, unused: numpy warns
            warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"numpy\._core")
        result = scipy.stats.bootstrap(
            [np.arange(sizes[k]) for k in drawn],
            on_draws,
            n_resamples=n_resamples,
            vectorized=True,
            paired=False,
            confidence_level=confidence,
            method="percentile",
            rng=np.random.default_rng(seed),
        )
    return result.confidence_interval.low, result.confidence_interval.high
