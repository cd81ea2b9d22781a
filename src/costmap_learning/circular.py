"""Circular statistics of yaw angles.

Yaw is circular: -3.1 and 3.1 rad are 0.08 rad apart. Every function here treats it that way. Means are
reported in (-pi, pi]; the spread is the variance of the equivalent wrapped normal, sigma^2 = -2 ln R, where
R is the mean resultant length.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = [
    "MIN_VARIANCE",
    "circular_difference",
    "circular_mean_variance",
    "wrap_angle",
    "wrap_angles",
    "wrapped_normal_pdf",
]

MIN_VARIANCE = 1e-4
"""Floor of an orientation variance, rad^2: a single yaw, or identical yaws, get this spread."""

MIN_RESULTANT = 1e-9
"""Mean resultant lengths below this count as uniform, so variances stay finite."""


def wrap_angle(angle: float) -> float:
    """Wrap one angle into (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Wrap an array of angles into (-pi, pi]; same shape as the input."""
    a = np.asarray(angles, dtype=np.float64)
    wrapped = np.remainder(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped <= -np.pi, np.pi, wrapped)


def circular_difference(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Signed smallest difference a - b, in (-pi, pi]; arrays broadcast."""
    return wrap_angles(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def circular_mean_variance(angles: npt.ArrayLike, weights: npt.ArrayLike | None = None) -> tuple[float, float]:
    """Circular mean and wrapped-normal variance of angles.

    Parameters
    ----------
    angles : array_like, shape (n,)
        Angles in radians, any range.
    weights : array_like, shape (n,), optional
        Non-negative weights, e.g. mixture responsibilities.

    Returns
    -------
    mean : float
        In (-pi, pi].
    variance : float
        ``-2 ln R``, at least :data:`MIN_VARIANCE`. Uniform input gives mean 0 and the largest variance,
        ``-2 ln MIN_RESULTANT``; empty input or zero weights give ``inf``.
    """
    a = np.asarray(angles, dtype=np.float64).ravel()
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    total = float(w.sum())
    if a.size == 0 or total <= 0.0:
        return 0.0, math.inf
    c = float(np.dot(w, np.cos(a))) / total
    s = float(np.dot(w, np.sin(a))) / total
    r = math.hypot(c, s)
    if r < MIN_RESULTANT:
        return 0.0, -2.0 * math.log(MIN_RESULTANT)
    variance = -2.0 * math.log(min(r, 1.0))
    return wrap_angle(math.atan2(s, c)), max(variance, MIN_VARIANCE)


def wrapped_normal_pdf(angles: npt.ArrayLike, mean: float, variance: float, terms: int = 4) -> npt.NDArray[np.float64]:
    """Density of a wrapped normal on (-pi, pi].

    Parameters
    ----------
    angles : array_like, shape (n,)
    mean, variance : float
        The wrapped normal's parameters (variance of the unwrapped normal, rad^2).
    terms : int
        Number of wraps summed on each side; 4 is exact to float precision for variance < 4.

    Returns
    -------
    ndarray, shape (n,)
    """
    d = circular_difference(angles, mean)
    if not math.isfinite(variance):
        return np.full_like(d, 1.0 / (2.0 * math.pi))
    k = np.arange(-terms, terms + 1, dtype=np.float64)[:, None] * 2.0 * math.pi
    dens = np.exp(-((d[None, :] + k) ** 2) / (2.0 * variance)).sum(axis=0)
    return np.asarray(dens / math.sqrt(2.0 * math.pi * variance), dtype=np.float64)
