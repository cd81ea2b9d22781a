"""Fitting methods of destination costmaps (``FitConfig.method``, see :data:`METHODS`).

``thesis``
    The seed procedure of SPEC 3, faithful: k (2..9) by the best silhouette score of k-means with 10
    restarts, a full-covariance Gaussian mixture (scikit-learn's ``reg_covar`` of 1e-6), one wrapped normal
    per component from the yaws of the rows it is most probable for, no background.

``regularised`` (the default)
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
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from sklearn.model_selection import KFold

from costmap_learning.circular import circular_mean_variance
from costmap_learning.config import FIT_METHODS, FitConfig, TableRect
from costmap_learning.errors import ConfigError, NotFittedError, QueryError
from costmap_learning.model.costmap import CostmapEstimator
from costmap_learning.model.density import (
    LOG_2PI,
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
    "floor_covariances",
    "placement_area",
]

logger = logging.getLogger(__name__)

METHODS: tuple[str, ...] = FIT_METHODS
"""The names ``FitConfig.method`` accepts, the default ``regularised`` among them."""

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


def _mixture(
    xy: npt.NDArray[np.float64], k: int, random_state: int, start: Mixture | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], bool]:
    """(weights, means, covariances, converged) of a k-component full-covariance mixture.

    ``start``, a mixture of k components (the fit on all rows, for an inner fold), replaces the k-means
    initialisation: the fold's EM starts where the full fit ended, which is faster and keeps the fold's
    components matched to the full fit's.
    """
    init: dict[str, Any] = {}
    if start is not None and start[0].shape[0] == k:
        init = {
            "weights_init": start[0],
            "means_init": start[1],
            "precisions_init": np.linalg.inv(start[2]),
        }
    mixture = GaussianMixture(
        n_components=k,
        covariance_type="full",
        init_params="kmeans",
        reg_covar=BASE_REG_COVAR,
        random_state=random_state,
        **init,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        mixture.fit(xy)
    for w in caught:
        logger.debug("Gaussian mixture with %d components: %s", k, w.message)
    return mixture.weights_, mixture.means_, mixture.covariances_, bool(mixture.converged_)


def _component_logs(
    weights: npt.NDArray[np.float64],
    means: npt.NDArray[np.float64],
    covariances: npt.NDArray[np.float64],
    xy: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    with np.errstate(divide="ignore"):
        return np.asarray(gaussian_log_densities(means, covariances, xy) + np.log(weights)[None, :], dtype=np.float64)


def _orientations(
    yaws: npt.NDArray[np.float64], logs: npt.NDArray[np.float64], background: float = 0.0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Wrapped normal per component from the yaws of its rows; (means, variances, labels).

    With a yaw ``background`` weight, the wrapped normal is fitted under the model it is scored with,
    ``(1 - c) WN + c / 2 pi``, by a few EM steps: a yaw the wrapped normal cannot explain (a spoon laid the
    other way round) is mostly given to the background instead of widening the wrapped normal.
    """
    k = logs.shape[1]
    labels = np.argmax(logs, axis=1)
    means = np.empty(k)
    variances = np.empty(k)
    for j in range(k):
        mine = labels == j
        if mine.any():
            own = yaws[mine]
            means[j], variances[j] = circular_mean_variance(own)
            for _ in range(YAW_EM_STEPS if background > 0.0 and own.size > 2 else 0):
                wrapped = np.exp(wrapped_normal_log_pdf(own, means[j], variances[j])) * (1.0 - background)
                keep = wrapped / (wrapped + background / (2.0 * math.pi))
                means[j], variances[j] = circular_mean_variance(own, keep)
        else:  # no row's most probable component: weigh every yaw by its responsibility
            resp = np.exp(logs[:, j] - logsumexp(logs, axis=1))
            means[j], variances[j] = circular_mean_variance(yaws, resp)
    return means, variances, labels.astype(np.int64)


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

    Returns
    -------
    ndarray, shape (k,)
    """
    v = np.asarray(variances, dtype=np.float64)
    if shrinkage > 0.0:
        c = np.asarray(counts, dtype=np.float64)
        pooled = float(np.dot(c, v)) / max(float(c.sum()), 1e-12)
        v = (c * v + shrinkage * pooled) / (c + shrinkage)
    v = v * _predictive_factor(counts)
    return np.asarray(np.maximum(v, floor * floor), dtype=np.float64)


def _predictive_factor(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``(n + 1) / max(n - 1, 1)`` per component of ``n`` rows (at most 3, for two rows): fit to predictive spread."""
    c = np.asarray(counts, dtype=np.float64)
    return np.asarray((c + 1.0) / np.maximum(c - 1.0, 1.0), dtype=np.float64)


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
        n_distinct = len(np.unique(xy, axis=0))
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
        points = np.asarray(xy, dtype=np.float64)
        yaws = np.asarray(yaw, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            raise QueryError(f"expected positions of shape (n, 2), got {points.shape}")
        if yaws.shape != (points.shape[0],):
            raise QueryError(f"expected {points.shape[0]} yaws to match the positions, got shape {yaws.shape}")
        if points.shape[0] == 0 or not (np.isfinite(points).all() and np.isfinite(yaws).all()):
            raise QueryError("expected at least one row and only finite positions and yaws")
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
        for train, test in KFold(self.inner_folds, shuffle=True, random_state=self.random_state).split(xy):
            kk = max(1, min(k, len(np.unique(xy[train], axis=0))))
            weights, means, covariances, _ = _mixture(xy[train], kk, self.random_state, start)
            fits.append((train, test, weights, means, covariances))
            for i, (floor, shrinkage) in enumerate(pairs):
                regular = regularise_covariances(covariances, weights * len(train), floor, shrinkage)
                mix = logsumexp(_component_logs(weights, means, regular, xy[test]), axis=1)
                position[i] += np.logaddexp(log_keep[None, :] + mix[:, None], log_background[None, :]).sum(axis=0)
        pi, bi = np.unravel_index(np.argmax(position), position.shape)
        floor, shrinkage = pairs[pi]
        if self.symmetric:
            return floor, shrinkage, backgrounds[bi], 0.0, 0.0, 0.0
        yaw = np.zeros((len(yaw_backgrounds), len(yaw_grid)))
        for train, test, weights, means, covariances in fits:
            regular = regularise_covariances(covariances, weights * len(train), floor, shrinkage)
            train_logs = _component_logs(weights, means, regular, xy[train])
            held_out = np.argmax(_component_logs(weights, means, regular, xy[test]), axis=1)
            for ci, c in enumerate(yaw_backgrounds):
                o_means, o_vars, labels = _orientations(yaws[train], train_logs, c)
                counts = np.bincount(labels, minlength=len(weights)).astype(np.float64)
                pooled = _pooled_yaw(yaws[train], c)
                models = [_yaw_models(pooled, len(train), o_means, o_vars, counts, yf, yt) for yf, yt in yaw_grid]
                wrapped = wrapped_normal_log_pdf(
                    yaws[test][None, :],
                    np.stack([m[held_out] for m, _ in models]),
                    np.stack([v[held_out] for _, v in models]),
                )
                yaw[ci] += np.logaddexp(math.log1p(-c) + wrapped, math.log(c) - LOG_2PI).sum(axis=1)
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
