"""Service handlers and message translation without a master (issue 8: sections 1, 3, 6, 7).

CRAM-safe boxes, strict and lenient names, warnings for ignored placed objects, the grid cap and the
concurrency bound, and the cost semantics of the published grid.
"""

from __future__ import annotations

import logging
import math
import re
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")

from costmap_learning.adapters.ros import services as services_module  # noqa: E402
from costmap_learning.adapters.ros.publishing import cost_grid  # noqa: E402
from costmap_learning.adapters.ros.services import (  # noqa: E402
    PlacementServices,
    costmap_response,
    grid_cells,
    guarded,
    wire_box,
)
from costmap_learning.config import TableRect  # noqa: E402
from costmap_learning.errors import QueryError, UnknownNameError  # noqa: E402
from costmap_learning.model.cache import load_or_fit  # noqa: E402
from costmap_learning.query import CostmapAnswer, Placements, Step  # noqa: E402
from costmap_learning.srv import GetCostmapGridRequest, GetCostmapRequest  # noqa: E402

REAL_DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "vr_table_setting_thomas.csv"


@pytest.fixture(scope="module")
def bundled() -> Placements:
    model, _ = load_or_fit(None, use_cache=False)
    return Placements(model)


@pytest.fixture(scope="module")
def real_model() -> Any:
    if not REAL_DATA.is_file():
        pytest.skip(f"the real demonstrations are not at {REAL_DATA}")
    model, _ = load_or_fit(REAL_DATA, use_cache=False)
    return model


def _answers(placements: Placements, **group: str) -> list[CostmapAnswer]:
    spoon, bowl = placements.costmap("SPOON", **group), placements.costmap("BOWL", **group)
    return [
        spoon,
        bowl,
        placements.costmap("CUP", **group),
        placements.costmap("SPOON", placed=[("BOWL", *bowl.components[0].mean)], **group),
        placements.costmap("SPOON", placed=[("SPOON", *spoon.components[0].mean)], **group),
        placements.costmap("SPOON", location=placements.symbolic_location("SPOON", storage=True, **group), **group),
    ]


def _ellipse(mean: tuple[float, float], covariance: Any, n: int = 200) -> np.ndarray:
    """``n`` points on the 3-sigma ellipse of a 2-D Gaussian."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    chol = np.linalg.cholesky(np.array(covariance))
    return np.array(mean) + 3.0 * (chol @ np.vstack([np.cos(t), np.sin(t)])).T


def test_wire_boxes_hold_the_3_sigma_ellipse_under_both_readings(bundled: Placements, real_model: Any) -> None:
    answers = _answers(bundled, human="ALICE", context="BREAKFAST") + _answers(Placements(real_model))
    checked = 0
    for answer in answers:
        response = costmap_response(answer)
        for i, c in enumerate(answer.components):
            corner, width, height = response.bottem_lefts[i], response.widths[i], response.heights[i]
            points = _ellipse(c.mean, c.covariance)
            eps = 1e-9
            for x_extent, y_extent in ((width, height), (height, width)):  # ours, and CRAM's reading
                assert np.all(points[:, 0] >= corner.x - eps) and np.all(points[:, 0] <= corner.x + x_extent + eps)
                assert np.all(points[:, 1] >= corner.y - eps) and np.all(points[:, 1] <= corner.y + y_extent + eps)
            # A square centred on the mean, no larger than it must be: side 6 sqrt(lambda_max).
            assert width == height
            assert math.isclose(corner.x + width / 2, c.mean[0]) and math.isclose(corner.y + height / 2, c.mean[1])
            assert math.isclose(width, 6.0 * math.sqrt(np.linalg.eigvalsh(np.array(c.covariance)).max()))
            assert (corner.x, corner.y, width) == wire_box(c)
            checked += 1
    assert checked > 20


def test_the_api_keeps_its_axis_aligned_rectangle(bundled: Placements) -> None:
    answer = bundled.costmap("SPOON", human="ALICE", context="BREAKFAST")
    rectangles = [c.box for c in answer.components]
    assert any(not math.isclose(b.width, b.height) for b in rectangles)
    for c in answer.components:
        assert math.isclose(c.box.width, 6.0 * math.sqrt(c.covariance[0][0]))
        assert math.isclose(c.box.height, 6.0 * math.sqrt(c.covariance[1][1]))


def test_angles_carry_mean_and_variance(bundled: Placements) -> None:
    answer = bundled.costmap("SPOON", human="ALICE", context="BREAKFAST")
    expected = [v for c in answer.components for v in (c.orientation.mean, c.orientation.variance)]
    assert list(costmap_response(answer).angles) == expected


def test_unknown_names_are_refused_unless_lenient(real_model: Any) -> None:
    strict = guarded("get_costmap", PlacementServices(Placements(real_model)).get_costmap)
    with pytest.raises(rospy.ServiceException, match=r"(?i)unknown .*'ALICE'.*THOMAS"):
        strict(GetCostmapRequest(object_type="SPOON", name="ALICE"))
    with pytest.raises(UnknownNameError):
        PlacementServices(Placements(real_model)).get_costmap(GetCostmapRequest(object_type="SPOON", context="TEA"))
    assert strict(GetCostmapRequest(object_type="SPOON")).weights  # empty keeps the one-member default
    lenient = PlacementServices(Placements(real_model, lenient_names=True))
    thomas = PlacementServices(Placements(real_model)).get_costmap(GetCostmapRequest(object_type="SPOON"))
    assert lenient.get_costmap(GetCostmapRequest(object_type="SPOON", name="ALICE")).means == thomas.means


def test_an_ignored_placed_type_is_logged_clipped_once(bundled: Placements, caplog: pytest.LogCaptureFixture) -> None:
    services = PlacementServices(bundled)
    long_name = "BOWLL" + "x" * 100_000
    request = GetCostmapRequest(
        object_type="SPOON",
        name="ALICE",
        context="BREAKFAST",
        placed_object_types=["BOWLL", long_name],
        placed_x_object_positions=[-0.7, -0.7],
        placed_y_object_positions=[1.2, 1.3],
    )
    with caplog.at_level(logging.WARNING, logger="costmap_learning.adapters.ros.services"):
        services.get_costmap(request)
        services.get_costmap(request)
    messages = [r.getMessage() for r in caplog.records if r.name == "costmap_learning.adapters.ros.services"]
    assert len(messages) == 2, messages
    assert "ignored the placed object 'BOWLL' at (-0.700, 1.200)" in messages[0]
    assert "(100005 characters)" in messages[1] and len(messages[1]) < 400


def test_grid_cells_match_the_raster(bundled: Placements) -> None:
    for answer in _answers(bundled, human="BOB", context="BRUNCH"):
        for resolution in (0.01, 0.037, 0.2):
            raster = answer.raster(resolution)
            assert grid_cells(answer, resolution) == raster.rows * raster.columns


def test_grid_replies_are_capped(bundled: Placements) -> None:
    services = PlacementServices(bundled, max_grid_cells=10_000)
    request = GetCostmapGridRequest(object_type="SPOON", name="ALICE", context="BREAKFAST", resolution=0.001)
    with pytest.raises(QueryError, match=r"more than the node's ~max_grid_cells \(10000\); ask for .* m or coarser"):
        services.get_costmap_grid(request)
    suggested = float(re.search(r"ask for (\S+) m", _message(services, request)).group(1))  # type: ignore[union-attr]
    request.resolution = suggested
    response = services.get_costmap_grid(request)
    assert 0 < response.rows * response.columns <= 10_000


def _message(services: PlacementServices, request: Any) -> str:
    try:
        services.get_costmap_grid(request)
    except QueryError as err:
        return str(err)
    raise AssertionError("expected a refusal")


def test_at_most_two_grids_are_computed_at_once(bundled: Placements, monkeypatch: pytest.MonkeyPatch) -> None:
    release = threading.Event()
    running: list[int] = []
    real_grid_response = services_module.grid_response

    def slow(answer: CostmapAnswer, resolution: float) -> Any:
        running.append(1)
        release.wait(30)
        return real_grid_response(answer, resolution)

    monkeypatch.setattr(services_module, "grid_response", slow)
    services = PlacementServices(bundled, grid_wait=0.05)
    request = GetCostmapGridRequest(object_type="SPOON", name="ALICE", context="BREAKFAST", resolution=0.02)
    results: list[Any] = []
    threads = [threading.Thread(target=lambda: results.append(services.get_costmap_grid(request))) for _ in range(2)]
    for thread in threads:
        thread.start()
    while len(running) < 2:
        threading.Event().wait(0.01)
    with pytest.raises(QueryError, match="get_costmap_grid is busy: 2 grids are being computed; try again"):
        services.get_costmap_grid(request)
    release.set()
    for thread in threads:
        thread.join(30)
    assert len(results) == 2
    assert services.get_costmap_grid(request).rows > 0  # the slots are free again


# -- the published grid ---------------------------------------------------------------------------------------


def test_cost_grid_has_ros_cost_semantics_over_the_table(bundled: Placements) -> None:
    table = TableRect()
    answer = bundled.costmap("SPOON", human="ALICE", context="BREAKFAST")
    grid = cost_grid(answer, table, 0.01)
    costs = grid.costs
    x0, y0 = grid.bottom_left
    rows, columns = costs.shape
    # The grid covers the table.
    assert x0 <= table.x_min and y0 <= table.y_min
    assert x0 + columns * 0.01 >= table.x_max - 1e-9 and y0 + rows * 0.01 >= table.y_max - 1e-9
    assert costs.min() == 0 and costs.max() == 100 and set(np.unique(costs)) <= set(range(-1, 101))
    xs = x0 + (np.arange(columns) + 0.5) * 0.01
    ys = y0 + (np.arange(rows) + 0.5) * 0.01
    on_table = ((ys >= table.y_min) & (ys <= table.y_max))[:, None] & ((xs >= table.x_min) & (xs <= table.x_max))[None]
    assert np.all(costs[~on_table] == -1) and np.all(costs[on_table] >= 0)
    # Cost = 100 - round(100 v), v the mixture density at the cell centre over its maximum on the table, and
    # 100 where no component's 3-sigma box holds the centre.
    density = np.zeros((rows, columns))
    in_box = np.zeros((rows, columns), dtype=bool)
    gx, gy = np.meshgrid(xs, ys)
    for c in answer.components:
        d = np.stack([gx - c.mean[0], gy - c.mean[1]], axis=-1)
        inv = np.linalg.inv(np.array(c.covariance))
        q = np.einsum("...i,ij,...j->...", d, inv, d)
        density += c.weight * np.exp(-0.5 * q) / (2 * math.pi * math.sqrt(np.linalg.det(np.array(c.covariance))))
        in_box |= (gx >= c.box.x) & (gx <= c.box.x + c.box.width) & (gy >= c.box.y) & (gy <= c.box.y + c.box.height)
    supported = in_box & on_table
    expected = np.where(supported, 100 - np.rint(100 * density / density[supported].max()), 100)
    assert np.array_equal(costs[on_table], expected[on_table])
    assert np.count_nonzero(costs == 0) >= 1 and np.count_nonzero(costs == 100) > costs.size / 2


def test_cost_grid_of_a_storage_answer_covers_its_boxes(bundled: Placements) -> None:
    storage = bundled.symbolic_location("SPOON", storage=True, human="ALICE", context="BREAKFAST")
    answer = bundled.costmap("SPOON", human="ALICE", context="BREAKFAST", location=storage)
    assert answer.step is Step.STORAGE
    grid = cost_grid(answer, TableRect(), 0.01)
    box = answer.components[0].box
    assert math.isclose(grid.bottom_left[0], box.x) and math.isclose(grid.bottom_left[1], box.y)
    assert grid.costs.min() == 0 and grid.costs.max() == 100 and -1 not in grid.costs
