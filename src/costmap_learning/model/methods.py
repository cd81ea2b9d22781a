"""Fitting methods of destination costmaps (``FitConfig.method``, see :data:`METHODS`).

``thesis``
    The seed procedure of SPEC 3, faithful: k (2..9) by the best silhouette score of k-means with 10
    restarts, a full-covariance Gaussian mixture (scikit-learn's ``reg_covar`` of 1e-6), one wrapped normal
    per component from the yaws of the rows it is most probable for, no background.

``regularised``
    Fixes what makes the thesis model score badly on held-out demonstrations (issue 10):

    - k from 1 upward, by BIC of the mixture floored at 2 cm (:data:`SELECTION_FLOOR`; a shared item has
      one place, which silhouette cannot say; unfloored, two rows a millimetre apart earn a component);
    - a covariance floor at the placement noise: every eigenvalue of a component's covariance is at least
      ``sigma_floor^2`` (2-8 cm), and components may borrow spread from the pooled covariance of the type
      (:func:`regularise_covariances`), so a component fitted on two rows is not a 2 mm needle;
    - a small uniform background density ``b / A`` over the table's rectangle (area ``A``), part of the scored
      density (:func:`~costmap_learning.model.density.position_log_density`), never a component sent to a
      planner: it bounds how badly a placement far from every demonstration can score, near ``log(b / A)``;
    - every spread is widened from the fitted rows' to a new placement's, by ``(n + 1) / (n - 1)`` for a
      component of n rows (the Gaussian predictive scale), so a seat seen three times is not too sure of itself;
    - a yaw spread floor (0.1-0.5 rad), shrinkage towards the pooled yaw variance (or one yaw model for all
      components, for a type whose yaw does not depend on where it stands), and a uniform yaw
      background ``c``; each wrapped normal is fitted under that background by a few EM steps, so a spoon
      laid the other way round does not widen it; a rotationally symmetric type (the object catalogue) gets
      a uniform yaw density;
    - the floors, shrinkages, ``b`` and ``c`` are chosen from small grids by 3-fold cross-validation *inside
      the rows given to fit* (never on held-out data): each inner fold's mixture is fitted once, started
      from the fit on all rows, and every grid value is scored on the fold's held-out rows in closed form.

    The planner's answer (means, covariances, weights, orientation mean and variance) keeps its form; only
    the spreads differ from ``thesis``.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt

from costmap_learning.circular import MIN_RESULTANT, MIN_VARIANCE
from costmap_learning.config import FIT_METHODS, FitConfig, TableRect
from costmap_learning.errors import ConfigError, NotFittedError
from costmap_learning.model.density import (
    LOG_2PI,
    checked_rows,
    gaussian_log_densities,
    logsumexp,
    wrapped_normal_log_pdf,
)
from costmap_learning.model.records import CostmapParams
from costmap_learning.objects import ObjectCatalogue

__all__ = [
    "BACKGROUND_WEIGHTS",
    "COVARIANCE_FLOORS",
    "METHODS",
    "TABLE_PADDING",
    "YAW_BACKGROUND_WEIGHTS",
    "YAW_FLOORS",
    "RegularisedCostmapEstimator",
    "fit_destination",
    "fit_storage",
    "floor_covariances",
    "placement_area",
]

logger = logging.getLogger(__name__)

METHODS: tuple[str, ...] = FIT_METHODS
"""The names ``FitConfig.method`` accepts (the default is ``place_settings``: ``regularised`` per type, then seats)."""

COVARIANCE_FLOORS: tuple[float, ...] = (0.02, 0.03, 0.05, 0.08)
"""Candidate position spread floors, metres (a standard deviation): the placement noise of a person in VR."""

BACKGROUND_WEIGHTS: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.3)
"""Candidate shares of the uniform position background."""

YAW_FLOORS: tuple[float, ...] = (0.1, 0.15, 0.2, 0.3, 0.5)
"""Candidate yaw spread floors, radians (a standard deviation)."""

YAW_BACKGROUND_WEIGHTS: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
"""Candidate shares of the uniform yaw background."""

SHRINKAGES: tuple[float, ...] = (0.0, 1.0, 3.0)
"""Candidate pseudo-rows of the pooled covariance added to every component (:func:`regularise_covariances`)."""

YAW_SHRINKAGES: tuple[float, ...] = (0.0, 3.0, 20.0, math.inf)
"""Candidate pseudo-rows of the pooled yaw variance added to every component (:func:`regularise_variances`)."""

YAW_EM_STEPS = 3
"""EM steps that fit each component's wrapped normal under its yaw background (:func:`_orientations`)."""

SELECTION_FLOOR = 0.02
"""Metres: the covariance floor under which the BIC of each k is computed (the typical placement noise)."""

INNER_FOLDS = 3
"""Folds of the cross-validation inside the training rows that picks the floors and background weights."""

BASE_REG_COVAR = 1e-4
"""``reg_covar`` of the regularised mixture fit, m^2: (1 cm)^2, the smallest floor."""

STORAGE_REG_COVAR = 1e-6
"""``reg_covar`` of the storage costmaps, m^2: scikit-learn's default, which the ``thesis`` estimator uses."""

TABLE_PADDING = 0.1
"""Metres added on every side of the placements' rectangle when no table is given."""


def fit_destination(
    xy: npt.ArrayLike,
    yaw: npt.ArrayLike,
    config: FitConfig,
    *,
    object_type: str,
    catalogue: ObjectCatalogue,
    table: TableRect | None,
) -> CostmapParams:
    """Fit the destination costmap of one object type by ``config.method``.

    Parameters
    ----------
    xy : array_like, shape (n, 2)
        Destination positions, metres.
    yaw : array_like, shape (n,)
        Destination yaws, radians.
    config : FitConfig
        ``method``, ``k_min``, ``k_max`` and ``random_state`` are used.
    object_type : str
        The VR type, looked up in ``catalogue`` for its symmetry.
    catalogue : ObjectCatalogue
    table : TableRect or None
        The table the background is spread over; ``None``: the placements' rectangle, padded by
        :data:`TABLE_PADDING`.

    Returns
    -------
    CostmapParams

    Raises
    ------
    ConfigError
        If the method is unknown.
    QueryError
        If the arrays are malformed.
    """
    if config.method == "thesis":
        # scikit-learn (the seed procedure's estimator) is imported only for it: the other methods' fits and
        # their worker processes do without its import time and memory
        from costmap_learning.model.costmap import CostmapEstimator

        return (
            CostmapEstimator(k_min=config.k_min, k_max=config.k_max, random_state=config.random_state)
            .fit(xy, yaw)
            .params()
        )
    if config.method in ("regularised", "place_settings"):  # place_settings: seats are added per group
        return (
            RegularisedCostmapEstimator(
                k_max=config.k_max,
                random_state=config.random_state,
                symmetric=catalogue.get(object_type).symmetric,
                table=table,
            )
            .fit(xy, yaw)
            .params()
        )
    raise ConfigError(f"unknown fit method {config.method!r} for destinations; known are {list(METHODS)}")


def floor_covariances(covariances: npt.ArrayLike, sigma: float) -> npt.NDArray[np.float64]:
    """Covariances with every eigenvalue raised to at least ``sigma**2``, eigenvectors kept.

    Parameters
    ----------
    covariances : array_like, shape (k, 2, 2)
        Symmetric positive semi-definite.
    sigma : float
        The floor, as a standard deviation.

    Returns
    -------
    ndarray, shape (k, 2, 2)
    """
    cov = np.asarray(covariances, dtype=np.float64)
    values, vectors = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    values = np.maximum(values, sigma * sigma)
    return np.asarray(np.einsum("kij,kj,klj->kil", vectors, values, vectors), dtype=np.float64)


def placement_area(xy: npt.NDArray[np.float64], table: TableRect | None) -> float:
    """Area (m^2) of ``table``, or of the rectangle of ``xy`` padded by :data:`TABLE_PADDING` on every side."""
    if table is not None:
        return (table.x_max - table.x_min) * (table.y_max - table.y_min)
    span = xy.max(axis=0) - xy.min(axis=0) + 2.0 * TABLE_PADDING
    return float(span[0] * span[1])


Mixture = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]
"""(weights (k,), means (k, 2), covariances (k, 2, 2)) of a Gaussian mixture."""

EM_TOL = 1e-3
"""Stop EM once the mean log-likelihood per row changes by less than this (scikit-learn's ``tol``)."""

EM_MAX_ITER = 100
"""At most this many EM steps (scikit-learn's ``max_iter``)."""

KMEANS_MAX_ITER = 300
"""At most this many Lloyd steps of the k-means initialisation."""

_TINY = 10.0 * float(np.finfo(np.float64).eps)
"""Added to every component's responsibility total, as scikit-learn does, so an empty component divides by it."""


def _kmeans_labels(xy: npt.NDArray[np.float64], k: int, rng: np.random.RandomState) -> npt.NDArray[np.intp]:
    """Labels of k-means on ``xy``: greedy k-means++ seeding (``2 + ln k`` candidates a centre), then Lloyd.

    Numpy on the few rows of one object type: scikit-learn's ``KMeans`` does the same, but its validation
    and thread pools cost more than the clustering itself on a few dozen rows. A cluster that empties keeps
    the row farthest from its centre.
    """
    n = xy.shape[0]
    labels = np.zeros(n, dtype=np.intp)
    if k <= 1:
        return labels
    centres = np.empty((k, 2))
    centres[0] = xy[rng.randint(n)]
    closest = ((xy - centres[0]) ** 2).sum(axis=1)
    trials = 2 + int(math.log(k))
    for c in range(1, k):
        total = float(closest.sum())
        if total <= 0.0:  # every row sits on a centre: fewer distinct positions than k
            centres[c:] = centres[0]
            break
        picks = np.minimum(np.searchsorted(np.cumsum(closest), rng.uniform(size=trials) * total), n - 1)
        candidates = np.minimum(closest[None, :], ((xy[None, :, :] - xy[picks][:, None, :]) ** 2).sum(axis=2))
        best = int(np.argmin(candidates.sum(axis=1)))
        centres[c] = xy[picks[best]]
        closest = candidates[best]
    for step in range(KMEANS_MAX_ITER):
        distances = ((xy[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        new = np.argmin(distances, axis=1)
        if step and np.array_equal(new, labels):
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        for j in np.flatnonzero(counts == 0):  # an emptied cluster takes the row farthest from its centre
            far = int(np.argmax(distances[np.arange(n), labels]))
            labels[far] = j
            distances[far, :] = 0.0
            counts = np.bincount(labels, minlength=k)
        centres[:, 0] = np.bincount(labels, weights=xy[:, 0], minlength=k) / counts
        centres[:, 1] = np.bincount(labels, weights=xy[:, 1], minlength=k) / counts
    return labels


class _Moments:
    """The rows of one EM fit, centred, with their second moments: an M step is then one matrix product.

    ``features`` (n, 5) holds ``x, y, x^2, x y, y^2`` of the rows less their mean (``centre``), so the
    covariances ``E[x^2] - E[x]^2`` lose no precision to large coordinates.
    """

    def __init__(self, xy: npt.NDArray[np.float64]) -> None:
        self.centre = xy.mean(axis=0)
        c = xy - self.centre
        self.x, self.y = c[:, 0].copy(), c[:, 1].copy()
        self.features = np.column_stack([self.x, self.y, self.x * self.x, self.x * self.y, self.y * self.y])


_Params = tuple[
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
]
"""(weights, centred mean x, mean y, var x, cov xy, var y), each of shape (k,): a mixture inside :func:`_em`."""


def _m_step(rows: _Moments, resp: npt.NDArray[np.float64], reg_covar: float) -> _Params:
    """The mixture maximising the expected log-likelihood under ``resp`` (n, k)."""
    nk = resp.sum(axis=0) + _TINY
    m = (resp.T @ rows.features) / nk[:, None]
    mx, my = m[:, 0], m[:, 1]
    return (
        nk / rows.x.shape[0],
        mx,
        my,
        np.maximum(m[:, 2] - mx * mx, 0.0) + reg_covar,
        m[:, 3] - mx * my,
        np.maximum(m[:, 4] - my * my, 0.0) + reg_covar,
    )


def _e_step(rows: _Moments, params: _Params) -> tuple[float, npt.NDArray[np.float64]]:
    """(mean log-likelihood per row, responsibilities (n, k)) of the rows under the mixture."""
    w, mx, my, a, b, d = params
    det = a * d - b * b
    dx = rows.x[:, None] - mx[None, :]
    dy = rows.y[:, None] - my[None, :]
    m2 = np.maximum((d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det, 0.0)
    logs = (np.log(w) - LOG_2PI - 0.5 * np.log(det))[None, :] - 0.5 * m2
    peak = logs.max(axis=1)
    norm = np.log(np.exp(logs - peak[:, None]).sum(axis=1)) + peak
    return float(norm.mean()), np.exp(logs - norm[:, None])


def _em(
    xy: npt.NDArray[np.float64], k: int, random_state: int, reg_covar: float = 0.0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], bool]:
    """(weights, means, covariances, converged) of a k-component full-covariance mixture fitted by EM.

    scikit-learn's ``GaussianMixture(init_params="kmeans")`` algorithm, in closed-form numpy for 2-D rows:
    responsibilities from k-means labels (seeded by ``random_state``), then EM steps until the mean
    log-likelihood changes by less than :data:`EM_TOL`; ``reg_covar`` is added to every covariance's
    diagonal. On the few dozen rows of one object type this costs a fraction of the scikit-learn fit, whose
    input checks and thread pools dominate there.
    """
    n = xy.shape[0]
    k = max(1, min(k, n))
    rows = _Moments(xy)
    resp = np.zeros((n, k))
    resp[np.arange(n), _kmeans_labels(xy, k, np.random.RandomState(random_state))] = 1.0
    params = _m_step(rows, resp, reg_covar)
    converged = k == 1  # the closed form: EM cannot move a single Gaussian from the rows' mean and covariance
    previous = -math.inf
    for _ in range(0 if converged else EM_MAX_ITER):
        bound, resp = _e_step(rows, params)
        params = _m_step(rows, resp, reg_covar)
        if abs(bound - previous) < EM_TOL:
            converged = True
            break
        previous = bound
    w, mx, my, a, b, d = params
    means = np.column_stack([mx, my]) + rows.centre
    covariances = np.empty((w.shape[0], 2, 2))
    covariances[:, 0, 0], covariances[:, 1, 1] = a, d
    covariances[:, 0, 1] = covariances[:, 1, 0] = b
    return w, means, covariances, converged


def _mixture(
    xy: npt.NDArray[np.float64], k: int, random_state: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], bool]:
    """(weights, means, covariances, converged) of the regularised method's k-component mixture."""
    return _em(xy, k, random_state, BASE_REG_COVAR)


def fit_storage(xy: npt.ArrayLike, yaw: npt.ArrayLike, n_components: int, random_state: int) -> CostmapParams:
    """The storage costmap of the regularised methods: a ``n_components`` mixture and a wrapped normal each.

    What :class:`~costmap_learning.model.costmap.CostmapEstimator` with a fixed ``n_components`` fits
    (scikit-learn's ``reg_covar`` of 1e-6, each yaw to its most probable component), with the numpy EM
    of :func:`_em`; the ``thesis`` method keeps the scikit-learn estimator.

    Parameters
    ----------
    xy : array_like, shape (n, 2)
    yaw : array_like, shape (n,)
    n_components : int
        At most the number of distinct positions is used.
    random_state : int

    Returns
    -------
    CostmapParams

    Raises
    ------
    QueryError
        If the arrays are malformed.
    """
    points, yaws = checked_rows(xy, yaw)
    k = max(1, min(n_components, _n_distinct(points)))
    weights, means, covariances, converged = _em(points, k, random_state, STORAGE_REG_COVAR)
    logs = _component_logs(weights, means, covariances, points)
    o_means, o_vars, labels = _orientations(yaws, logs)
    return CostmapParams(
        means=means,
        covariances=covariances,
        weights=weights,
        orientation_means=o_means,
        orientation_variances=o_vars,
        points=points.copy(),
        yaws=yaws.copy(),
        labels=labels,
        silhouette={},
        converged=converged,
    )


def _n_distinct(xy: npt.NDArray[np.float64]) -> int:
    """Number of distinct rows of ``xy`` (n, 2), n >= 1: ``len(np.unique(xy, axis=0))`` by one lexsort."""
    ordered = xy[np.lexsort((xy[:, 1], xy[:, 0]))]
    return 1 + int(np.count_nonzero(np.any(ordered[1:] != ordered[:-1], axis=1)))


def _kfold(n: int, folds: int, random_state: int) -> list[tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]]:
    """(train, test) row indices of scikit-learn's ``KFold(folds, shuffle=True, random_state)``, the same folds.

    The rows are shuffled by ``RandomState(random_state)``; the first ``n % folds`` folds hold one row more;
    both index arrays are increasing.
    """
    order = np.arange(n)
    np.random.RandomState(random_state).shuffle(order)
    sizes = np.full(folds, n // folds)
    sizes[: n % folds] += 1
    out = []
    start = 0
    for size in sizes.tolist():
        held = np.zeros(n, dtype=bool)
        held[order[start : start + size]] = True
        out.append((np.flatnonzero(~held), np.flatnonzero(held)))
        start += size
    return out


def _component_logs(
    weights: npt.NDArray[np.float64],
    means: npt.NDArray[np.float64],
    covariances: npt.NDArray[np.float64],
    xy: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    # Weights are positive: every fit adds scikit-learn's 10 eps to each component's responsibility total.
    return np.asarray(gaussian_log_densities(means, covariances, xy) + np.log(weights)[None, :], dtype=np.float64)


def _circular_stats(
    cos_sum: npt.NDArray[np.float64], sin_sum: npt.NDArray[np.float64], total: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """:func:`~costmap_learning.circular.circular_mean_variance`, element-wise, from weighted sums.

    ``cos_sum``, ``sin_sum``: the weighted sums of the cosines and sines; ``total``: the weights' sum.
    """
    positive = total > 0.0
    safe = np.where(positive, total, 1.0)
    c, s = cos_sum / safe, sin_sum / safe
    r = np.hypot(c, s)
    uniform = r < MIN_RESULTANT
    mean = np.arctan2(s, c)
    mean = np.where(mean <= -math.pi, math.pi, mean)
    variance = np.maximum(-2.0 * np.log(np.clip(r, MIN_RESULTANT, 1.0)), MIN_VARIANCE)
    mean = np.where(uniform | ~positive, 0.0, mean)
    variance = np.where(uniform, -2.0 * math.log(MIN_RESULTANT), variance)
    return mean, np.where(positive, variance, math.inf)


def _orientations_batch(
    yaws: npt.NDArray[np.float64], logs: npt.NDArray[np.float64], backgrounds: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """:func:`_orientations` under each of several yaw ``backgrounds`` at once: means and variances (c, k)."""
    n, k = logs.shape
    labels = np.argmax(logs, axis=1)
    onehot = np.zeros((n, k))
    onehot[np.arange(n), labels] = 1.0
    counts = onehot.sum(axis=0)
    cos, sin = np.cos(yaws), np.sin(yaws)
    mean, variance = _circular_stats(cos @ onehot, sin @ onehot, counts)
    empty = counts == 0
    if empty.any():  # no row's most probable component: weigh every yaw by its responsibility
        resp = np.exp(logs[:, empty] - logsumexp(logs, axis=1)[:, None])
        mean[empty], variance[empty] = _circular_stats(cos @ resp, sin @ resp, resp.sum(axis=0))
    c = np.asarray(backgrounds, dtype=np.float64)
    means = np.tile(mean, (c.shape[0], 1))
    variances = np.tile(variance, (c.shape[0], 1))
    refit = (c > 0.0)[:, None] & (counts > 2)[None, :]
    if refit.any():
        for _ in range(YAW_EM_STEPS):
            wrapped = np.exp(wrapped_normal_log_pdf(yaws[None, :], means[:, labels], variances[:, labels]))
            wrapped *= (1.0 - c)[:, None]
            keep = wrapped / (wrapped + (c / (2.0 * math.pi))[:, None])
            m, v = _circular_stats((keep * cos) @ onehot, (keep * sin) @ onehot, keep @ onehot)
            means = np.where(refit, m, means)
            variances = np.where(refit, v, variances)
    return means, variances, labels.astype(np.int64)


def _orientations(
    yaws: npt.NDArray[np.float64], logs: npt.NDArray[np.float64], background: float = 0.0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Wrapped normal per component from the yaws of its rows; (means, variances, labels).

    With a yaw ``background`` weight, the wrapped normal is fitted under the model it is scored with,
    ``(1 - c) WN + c / 2 pi``, by a few EM steps: a yaw the wrapped normal cannot explain (a spoon laid the
    other way round) is mostly given to the background instead of widening the wrapped normal. A component
    that is no row's most probable one weighs every yaw by its responsibility.
    """
    means, variances, labels = _orientations_batch(yaws, logs, np.array([background]))
    return means[0], variances[0], labels


def _pooled_yaw(yaws: npt.NDArray[np.float64], background: float) -> tuple[float, float]:
    """(mean, variance) of one wrapped normal fitted to all ``yaws`` under the yaw ``background``."""
    m, v, _ = _orientations(yaws, np.zeros((yaws.shape[0], 1)), background)
    return float(m[0]), float(v[0])


def _yaw_models(
    pooled: tuple[float, float],
    n: int,
    means: npt.NDArray[np.float64],
    variances: npt.NDArray[np.float64],
    counts: npt.NDArray[np.float64],
    floor: float,
    shrinkage: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Each component's (mean, variance), regularised; an infinite ``shrinkage`` gives every one ``pooled``.

    Pooled, every component gets the wrapped normal of all the type's ``n`` yaws (:func:`_pooled_yaw`): for
    a type whose yaw does not depend on where it stands (a milk carton), that is estimated from all rows
    instead of a few.
    """
    if math.isinf(shrinkage):
        v = regularise_variances([pooled[1]], [float(n)], floor, 0.0)
        return np.full(means.shape, pooled[0]), np.full(variances.shape, v[0])
    return means, regularise_variances(variances, counts, floor, shrinkage)


def regularise_covariances(
    covariances: npt.ArrayLike, counts: npt.ArrayLike, floor: float, shrinkage: float
) -> npt.NDArray[np.float64]:
    """Covariances shrunk towards their pooled mean, widened to the predictive spread, then floored.

    Parameters
    ----------
    covariances : array_like, shape (k, 2, 2)
    counts : array_like, shape (k,)
        Rows behind each component (weight x rows).
    floor : float
        Standard deviation floor of every direction, metres (:func:`floor_covariances`).
    shrinkage : float
        Pseudo-rows of the pooled covariance ``sum_j counts_j S_j / sum_j counts_j`` added to each component:
        ``S_j' = (counts_j S_j + shrinkage * pooled) / (counts_j + shrinkage)``. A component fitted on few rows
        borrows the spread of the others; 0 leaves them as they are. Then each is scaled by
        ``(counts_j + 1) / max(counts_j - 1, 1)`` (at most 3), the spread of a new placement under a Gaussian
        whose mean and covariance were estimated from ``counts_j`` rows.

    Returns
    -------
    ndarray, shape (k, 2, 2)
    """
    cov = np.asarray(covariances, dtype=np.float64)
    if shrinkage > 0.0:
        c = np.asarray(counts, dtype=np.float64)
        pooled = np.einsum("k,kij->ij", c, cov) / max(float(c.sum()), 1e-12)
        cov = (c[:, None, None] * cov + shrinkage * pooled[None]) / (c[:, None, None] + shrinkage)
    # The spread a new placement will have, not the fitted rows' maximum-likelihood one, which is too small
    # for a component of few rows: the Gaussian predictive scale (n + 1) / (n - 1) of a mean and covariance
    # estimated from n rows.
    cov = cov * _predictive_factor(counts)[:, None, None]
    return floor_covariances(cov, floor)


def regularise_variances(
    variances: npt.ArrayLike, counts: npt.ArrayLike, floor: float, shrinkage: float
) -> npt.NDArray[np.float64]:
    """Yaw variances shrunk and widened as :func:`regularise_covariances` does, then at least ``floor**2``.

    ``variances`` may have leading dimensions, shape (..., k): each row is regularised on its own.

    Returns
    -------
    ndarray, shape (..., k)
    """
    v = np.asarray(variances, dtype=np.float64)
    if shrinkage > 0.0:
        c = np.asarray(counts, dtype=np.float64)
        weighted = np.where(c > 0.0, c * v, 0.0)  # a component of no row (its variance may be inf) adds nothing
        pooled = weighted.sum(axis=-1, keepdims=True) / max(float(c.sum()), 1e-12)
        v = (weighted + shrinkage * pooled) / (c + shrinkage)
    v = v * _predictive_factor(counts)
    return np.asarray(np.maximum(v, floor * floor), dtype=np.float64)


def _predictive_factor(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``(n + 1) / max(n - 1, 1)`` per component of ``n`` rows (at most 3, for two rows): fit to predictive spread."""
    c = np.asarray(counts, dtype=np.float64)
    return np.asarray((c + 1.0) / np.maximum(c - 1.0, 1.0), dtype=np.float64)


def _regularise_grid(
    covariances: npt.NDArray[np.float64], counts: npt.NDArray[np.float64], pairs: list[tuple[float, float]]
) -> npt.NDArray[np.float64]:
    """:func:`regularise_covariances` for every (floor, shrinkage) of ``pairs``, shape (pairs, k, 2, 2).

    One eigendecomposition per shrinkage, shared by its floors.
    """
    out = np.empty((len(pairs), *covariances.shape))
    for shrinkage in dict.fromkeys(s for _, s in pairs):
        shrunk = regularise_covariances(covariances, counts, 0.0, shrinkage)
        values, vectors = np.linalg.eigh(0.5 * (shrunk + np.swapaxes(shrunk, 1, 2)))
        for i, (floor, s) in enumerate(pairs):
            if s == shrinkage:
                floored = np.maximum(values, floor * floor)
                out[i] = np.einsum("kij,kj,klj->kil", vectors, floored, vectors)
    return out


def _grid_component_logs(
    weights: npt.NDArray[np.float64],
    means: npt.NDArray[np.float64],
    covariances: npt.NDArray[np.float64],
    xy: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """:func:`_component_logs` under each of several covariance sets (g, k, 2, 2) at once: shape (g, n, k)."""
    a = covariances[..., 0, 0][:, None, :]
    b = (0.5 * (covariances[..., 0, 1] + covariances[..., 1, 0]))[:, None, :]
    d = covariances[..., 1, 1][:, None, :]
    det = a * d - b * b
    dx = (xy[:, None, 0] - means[None, :, 0])[None]
    dy = (xy[:, None, 1] - means[None, :, 1])[None]
    m2 = np.maximum((d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det, 0.0)
    return np.asarray(-LOG_2PI - 0.5 * np.log(det) - 0.5 * m2 + np.log(weights), dtype=np.float64)


class RegularisedCostmapEstimator:
    """The ``regularised`` method's costmap: BIC-chosen k, floors and backgrounds picked by inner CV.

    Parameters
    ----------
    k_max : int
        The largest k tried; k runs from 1 and stops early once BIC has not improved for two k.
    random_state : int
        Seed of the mixture fits and of the inner folds.
    symmetric : bool
        The type is rotationally symmetric: its yaw density is uniform.
    table : TableRect or None
        The rectangle of the background; ``None``: the placements' rectangle, padded.
    covariance_floors, background_weights, yaw_floors, yaw_background_weights : tuple of float
        The grids cross-validated inside the training rows (module constants by default).
    inner_folds : int
        Folds of that cross-validation.
    """

    def __init__(
        self,
        *,
        k_max: int = 9,
        random_state: int = 0,
        symmetric: bool = False,
        table: TableRect | None = None,
        covariance_floors: tuple[float, ...] = COVARIANCE_FLOORS,
        background_weights: tuple[float, ...] = BACKGROUND_WEIGHTS,
        yaw_floors: tuple[float, ...] = YAW_FLOORS,
        yaw_background_weights: tuple[float, ...] = YAW_BACKGROUND_WEIGHTS,
        shrinkages: tuple[float, ...] = SHRINKAGES,
        yaw_shrinkages: tuple[float, ...] = YAW_SHRINKAGES,
        inner_folds: int = INNER_FOLDS,
    ) -> None:
        self.k_max = k_max
        self.random_state = random_state
        self.symmetric = symmetric
        self.table = table
        self.covariance_floors = covariance_floors
        self.background_weights = background_weights
        self.yaw_floors = yaw_floors
        self.yaw_background_weights = yaw_background_weights
        self.shrinkages = shrinkages
        self.yaw_shrinkages = yaw_shrinkages
        self.inner_folds = inner_folds

    def _select_k(
        self, xy: npt.NDArray[np.float64]
    ) -> tuple[int, dict[int, float], tuple[npt.NDArray[np.float64], ...], bool]:
        """k by BIC over 1..k_max (at most half the rows, at most the distinct positions)."""
        n_distinct = _n_distinct(xy)
        k_top = max(1, min(self.k_max, n_distinct, xy.shape[0] // 2))
        bics: dict[int, float] = {}
        best: tuple[int, tuple[npt.NDArray[np.float64], ...], bool] | None = None
        for k in range(1, k_top + 1):
            weights, means, covariances, converged = _mixture(xy, k, self.random_state)
            # BIC of the mixture as it will be used, floored at the placement noise: unfloored, two rows a
            # few millimetres apart earn a component of their own, and a shared item one true spot gets 3.
            floored = floor_covariances(covariances, SELECTION_FLOOR)
            log_likelihood = float(logsumexp(_component_logs(weights, means, floored, xy), axis=1).sum())
            bic = -2.0 * log_likelihood + (6 * k - 1) * math.log(xy.shape[0])
            bics[k] = bic
            if best is None or bic < bics[best[0]]:
                best = (k, (weights, means, covariances), converged)
            elif k - best[0] >= 2:
                break
        assert best is not None
        return best[0], bics, best[1], best[2]

    def fit(self, xy: npt.ArrayLike, yaw: npt.ArrayLike) -> RegularisedCostmapEstimator:
        """Fit to positions ``xy`` (shape (n, 2)) and yaws ``yaw`` (shape (n,)); returns ``self``."""
        points, yaws = checked_rows(xy, yaw)
        area = placement_area(points, self.table)
        k, bics, (weights, means, covariances), converged = self._select_k(points)
        floor, shrinkage, background, yaw_floor, yaw_shrinkage, yaw_background = self._cross_validate(
            points, yaws, k, area, (weights, means, covariances)
        )
        covariances = regularise_covariances(covariances, weights * points.shape[0], floor, shrinkage)
        logs = _component_logs(weights, means, covariances, points)
        o_means, o_vars, labels = _orientations(yaws, logs, 0.0 if self.symmetric else yaw_background)
        counts = np.bincount(labels, minlength=k).astype(np.float64)
        pooled = _pooled_yaw(yaws, yaw_background) if math.isinf(yaw_shrinkage) else (0.0, 0.0)
        o_means, o_vars = _yaw_models(pooled, yaws.shape[0], o_means, o_vars, counts, yaw_floor, yaw_shrinkage)
        self.n_components_ = k
        self.bic_ = bics
        self.means_ = means
        self.covariances_ = covariances
        self.weights_ = weights
        self.orientation_means_ = o_means
        self.orientation_variances_ = o_vars
        self.labels_ = labels
        self.converged_ = converged
        self.covariance_floor_ = floor
        self.shrinkage_ = shrinkage
        self.yaw_shrinkage_ = yaw_shrinkage
        self.background_weight_ = background
        self.background_area_ = area
        self.yaw_floor_ = yaw_floor
        self.yaw_background_weight_ = yaw_background
        self._points = points
        self._yaws = yaws
        return self

    def _cross_validate(
        self, xy: npt.NDArray[np.float64], yaws: npt.NDArray[np.float64], k: int, area: float, start: Mixture
    ) -> tuple[float, float, float, float, float, float]:
        """(floor, shrinkage, background weight, yaw floor, yaw shrinkage, yaw background) scoring best inside.

        Every inner fold's mixture is fitted once; the position grid is scored on the fold's held-out rows in
        closed form, then the yaw grid under the chosen position parameters.
        """
        n = xy.shape[0]
        pairs = [(f, s) for s in self.shrinkages for f in self.covariance_floors]
        backgrounds = self.background_weights
        yaw_grid = [(f, t) for t in self.yaw_shrinkages for f in self.yaw_floors]
        yaw_backgrounds = self.yaw_background_weights
        if n < 2 * self.inner_folds:  # too few rows to hold any out: the middle of each grid
            f, s = pairs[len(pairs) // 2]
            yf, yt = yaw_grid[len(yaw_grid) // 2]
            return f, s, backgrounds[len(backgrounds) // 2], yf, yt, yaw_backgrounds[len(yaw_backgrounds) // 2]
        position = np.zeros((len(pairs), len(backgrounds)))
        log_background = np.log(np.asarray(backgrounds) / area)
        log_keep = np.log1p(-np.asarray(backgrounds))
        fits = []
        for train, test in _kfold(n, self.inner_folds, self.random_state):
            # Each fold's mixture is fitted from the fold's training rows alone (k-means initialised on them),
            # so nothing of its held-out rows reaches it; only k comes from the fit on all rows.
            kk = max(1, min(k, _n_distinct(xy[train])))
            weights, means, covariances, _ = _mixture(xy[train], kk, self.random_state)
            fits.append((train, test, weights, means, covariances))
            regular = _regularise_grid(covariances, weights * len(train), pairs)
            mix = logsumexp(_grid_component_logs(weights, means, regular, xy[test]), axis=-1)
            position += np.logaddexp(log_keep[None, None, :] + mix[:, :, None], log_background).sum(axis=1)
        pi, bi = np.unravel_index(np.argmax(position), position.shape)
        floor, shrinkage = pairs[pi]
        if self.symmetric:
            return floor, shrinkage, backgrounds[bi], 0.0, 0.0, 0.0
        c = np.asarray(yaw_backgrounds, dtype=np.float64)
        yaw = np.zeros((len(yaw_backgrounds), len(yaw_grid)))
        yaw_floor_squares = np.array([f * f for f in self.yaw_floors], dtype=np.float64)
        for train, test, weights, means, covariances in fits:
            if len(weights) == 1:  # every row is the one component's: its yaws need no position density
                train_logs = np.zeros((len(train), 1))
                held_out = np.zeros(len(test), dtype=np.intp)
            else:
                regular = regularise_covariances(covariances, weights * len(train), floor, shrinkage)
                train_logs = _component_logs(weights, means, regular, xy[train])
                held_out = np.argmax(_component_logs(weights, means, regular, xy[test]), axis=1)
            o_means, o_vars, labels = _orientations_batch(yaws[train], train_logs, c)  # (c, k) each
            counts = np.bincount(labels, minlength=len(weights)).astype(np.float64)
            if len(weights) == 1:  # one component holds every row: it is the pooled yaw model already
                p_means, p_vars = o_means, o_vars
            else:
                p_means, p_vars, _ = _orientations_batch(yaws[train], np.zeros((len(train), 1)), c)
            grid_means = np.empty((len(c), len(yaw_grid), held_out.shape[0]))
            grid_vars = np.empty_like(grid_means)
            # yaw_grid runs over the floors within each shrinkage: one block of floors per shrinkage, whose
            # variances are the shrunk ones raised to each floor (regularise_variances with that floor).
            for b, yt in enumerate(self.yaw_shrinkages):
                block = slice(b * len(self.yaw_floors), (b + 1) * len(self.yaw_floors))
                if math.isinf(yt):  # one yaw model for every component: the pooled one (see _yaw_models)
                    grid_means[:, block, :] = p_means[:, None, :]
                    shrunk = regularise_variances(p_vars, [float(len(train))], 0.0, 0.0)
                else:
                    grid_means[:, block, :] = o_means[:, None, held_out]
                    shrunk = regularise_variances(o_vars, counts, 0.0, yt)[:, held_out]
                grid_vars[:, block, :] = np.maximum(shrunk[:, None, :], yaw_floor_squares[None, :, None])
            wrapped = wrapped_normal_log_pdf(yaws[test][None, None, :], grid_means, grid_vars)
            yaw += np.logaddexp(np.log1p(-c)[:, None, None] + wrapped, (np.log(c) - LOG_2PI)[:, None, None]).sum(axis=2)
        best_c, best_g = (int(i) for i in np.unravel_index(np.argmax(yaw), yaw.shape))
        yaw_floor, yaw_shrinkage = yaw_grid[best_g]
        return floor, shrinkage, backgrounds[bi], yaw_floor, yaw_shrinkage, yaw_backgrounds[best_c]

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise NotFittedError("this RegularisedCostmapEstimator is not fitted yet; call fit(xy, yaw) first")

    def params(self) -> CostmapParams:
        """The fitted parameters as an immutable record; ``silhouette`` is empty (k was chosen by BIC)."""
        self._check_fitted()
        return CostmapParams(
            means=np.array(self.means_),
            covariances=np.array(self.covariances_),
            weights=np.array(self.weights_),
            orientation_means=np.array(self.orientation_means_),
            orientation_variances=np.array(self.orientation_variances_),
            points=np.array(self._points),
            yaws=np.array(self._yaws),
            labels=np.array(self.labels_),
            silhouette={},
            converged=self.converged_,
            background_weight=float(self.background_weight_),
            background_area=float(self.background_area_),
            yaw_background_weight=float(self.yaw_background_weight_),
            yaw_symmetric=bool(self.symmetric),
        )
