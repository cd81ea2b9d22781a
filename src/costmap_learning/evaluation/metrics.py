"""The quality metrics of ``evaluate``, as small pure functions over arrays (issue 10 §1).

Each function summarises per-demonstration numbers that the protocol (:mod:`costmap_learning.evaluation.protocol`)
computed on held-out rows. None of them fits anything.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from costmap_learning.demonstrations.records import GroupKey

__all__ = [
    "COVERAGE_RADIUS",
    "NEXT_OBJECT_RADII",
    "LogLikelihoodSummary",
    "NextObjectSummary",
    "coverage",
    "k_recovery",
    "quantile",
    "summarise_log_likelihood",
    "summarise_next_object",
]

COVERAGE_RADIUS = 3.0
"""A held-out demonstration is covered when its Mahalanobis distance to some component is at most this."""

NEXT_OBJECT_RADII = (0.05, 0.10, 0.20)
"""Next-object errors are reported as the share of queries answered within each of these distances, metres."""


@dataclass(frozen=True)
class LogLikelihoodSummary:
    """Mean, median and worst (smallest) of per-demonstration log-likelihoods; NaN when there are none.

    Attributes
    ----------
    n : int
        Demonstrations summarised.
    mean, median, worst : float
    """

    n: int
    mean: float
    median: float
    worst: float


@dataclass(frozen=True)
class NextObjectSummary:
    """Distances from where a person put the left-out object to the answer's highest-weight mean.

    Attributes
    ----------
    n : int
        Queries asked.
    unanswered : int
        Queries answered "no free placement"; they count as infinitely far.
    median, p90 : float
        Median and 90th percentile of the distance, metres (``inf`` when unanswered queries reach them;
        NaN when there are no queries).
    within : Mapping of float to float
        Share of the queries answered within each of :data:`NEXT_OBJECT_RADII` metres.
    """

    n: int
    unanswered: int
    median: float
    p90: float
    within: Mapping[float, float]


def summarise_log_likelihood(values: npt.ArrayLike) -> LogLikelihoodSummary:
    """Mean, median and worst of log-likelihoods.

    Parameters
    ----------
    values : array_like, shape (n,)
        One log-likelihood per held-out demonstration (natural log; may be ``-inf``).

    Returns
    -------
    LogLikelihoodSummary
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        return LogLikelihoodSummary(0, math.nan, math.nan, math.nan)
    return LogLikelihoodSummary(int(v.size), float(v.mean()), float(np.median(v)), float(v.min()))


def coverage(mahalanobis: npt.ArrayLike, radius: float = COVERAGE_RADIUS) -> float:
    """Share of rows within Mahalanobis distance ``radius`` of at least one component.

    Parameters
    ----------
    mahalanobis : array_like, shape (n, k)
        Distance of each held-out row to each component of the mixture it is scored under.
    radius : float

    Returns
    -------
    float
        In [0, 1]; NaN for no rows.
    """
    d = np.asarray(mahalanobis, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"expected Mahalanobis distances of shape (n, k), got {d.shape}")
    if d.shape[0] == 0:
        return math.nan
    return float(np.mean(d.min(axis=1) <= radius))


def quantile(values: npt.ArrayLike, q: float) -> float:
    """The ``q`` quantile with linear interpolation, where ``inf`` values are allowed.

    numpy's interpolation between two infinities gives NaN; here any interpolation that touches an
    infinite value is infinite.

    Parameters
    ----------
    values : array_like, shape (n,)
        Non-negative numbers, possibly ``inf``.
    q : float
        In [0, 1].

    Returns
    -------
    float
        NaN when ``values`` is empty.
    """
    v = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if v.size == 0:
        return math.nan
    h = (v.size - 1) * q
    lo, hi = math.floor(h), math.ceil(h)
    frac = h - lo
    if math.isinf(v[lo]) or (frac > 0.0 and math.isinf(v[hi])):
        return math.inf
    return float(v[lo] + frac * (v[hi] - v[lo]))


def summarise_next_object(distances: npt.ArrayLike, radii: tuple[float, ...] = NEXT_OBJECT_RADII) -> NextObjectSummary:
    """Summarise next-object errors.

    Parameters
    ----------
    distances : array_like, shape (n,)
        Metres per query; ``inf`` for a query answered "no free placement".
    radii : tuple of float
        The distances, metres, at which the share of queries within is reported.

    Returns
    -------
    NextObjectSummary
    """
    d = np.asarray(distances, dtype=np.float64).ravel()
    n = int(d.size)
    within = {r: (float(np.mean(d <= r)) if n else math.nan) for r in radii}
    return NextObjectSummary(
        n=n,
        unanswered=int(np.isinf(d).sum()),
        median=quantile(d, 0.5),
        p90=quantile(d, 0.9),
        within=within,
    )


def k_recovery(
    fitted: Mapping[tuple[GroupKey, str], int], truth: Mapping[tuple[GroupKey, str], int]
) -> tuple[float, tuple[tuple[GroupKey, str, int, int], ...]]:
    """Share of (group, object type) pairs whose fitted component count equals the true one.

    Parameters
    ----------
    fitted : Mapping of (group, type) to int
        Components of each fitted destination mixture.
    truth : Mapping of (group, type) to int
        The true number of modes (:meth:`GeneratedDemonstrations.true_components`).

    Returns
    -------
    share : float
        Over the pairs of ``truth``; a pair the model left out counts as wrong. NaN when ``truth`` is empty.
    misses : tuple of (group, type, fitted k, true k)
        The pairs that are wrong, sorted; fitted k is 0 for a pair the model left out.
    """
    misses = tuple(
        (key, otype, fitted.get((key, otype), 0), k)
        for (key, otype), k in sorted(truth.items())
        if fitted.get((key, otype), 0) != k
    )
    if not truth:
        return math.nan, ()
    return 1.0 - len(misses) / len(truth), misses
