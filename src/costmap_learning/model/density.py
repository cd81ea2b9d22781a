"""Densities of a fitted costmap: positions under the mixture and its uniform background, yaws per component.

Pure functions of :class:`~costmap_learning.model.records.CostmapParams`, in log space throughout, numpy only
(answering from a saved model needs no scikit-learn). The normalised position density of a costmap is::

    p(xy) = (1 - b) * sum_j w_j N(xy; mu_j, Sigma_j)  +  b / A

with ``b = params.background_weight`` and ``A = params.background_area`` (m^2; the table's rectangle): the
background is part of the scored density, never a component sent to planners. A costmap without background
(``b = 0``, as every ``thesis`` fit) is the plain mixture. The yaw density of component ``j`` is::

    q(yaw | j) = (1 - c) * WN(yaw; m_j, s2_j)  +  c / (2 pi)

with ``c = params.yaw_background_weight``, and ``1 / (2 pi)`` for every component of a rotationally symmetric
type (``params.yaw_symmetric``). WN is the wrapped normal of :mod:`costmap_learning.circular`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from costmap_learning.errors import QueryError
from costmap_learning.model.records import CostmapParams

__all__ = [
    "checked_rows",
    "component_log_densities",
    "gaussian_log_densities",
    "logsumexp",
    "mahalanobis_distances",
    "most_probable_component",
    "position_log_density",
    "wrapped_normal_log_pdf",
    "yaw_log_density",
]

LOG_2PI = math.log(2.0 * math.pi)
_TWO_PI = 2.0 * math.pi


def logsumexp(a: npt.NDArray[np.float64], axis: int = -1) -> npt.NDArray[np.float64]:
    """``log(sum(exp(a), axis))``, stable for large and ``-inf`` entries; all ``-inf`` gives ``-inf``."""
    peak = np.max(a, axis=axis, keepdims=True)
    finite = np.isfinite(peak)
    if not finite.all():
        peak = np.where(finite, peak, 0.0)
    total = np.asarray(np.sum(np.exp(a - peak), axis=axis))
    out = np.log(total, out=np.full(total.shape, -np.inf), where=total > 0.0)  # no divide warning for all -inf
    return np.asarray(out + np.squeeze(peak, axis=axis), dtype=np.float64)


def _points(xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    points = np.asarray(xy, dtype=np.float64)
    if points.ndim == 1 and points.shape == (2,):
        points = points[None, :]
    if points.ndim != 2 or points.shape[1] != 2:
        raise QueryError(f"expected positions of shape (n, 2), got {points.shape}")
    return points


def _squared_mahalanobis(
    means: npt.NDArray[np.float64], covariances: npt.NDArray[np.float64], points: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Squared Mahalanobis distances (n, k) and log-determinants (k,) of 2x2 covariances, in closed form."""
    a = covariances[:, 0, 0]
    b = 0.5 * (covariances[:, 0, 1] + covariances[:, 1, 0])
    d = covariances[:, 1, 1]
    det = a * d - b * b
    dx = points[:, None, 0] - means[None, :, 0]
    dy = points[:, None, 1] - means[None, :, 1]
    m2 = (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det
    return np.maximum(m2, 0.0), np.log(det)


def gaussian_log_densities(
    means: npt.ArrayLike, covariances: npt.ArrayLike, xy: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Log density of every point under every 2-D Gaussian.

    Parameters
    ----------
    means : array_like, shape (k, 2)
    covariances : array_like, shape (k, 2, 2)
        Positive definite.
    xy : array_like, shape (n, 2)

    Returns
    -------
    ndarray, shape (n, k)
    """
    m2, logdet = _squared_mahalanobis(
        np.asarray(means, dtype=np.float64), np.asarray(covariances, dtype=np.float64), _points(xy)
    )
    return np.asarray(-LOG_2PI - 0.5 * logdet[None, :] - 0.5 * m2, dtype=np.float64)


def component_log_densities(params: CostmapParams, xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``log(w_j * N_j(xy))`` of every point and component of the mixture (background not included).

    Parameters
    ----------
    params : CostmapParams
    xy : array_like, shape (n, 2)
        Positions, the costmap's frame, metres.

    Returns
    -------
    ndarray, shape (n, k)
    """
    with np.errstate(divide="ignore"):
        log_w = np.log(params.weights)
    return np.asarray(gaussian_log_densities(params.means, params.covariances, xy) + log_w[None, :], dtype=np.float64)


def position_log_density(params: CostmapParams, xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Log of the whole normalised position density, the uniform background included (module docstring).

    Parameters
    ----------
    params : CostmapParams
    xy : array_like, shape (n, 2)

    Returns
    -------
    ndarray, shape (n,)
        In log (1 / m^2). With a background the value is at least ``log(b / A)`` everywhere.
    """
    mixture = logsumexp(component_log_densities(params, xy), axis=1)
    b = float(params.background_weight)
    if b <= 0.0 or params.background_area <= 0.0:
        return mixture
    background = math.log(b / params.background_area)
    return np.asarray(np.logaddexp(math.log1p(-b) + mixture, background), dtype=np.float64)


def mahalanobis_distances(params: CostmapParams, xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Mahalanobis distance of every point to every component.

    Returns
    -------
    ndarray, shape (n, k)
        ``sqrt((x - mu_j)^T Sigma_j^-1 (x - mu_j))``.
    """
    m2, _ = _squared_mahalanobis(params.means, params.covariances, _points(xy))
    return np.asarray(np.sqrt(m2), dtype=np.float64)


def most_probable_component(params: CostmapParams, xy: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Index of the component with the highest ``w_j * N_j(xy)`` for every point (scikit-learn's ``predict``).

    Returns
    -------
    ndarray of int, shape (n,)
    """
    return np.asarray(np.argmax(component_log_densities(params, xy), axis=1), dtype=np.int64)


def _wraps(max_variance: float) -> int:
    """Wraps summed on each side so that the first one left out is below double precision (``e**-40``).

    For ``d`` in (-pi, pi] the term of wrap ``j`` relative to the central one is at most
    ``exp(-2 pi^2 (j - 1) j / s2)``; the first left out, ``j = T + 1``, is below ``e**-40`` once
    ``T (T + 1) >= 40 s2 / (2 pi^2)``. One wrap suffices for ``s2 < 1``.
    """
    need = 40.0 * max_variance / (2.0 * math.pi * math.pi)
    t = 1
    while t * (t + 1) < need:
        t += 1
    return t


def wrapped_normal_log_pdf(
    angles: npt.ArrayLike, means: npt.ArrayLike, variances: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Log density of a wrapped normal, element-wise, computed in log space.

    Parameters
    ----------
    angles, means, variances : array_like, broadcast together
        Radians; variances of the unwrapped normal in rad^2. An infinite variance is the uniform density.

    Returns
    -------
    ndarray
        ``log sum_j N(d + 2 pi j; 0, s2)`` with ``d`` the circular difference in (-pi, pi]: the central term
        ``j = 0`` is the largest, so the sum is ``-d^2 / (2 s2) + log(1 + sum_{j != 0} e^(z_j - z_0))`` with
        every exponent at most 0, and as many wraps as the largest finite variance needs for double
        precision (one for variances below 1 rad^2).
    """
    d = np.asarray(
        np.remainder(np.asarray(angles, dtype=np.float64) - np.asarray(means, dtype=np.float64) + math.pi, _TWO_PI)
        - math.pi
    )
    d[d <= -math.pi] = math.pi  # the circular difference, in (-pi, pi]
    var = np.asarray(variances, dtype=np.float64)
    if var.ndim == 0:  # one variance for every angle: scalar arithmetic, no broadcast copies
        v0 = float(var)
        if not math.isfinite(v0):
            return np.full(d.shape, -LOG_2PI, dtype=np.float64)
        rest = np.ones(d.shape)
        for j in range(1, _wraps(v0) + 1):
            step = 2.0 * math.pi * j / v0
            rest += np.exp(-step * (math.pi * j + d)) + np.exp(-step * (math.pi * j - d))
        return np.asarray(-(d * d) / (2.0 * v0) + np.log(rest) - 0.5 * (LOG_2PI + math.log(v0)), dtype=np.float64)
    if d.shape != var.shape:
        d, var = np.broadcast_arrays(d, var)
    finite = np.isfinite(var)
    every = bool(finite.all())
    if not every and not finite.any():
        return np.full(d.shape, -LOG_2PI, dtype=np.float64)
    dd, v = (d, var) if every else (d[finite], var[finite])
    rest = np.ones(dd.shape)
    for j in range(1, _wraps(float(v.max())) + 1):
        step = 2.0 * math.pi * j
        rest += np.exp(-step * (math.pi * j + dd) / v) + np.exp(-step * (math.pi * j - dd) / v)
    values = -(dd * dd) / (2.0 * v) + np.log(rest) - 0.5 * (LOG_2PI + np.log(v))
    if every:
        return np.asarray(values, dtype=np.float64)
    out = np.full(d.shape, -LOG_2PI, dtype=np.float64)
    out[finite] = values
    return out


def yaw_log_density(params: CostmapParams, components: npt.ArrayLike, yaws: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Log density of each yaw under its row's component's orientation model, background and symmetry included.

    Parameters
    ----------
    params : CostmapParams
    components : array_like of int, shape (n,)
        The component of each row, e.g. :func:`most_probable_component` of its position.
    yaws : array_like, shape (n,)
        Radians, any range.

    Returns
    -------
    ndarray, shape (n,)
        In log (1 / rad); ``-log(2 pi)`` for every row of a symmetric type.
    """
    comp = np.asarray(components, dtype=np.int64)
    angles = np.asarray(yaws, dtype=np.float64)
    if comp.shape != angles.shape or comp.ndim != 1:
        raise QueryError(f"expected one component per yaw, got shapes {comp.shape} and {angles.shape}")
    if comp.size and (comp.min() < 0 or comp.max() >= params.n_components):
        raise QueryError(f"component indices must lie in 0..{params.n_components - 1}")
    if params.yaw_symmetric:
        return np.full(angles.shape, -LOG_2PI, dtype=np.float64)
    wrapped = wrapped_normal_log_pdf(angles, params.orientation_means[comp], params.orientation_variances[comp])
    c = float(params.yaw_background_weight)
    if c <= 0.0:
        return wrapped
    return np.asarray(np.logaddexp(math.log1p(-c) + wrapped, math.log(c) - LOG_2PI), dtype=np.float64)


def checked_rows(xy: npt.ArrayLike, yaw: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Positions (n, 2) and yaws (n,) as float arrays; :class:`QueryError` if malformed, empty or not finite."""
    points = np.asarray(xy, dtype=np.float64)
    yaws = np.asarray(yaw, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise QueryError(f"expected positions of shape (n, 2), got {points.shape}")
    if yaws.shape != (points.shape[0],):
        raise QueryError(f"expected {points.shape[0]} yaws to match the positions, got shape {yaws.shape}")
    if points.shape[0] == 0 or not (np.isfinite(points).all() and np.isfinite(yaws).all()):
        raise QueryError("expected at least one row and only finite positions and yaws")
    return points, yaws
