"""Choosing the number of destination components by silhouette score (SPEC 3)."""

from __future__ import annotations

import warnings

import numpy as np
import numpy.typing as npt
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import silhouette_score

__all__ = ["select_n_components", "silhouette_scores"]


def silhouette_scores(
    xy: npt.NDArray[np.float64], k_min: int, k_max: int, random_state: int, n_init: int = 10
) -> dict[int, float]:
    """Silhouette score of a k-means clustering for each k in ``k_min..k_max``.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
        Positions.
    k_min, k_max : int
        The range of k, inclusive. A k is skipped when the data cannot support it: the silhouette needs
        2 <= distinct labels <= n - 1.
    random_state : int
        Seed of every k-means run.
    n_init : int
        k-means restarts per k, the best kept. The thesis procedure (scikit-learn's default then) used 10;
        with 1, k depends on the seed (HohesCOrange of the real data gets 2, 3 or 5 over 50 seeds, with 10
        always 5).

    Returns
    -------
    dict of int to float
        Only the k that could be scored, in increasing order.
    """
    n_distinct = len(np.unique(xy, axis=0))
    scores: dict[int, float] = {}
    for k in range(max(k_min, 2), min(k_max, n_distinct, xy.shape[0] - 1) + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            labels = KMeans(n_clusters=k, n_init=n_init, random_state=random_state).fit_predict(xy)
        if 2 <= len(np.unique(labels)) <= xy.shape[0] - 1:
            scores[k] = float(silhouette_score(xy, labels))
    return scores


def select_n_components(scores: dict[int, float], fallback: int = 1) -> int:
    """The k with the highest score; the smallest such k on ties; ``fallback`` when nothing was scored."""
    if not scores:
        return fallback
    best = max(scores.values())
    return min(k for k, s in scores.items() if s == best)
