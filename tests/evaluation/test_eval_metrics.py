"""Each metric of evaluate on small cases computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from costmap_learning.evaluation.metrics import (
    coverage,
    k_recovery,
    quantile,
    summarise_log_likelihood,
    summarise_next_object,
)
from costmap_learning.model import density
from costmap_learning.model.records import CostmapParams


def _gaussian(mean: tuple[float, float], cov: list[list[float]], **extra: object) -> CostmapParams:
    return CostmapParams(
        means=np.array([mean]),
        covariances=np.array([cov]),
        weights=np.array([1.0]),
        orientation_means=np.array([0.0]),
        orientation_variances=np.array([0.1]),
        points=np.zeros((1, 2)),
        yaws=np.zeros(1),
        labels=np.zeros(1, dtype=np.int64),
        silhouette={},
        **extra,  # type: ignore[arg-type]
    )


def test_held_out_log_likelihood_of_a_single_gaussian_is_the_formula() -> None:
    mean, cov = np.array([0.1, -0.2]), np.array([[0.04, 0.01], [0.01, 0.09]])
    points = np.array([[0.1, -0.2], [0.3, -0.1], [-0.5, 0.4]])
    d = points - mean
    by_hand = [
        -math.log(2 * math.pi) - 0.5 * math.log(np.linalg.det(cov)) - 0.5 * float(v @ np.linalg.inv(cov) @ v) for v in d
    ]
    scored = density.position_log_density(_gaussian((0.1, -0.2), cov.tolist()), points)
    np.testing.assert_allclose(scored, by_hand, rtol=1e-12)
    summary = summarise_log_likelihood(scored)
    assert summary.n == 3
    assert summary.mean == pytest.approx(sum(by_hand) / 3, rel=1e-12)
    assert summary.median == pytest.approx(sorted(by_hand)[1], rel=1e-12)
    assert summary.worst == pytest.approx(min(by_hand), rel=1e-12)


def test_the_background_bounds_the_worst_held_out_log_likelihood() -> None:
    params = _gaussian((0.0, 0.0), [[1e-4, 0.0], [0.0, 1e-4]], background_weight=0.05, background_area=2.0)
    far = density.position_log_density(params, np.array([[5.0, 5.0]]))
    assert far[0] == pytest.approx(math.log(0.05 / 2.0), rel=1e-9)


def test_coverage_counts_a_demo_at_mahalanobis_2_9_and_not_one_at_3_1() -> None:
    params = _gaussian((0.0, 0.0), [[0.01, 0.0], [0.0, 0.04]])  # sigma 0.1 m along x, 0.2 m along y
    inside, outside = np.array([[0.29, 0.0]]), np.array([[0.0, -0.62]])
    assert density.mahalanobis_distances(params, inside)[0, 0] == pytest.approx(2.9)
    assert density.mahalanobis_distances(params, outside)[0, 0] == pytest.approx(3.1)
    assert coverage(density.mahalanobis_distances(params, inside)) == 1.0
    assert coverage(density.mahalanobis_distances(params, outside)) == 0.0
    assert coverage(density.mahalanobis_distances(params, np.vstack([inside, outside]))) == 0.5


def test_coverage_needs_only_one_component_within_3() -> None:
    # row 0 is 5 from the first component but 1 from the second; row 1 is 4 and 3.5 away
    assert coverage(np.array([[5.0, 1.0], [4.0, 3.5]])) == 0.5
    assert math.isnan(coverage(np.zeros((0, 2))))


def test_quantile_interpolates_and_keeps_unanswered_queries_infinite() -> None:
    assert quantile([0.01, 0.03], 0.5) == pytest.approx(0.02)
    assert quantile([0.03, 0.01, math.inf], 0.5) == pytest.approx(0.03)
    assert quantile([0.01, 0.03, math.inf], 0.9) == math.inf
    assert quantile([0.01, 0.02, 0.03, 0.04, 0.05], 0.9) == pytest.approx(0.046)
    assert math.isnan(quantile([], 0.5))


def test_next_object_summary_by_hand() -> None:
    summary = summarise_next_object([0.04, 0.05, 0.08, 0.15, 0.30, math.inf])
    assert (summary.n, summary.unanswered) == (6, 1)
    assert summary.median == pytest.approx((0.08 + 0.15) / 2)
    assert summary.p90 == math.inf  # between 0.30 and the unanswered query
    assert summary.within == {0.05: pytest.approx(2 / 6), 0.10: pytest.approx(3 / 6), 0.20: pytest.approx(4 / 6)}


def test_k_recovery_share_and_misses() -> None:
    a, b = ("K", "H", "T", "A"), ("K", "H", "T", "B")
    truth = {(a, "Cup"): 3, (a, "Milk"): 1, (b, "Cup"): 3}
    share, misses = k_recovery({(a, "Cup"): 3, (a, "Milk"): 2}, truth)
    assert share == pytest.approx(1 / 3)
    assert misses == ((a, "Milk", 2, 1), (b, "Cup", 0, 3))  # a pair the model left out counts as fitted k 0
    assert k_recovery({(a, "Cup"): 3}, {(a, "Cup"): 3}) == (1.0, ())
    assert math.isnan(k_recovery({}, {})[0])
