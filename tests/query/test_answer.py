"""The costmap answer: raster convention, samples, plain-data form (SPEC 4.3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.errors import QueryError
from costmap_learning.query import Box, Component, CostmapAnswer, Orientation, Placements, Step


def _single(mean: tuple[float, float], sx: float, sy: float) -> CostmapAnswer:
    comp = Component(
        index=0,
        mean=mean,
        covariance=((sx * sx, 0.0), (0.0, sy * sy)),
        weight=1.0,
        box=Box(mean[0] - 3 * sx, mean[1] - 3 * sy, 6 * sx, 6 * sy),
        orientation=Orientation(0.5, 0.01),
    )
    return CostmapAnswer("X", ("K", "H", "T", "C"), Step.ALL, (comp,))


def test_raster_rows_run_along_y_and_columns_along_x() -> None:
    # A narrow Gaussian at (1.2537, 2.0412); its 3-sigma box is 0.03 m wide in x and 0.06 m high in y.
    answer = _single((1.2537, 2.0412), 0.005, 0.01)
    raster = answer.raster(resolution=0.01)
    assert raster.bottom_left == pytest.approx((1.2387, 2.0112))
    assert (raster.rows, raster.columns) == (6, 3)
    # By hand, the point (1.2600, 2.0650): column floor((1.2600 - 1.2387) / 0.01) = 2,
    # row floor((2.0650 - 2.0112) / 0.01) = 5.
    assert raster.cell_of(1.2600, 2.0650) == (5, 2)
    # The mean's cell: column floor(0.015 / 0.01) = 1, row floor(0.030 / 0.01) = 2 or 3 (on the edge).
    peak = np.unravel_index(int(np.argmax(raster.values)), raster.values.shape)
    assert peak in {(2, 1), (3, 1)}
    assert raster.values[5, 2] < raster.values[peak] and raster.values[5, 2] < raster.values[5, 1]
    assert raster.values.max() == 1.0 and raster.values.min() >= 0.0
    flat = raster.to_dict()["values"]
    row, col = peak
    assert flat[row * raster.columns + col] == 1.0
    # Transposing the convention would make the grid 3 rows by 6 columns.
    assert raster.values.shape == (6, 3)


def test_raster_of_an_off_centre_point() -> None:
    answer = _single((0.0, 0.0), 0.1, 0.05)
    raster = answer.raster(0.02)
    # The point (0.13, -0.07): column floor((0.13 + 0.3) / 0.02) = 21, row floor((-0.07 + 0.15) / 0.02) = 4.
    assert raster.cell_of(0.13, -0.07) == (4, 21)
    assert (raster.rows, raster.columns) == (15, 30)
    centre_x = raster.bottom_left[0] + (21 + 0.5) * 0.02
    centre_y = raster.bottom_left[1] + (4 + 0.5) * 0.02
    expected = math.exp(-0.5 * (centre_x**2 / 0.01 + centre_y**2 / 0.0025))
    # The densest cell centres are (+-0.01, 0.0): 15 rows put a centre on y = 0, 30 columns do not on x = 0.
    peak = math.exp(-0.5 * (0.01**2 / 0.01))
    assert raster.values[4, 21] == pytest.approx(expected / peak, rel=1e-9)


def test_raster_of_a_full_answer(real_placements: Placements) -> None:
    answer = real_placements.costmap("SPOON")
    raster = answer.raster()
    assert raster.values.max() == 1.0
    for c in answer.components:
        row, col = raster.cell_of(*c.mean)
        assert raster.values[row, col] > 0.0
    assert len(raster.orientations) == len(answer.components)
    with pytest.raises(QueryError, match="positive"):
        answer.raster(0.0)
    with pytest.raises(QueryError, match="positive"):
        answer.raster(math.nan)
    with pytest.raises(QueryError, match=r"up to 1\.0"):
        answer.raster(1e300)
    with pytest.raises(QueryError, match="more than 4000000; use a coarser"):
        answer.raster(1e-5)
    with pytest.raises(QueryError, match="inf cells"):
        answer.raster(2.225073858507e-311)  # subnormal: the cell count overflows


def test_samples_are_reproducible_and_validated(real_placements: Placements) -> None:
    answer = real_placements.costmap("BOWL")
    assert answer.sample(10, 1).shape == (10, 3)
    assert np.array_equal(answer.sample(10, 1), answer.sample(10, 1))
    assert not np.array_equal(answer.sample(10, 1), answer.sample(10, 2))
    with pytest.raises(QueryError, match=r"number of samples must be an integer in 0\.\.1000000, got -1"):
        answer.sample(-1, 0)
    with pytest.raises(QueryError, match="number of samples must be an integer"):
        answer.sample(10**11, 0)
    with pytest.raises(QueryError, match="seed must be None or a non-negative integer"):
        answer.sample(3, -1)
    with pytest.raises(QueryError, match="seed must be None or a non-negative integer"):
        answer.sample(3, 1.5)  # type: ignore[arg-type]
    assert answer.sample(3, None).shape == (3, 3)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    n=st.one_of(st.integers(-5, 50), st.integers(), st.floats(), st.booleans(), st.none(), st.text(max_size=3)),
    seed=st.one_of(st.none(), st.integers(), st.floats(), st.booleans(), st.text(max_size=3)),
    resolution=st.one_of(st.floats(), st.integers(-3, 3), st.none(), st.text(max_size=3)),
)
def test_arbitrary_sample_and_raster_arguments(
    real_placements: Placements, n: object, seed: object, resolution: object
) -> None:
    answer = real_placements.costmap("SPOON")
    try:
        poses = answer.sample(n, seed)  # type: ignore[arg-type]
        assert poses.shape == (n, 3)
    except QueryError:
        pass
    try:
        raster = answer.raster(resolution)  # type: ignore[arg-type]
        assert raster.values.max() == 1.0
    except QueryError:
        pass


def test_answer_is_immutable_plain_data(real_placements: Placements) -> None:
    answer = real_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06), ("Teapot", 0.0, 0.0)])
    with pytest.raises(AttributeError):
        answer.step = Step.CUT  # type: ignore[misc]
    data = json.loads(json.dumps(answer.to_dict(), allow_nan=False))
    assert data["step"] == answer.step.value
    assert [c["index"] for c in data["components"]] == list(answer.indices)
    assert data["ignored"][0]["object_type"] == "Teapot"
    assert data["relations"][0]["base_type"] == "BowlLarge"
