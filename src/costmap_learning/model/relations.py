"""Relations between the destination components of different object types (SPEC 3)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["nearest_components"]


def nearest_components(means_a: npt.NDArray[np.float64], means_b: npt.NDArray[np.float64]) -> tuple[int, ...]:
    """Link each component of A to the component of B whose mean is nearest (Euclidean).

    Parameters
    ----------
    means_a : ndarray, shape (ka, 2)
    means_b : ndarray, shape (kb, 2)

    Returns
    -------
    tuple of int, length ka
        Entry i is the index j in B linked to component i of A. Ties go to the lower j.
    """
    d = np.linalg.norm(means_a[:, None, :] - means_b[None, :, :], axis=2)
    return tuple(int(j) for j in d.argmin(axis=1))
