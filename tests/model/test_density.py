"""Densities of a costmap (model/density.py) on small cases computed by hand, and the new CostmapParams fields."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from costmap_learning.config import FitConfig
from costmap_learning.errors import ModelFileError, QueryError
from costmap_learning.model.density import (
    component_log_densities,
    mahalanobis_distances,
    most_probable_component,
    position_log_density,
    wrapped_normal_log_pdf,
    yaw_log_density,
)
from costmap_learning.model.persistence import load_model, model_from_dict, model_to_dict, save_model
from costmap_learning.model.records import CostmapParams, Group, Item, PlacementModel


def _params(**extra: object) -> CostmapParams:
    return CostmapParams(
        means=np.array([[0.0, 0.0], [1.0, 0.0]]),
        covariances=np.array([[[0.01, 0.0], [0.0, 0.04]], [[0.02, 0.01], [0.01, 0.02]]]),
        weights=np.array([0.25, 0.75]),
        orientation_means=np.array([0.0, 3.0]),
        orientation_variances=np.array([0.1, 0.2]),
        points=np.zeros((2, 2)),
        yaws=np.zeros(2),
        labels=np.array([0, 1]),
        silhouette={},
        **extra,  # type: ignore[arg-type]
    )


XY = np.array([[0.0, 0.0], [0.1, 0.2], [1.0, 0.1], [3.0, 3.0]])


def test_component_and_position_density_are_the_formula() -> None:
    params = _params(background_weight=0.1, background_area=2.0)
    n0 = multivariate_normal([0.0, 0.0], [[0.01, 0.0], [0.0, 0.04]]).pdf(XY)
    n1 = multivariate_normal([1.0, 0.0], [[0.02, 0.01], [0.01, 0.02]]).pdf(XY)
    np.testing.assert_allclose(component_log_densities(params, XY), np.log(np.c_[0.25 * n0, 0.75 * n1]), rtol=1e-12)
    expected = np.log(0.9 * (0.25 * n0 + 0.75 * n1) + 0.1 / 2.0)
    np.testing.assert_allclose(position_log_density(params, XY), expected, rtol=1e-12)
    # Far from every component the density is the background's, log(b / A).
    assert position_log_density(params, [[30.0, 30.0]])[0] == pytest.approx(math.log(0.05))


def test_without_background_the_density_is_the_mixture() -> None:
    params = _params()
    n0 = multivariate_normal([0.0, 0.0], [[0.01, 0.0], [0.0, 0.04]]).pdf(XY)
    n1 = multivariate_normal([1.0, 0.0], [[0.02, 0.01], [0.01, 0.02]]).pdf(XY)
    np.testing.assert_allclose(position_log_density(params, XY), np.log(0.25 * n0 + 0.75 * n1), rtol=1e-12)
    assert np.isfinite(position_log_density(params, [[30.0, 30.0]])).all()  # no underflow to -inf at 1 e3 sigma


def test_mahalanobis_and_most_probable_component() -> None:
    params = _params()
    d = mahalanobis_distances(params, [[0.3, 0.0], [0.0, 0.4], [1.0, 0.0]])
    assert d[0, 0] == pytest.approx(3.0) and d[1, 0] == pytest.approx(2.0) and d[2, 1] == 0.0
    # Component 1 at (1, 0) with the off-diagonal: x^T S^-1 x for x = (0.1, 0.1), S^-1 = [[2, -1], [-1, 2]] / 0.03.
    assert mahalanobis_distances(params, [[1.1, 0.1]])[0, 1] == pytest.approx(math.sqrt(0.02 / 0.03))
    assert most_probable_component(params, XY[:3]).tolist() == [0, 0, 1]
    with pytest.raises(QueryError, match=r"shape \(n, 2\)"):
        position_log_density(params, [[1.0, 2.0, 3.0]])


def test_wrapped_normal_log_pdf_wraps_and_integrates_to_one() -> None:
    grid = np.linspace(-math.pi, math.pi, 20001)
    for variance in (1e-3, 0.3, 4.0, 30.0):
        density = np.exp(wrapped_normal_log_pdf(grid, 3.0, variance))
        assert np.trapezoid(density, grid) == pytest.approx(1.0, abs=1e-6)
    # -3.1 and 3.1 are 0.083 rad apart: the same density as 0 and 0.083.
    assert wrapped_normal_log_pdf(-3.1, 3.1, 0.01) == pytest.approx(
        wrapped_normal_log_pdf(0.0, 2 * math.pi - 6.2, 0.01)
    )
    assert wrapped_normal_log_pdf(0.3, 0.0, math.inf) == pytest.approx(-math.log(2 * math.pi))
    # Far in the tail of a narrow model it stays finite (log space, no underflow to -inf).
    assert np.isfinite(wrapped_normal_log_pdf(math.pi, 0.0, 1e-4))


def test_yaw_density_with_background_and_symmetry() -> None:
    yaws = np.array([0.1, -3.1, 1.0])
    components = np.array([0, 1, 0])
    plain = yaw_log_density(_params(), components, yaws)
    d = np.array([0.1, (-3.1 - 3.0) + 2 * math.pi, 1.0])
    var = np.array([0.1, 0.2, 0.1])
    np.testing.assert_allclose(plain, -0.5 * np.log(2 * math.pi * var) - d**2 / (2 * var), rtol=1e-9)
    with_background = yaw_log_density(_params(yaw_background_weight=0.2), components, yaws)
    np.testing.assert_allclose(with_background, np.log(0.8 * np.exp(plain) + 0.2 / (2 * math.pi)), rtol=1e-12)
    symmetric = yaw_log_density(_params(yaw_symmetric=True), components, yaws)
    np.testing.assert_array_equal(symmetric, np.full(3, -math.log(2 * math.pi)))
    with pytest.raises(QueryError, match="component indices"):
        yaw_log_density(_params(), np.array([2]), np.array([0.0]))


def _model(destination: CostmapParams) -> PlacementModel:
    item = Item("BowlLarge", destination, destination, "Drawer", "IslandArea")
    group = Group(("K", "H", "T", "C"), {"BowlLarge": item}, {}, {})
    return PlacementModel({group.key: group}, FitConfig(method="thesis"), "", "")


def test_new_fields_are_saved_and_old_files_load_with_defaults(tmp_path: Path) -> None:
    fields = {"background_weight": 0.05, "background_area": 1.9, "yaw_background_weight": 0.1, "yaw_symmetric": True}
    model = _model(_params(**fields))
    loaded = load_model(save_model(model, tmp_path / "m.json", key=None), key=None)
    assert loaded.same_as(model) and loaded.fit_config.method == "thesis"
    destination = loaded.groups[("K", "H", "T", "C")].items["BowlLarge"].destination
    assert {name: getattr(destination, name) for name in fields} == fields

    payload = model_to_dict(model)
    item = payload["groups"][0]["items"][0]
    for name in fields:
        del item["destination"][name]
    del payload["fit_config"]["method"]
    old = model_from_dict(json.loads(json.dumps(payload)))
    # A file from before these fields was fitted by the seed procedure, without background.
    assert old.fit_config.method == "thesis"
    destination = old.groups[("K", "H", "T", "C")].items["BowlLarge"].destination
    assert (destination.background_weight, destination.yaw_symmetric) == (0.0, False)

    item["destination"]["background_weight"] = 1.5
    with pytest.raises(ModelFileError, match="background weights must be below 1"):
        model_from_dict(payload)
    item["destination"]["background_weight"] = "x"
    with pytest.raises(ModelFileError, match=r"destination\.background_weight: expected a finite"):
        model_from_dict(payload)


@pytest.mark.parametrize("variance", [1e-4, 0.04, 0.9, 3.0, 41.0, 400.0])
def test_wrapped_normal_log_pdf_is_the_many_wrap_sum(variance: float) -> None:
    # Few wraps are summed, as many as the largest variance needs: the result is the sum over 121 wraps,
    # in log space, to about double precision, for scalar and per-element variances alike.
    rng = np.random.default_rng(4)
    angles, means = rng.uniform(-10.0, 10.0, 500), rng.uniform(-4.0, 4.0, 500)
    d = np.remainder(angles - means + math.pi, 2.0 * math.pi) - math.pi
    z = -((d[:, None] + 2.0 * math.pi * np.arange(-60, 61)[None, :]) ** 2) / (2.0 * variance)
    peak = z.max(axis=1)
    reference = peak + np.log(np.exp(z - peak[:, None]).sum(axis=1)) - 0.5 * math.log(2.0 * math.pi * variance)
    np.testing.assert_allclose(wrapped_normal_log_pdf(angles, means, variance), reference, rtol=1e-12, atol=1e-12)
    mixed = np.where(np.arange(500) % 2 == 0, variance, np.inf)
    got = wrapped_normal_log_pdf(angles, means, mixed)
    np.testing.assert_allclose(got[::2], reference[::2], rtol=1e-12, atol=1e-12)
    assert np.all(got[1::2] == -math.log(2.0 * math.pi))
    # pi and -pi are the same angle
    assert wrapped_normal_log_pdf(math.pi, 0.0, variance) == wrapped_normal_log_pdf(-math.pi, 0.0, variance)
