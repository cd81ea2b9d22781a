"""The costmap estimator: a 2-D Gaussian mixture over positions, one circular orientation model per component.

It follows scikit-learn's estimator contract: the constructor only stores its parameters, ``fit`` validates
its input and returns ``self``, fitted state ends in ``_``, and using an unfitted estimator raises
:class:`~costmap_learning.errors.NotFittedError`.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import numpy.typing as npt
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from costmap_learning.circular import circular_mean_variance
from costmap_learning.errors import NotFittedError
from costmap_learning.model.density import checked_rows
from costmap_learning.model.records import CostmapParams
from costmap_learning.model.selection import select_n_components, silhouette_scores

__all__ = ["CostmapEstimator"]

logger = logging.getLogger(__name__)


class CostmapEstimator:
    """Fit a costmap to positions and yaws.

    Parameters
    ----------
    n_components : int or None
        Fixed component count; ``None`` chooses it by silhouette score over ``k_min..k_max``.
    k_min, k_max : int
        The silhouette search range.
    random_state : int
        Seed of k-means and of the Gaussian mixture.
    n_init : int
        k-means restarts of the silhouette search (the thesis procedure's 10).

    This is the ``thesis`` method's estimator (SPEC 3); :mod:`costmap_learning.model.methods` has the others.
    """

    def __init__(
        self,
        *,
        n_components: int | None = None,
        k_min: int = 2,
        k_max: int = 9,
        random_state: int = 0,
        n_init: int = 10,
    ) -> None:
        self.n_components = n_components
        self.k_min = k_min
        self.k_max = k_max
        self.random_state = random_state
        self.n_init = n_init

    def fit(self, xy: npt.ArrayLike, yaw: npt.ArrayLike) -> CostmapEstimator:
        """Fit the mixture to ``xy`` (shape (n, 2)) and the orientation models to ``yaw`` (shape (n,))."""
        points, yaws = checked_rows(xy, yaw)

        if self.n_components is None:
            scores = silhouette_scores(points, self.k_min, self.k_max, self.random_state, self.n_init)
            k = select_n_components(scores)
        else:
            scores = {}
            k = self.n_components
        k = max(1, min(k, len(np.unique(points, axis=0))))
        mixture = GaussianMixture(
            n_components=k, covariance_type="full", init_params="kmeans", random_state=self.random_state
        )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            mixture.fit(points)
        for w in caught:
            logger.warning("Gaussian mixture with %d components: %s", k, w.message)
        responsibilities = mixture.predict_proba(points)
        labels = responsibilities.argmax(axis=1)
        o_means = np.empty(k)
        o_vars = np.empty(k)
        for j in range(k):
            mine = labels == j
            # A component that is no row's most probable one still needs an orientation: weigh every
            # yaw by its responsibility instead.
            if mine.any():
                o_means[j], o_vars[j] = circular_mean_variance(yaws[mine])
            else:
                o_means[j], o_vars[j] = circular_mean_variance(yaws, responsibilities[:, j])

        self.n_components_ = k
        self.silhouette_scores_ = scores
        self.means_ = mixture.means_
        self.covariances_ = mixture.covariances_
        self.weights_ = mixture.weights_
        self.orientation_means_ = o_means
        self.orientation_variances_ = o_vars
        self.labels_ = labels.astype(np.int64)
        self.converged_ = bool(mixture.converged_)
        self._points = points
        self._yaws = yaws
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise NotFittedError("this CostmapEstimator is not fitted yet; call fit(xy, yaw) first")

    def params(self) -> CostmapParams:
        """The fitted parameters as an immutable record."""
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
            silhouette=dict(self.silhouette_scores_),
            converged=self.converged_,
        )
