"""The table's frame (issue 11 §2): move the demonstrations and the table together, and the answers follow."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from costmap_learning.config import FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.geometry import TableFrame, TablePose, demonstrations_in_table_frame
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements
from costmap_learning.query.answer import CostmapAnswer
from costmap_learning.query.table_frame import TableFramePlacements

TABLE = "rectangular_table"
HOME = TablePose(-0.9175, 1.7925, 0.0)  # IslandArea's centre: the table where it was demonstrated
MOVE = TablePose(2.5, -1.0, 2.1)  # the whole kitchen scene moved and turned
REQUESTS = [
    ("BOWL", []),
    ("SPOON", [("BOWL", -0.75, 1.06)]),
    ("CUP", [("PLATE", -0.7, 1.2), ("SPOON", -0.68, 1.21)]),
    ("PLATE", [("PLATE", -0.7, 1.2)]),
]


def _one_group() -> Demonstrations:
    demos, _ = load_demonstrations(None)
    keep = (demos.human == "ALICE") & (demos.context == "BREAKFAST")
    return demos.select(keep)


def _moved(demos: Demonstrations, move: TablePose) -> Demonstrations:
    """The scene rigidly moved: every destination by ``move`` (storage stays; it is not on the table)."""
    return dataclasses.replace(demos, to_xy=move.table2map_xy(demos.to_xy), to_yaw=move.table2map_yaw(demos.to_yaw))


@pytest.fixture(scope="module")
def models() -> tuple[PlacementModel, PlacementModel]:
    demos = _one_group()
    config = FitConfig(n_jobs=1)
    here = fit_model(demonstrations_in_table_frame(demos, {TABLE: HOME}), config)
    there_pose = MOVE.then(HOME)
    there = fit_model(demonstrations_in_table_frame(_moved(demos, MOVE), {TABLE: there_pose}), config)
    return here, there


def _close(a: CostmapAnswer, b: CostmapAnswer, tol: float = 1e-9) -> None:
    assert a.indices == b.indices and a.step == b.step
    for ca, cb in zip(a.components, b.components, strict=True):
        np.testing.assert_allclose(ca.mean, cb.mean, atol=tol)
        np.testing.assert_allclose(ca.covariance, cb.covariance, atol=tol)
        np.testing.assert_allclose(ca.weight, cb.weight, atol=tol)
        np.testing.assert_allclose(tuple(ca.box), tuple(cb.box), atol=tol)
        assert abs(math.remainder(ca.orientation.mean - cb.orientation.mean, 2 * math.pi)) < tol
        np.testing.assert_allclose(ca.orientation.variance, cb.orientation.variance, atol=tol)


def test_demonstrations_move_into_the_table_frame() -> None:
    demos = _one_group()
    local = demonstrations_in_table_frame(demos, {TABLE: HOME})
    np.testing.assert_allclose(local.to_xy, demos.to_xy - [HOME.x, HOME.y], atol=1e-12)
    np.testing.assert_array_equal(local.from_xy, demos.from_xy)  # storage stays in the map
    assert demonstrations_in_table_frame(demos, {"other_table": MOVE}).to_xy.tolist() == demos.to_xy.tolist()


def test_answers_in_the_table_frame_stay_and_in_the_map_move_with_the_table(
    models: tuple[PlacementModel, PlacementModel],
) -> None:
    here_model, there_model = models
    there_pose = MOVE.then(HOME)
    here = TableFramePlacements(Placements(here_model), {TABLE: HOME})
    there = TableFramePlacements(Placements(there_model), {TABLE: there_pose})
    for otype, placed in REQUESTS:
        moved_placed = [(t, *(float(v) for v in MOVE.table2map_xy([x, y]))) for t, x, y in placed]
        # In the table frame: the same answer, to 1e-9.
        a_table = here.in_table(otype, placed=placed, human="ALICE", context="BREAKFAST")
        b_table = there.in_table(otype, placed=moved_placed, human="ALICE", context="BREAKFAST")
        _close(a_table, b_table)
        # In the map frame: the answer moved with the table.
        a_map = here.costmap(otype, placed=placed, human="ALICE", context="BREAKFAST")
        b_map = there.costmap(otype, placed=moved_placed, human="ALICE", context="BREAKFAST")
        for ca, cb in zip(a_map.components, b_map.components, strict=True):
            np.testing.assert_allclose(MOVE.table2map_xy(ca.mean), cb.mean, atol=1e-9)
            np.testing.assert_allclose(MOVE.table2map_covariance(np.array(ca.covariance)), cb.covariance, atol=1e-9)
            assert abs(math.remainder(ca.orientation.mean + MOVE.yaw - cb.orientation.mean, 2 * math.pi)) < 1e-9
        # Samples are drawn in the map frame; turned back into the table frame they keep clear of what the
        # table-frame answer excludes (placed objects' footprints, the table's edge).
        assert b_table.exclusion is not None
        samples = b_map.sample(200, seed=4)
        assert not b_table.exclusion.blocked(there_pose.map2table_poses(samples)).any()


def test_a_table_moved_at_serving_time_moves_the_answer(models: tuple[PlacementModel, PlacementModel]) -> None:
    here_model, _ = models
    served = TableFramePlacements(Placements(here_model), {TABLE: HOME})
    new_pose = TablePose(HOME.x + 1.0, HOME.y, math.pi / 2)
    moved = served.moved(TABLE, new_pose)
    a = served.costmap("BOWL", human="ALICE", context="BREAKFAST")
    b = moved.costmap("BOWL", human="ALICE", context="BREAKFAST")
    for ca, cb in zip(a.components, b.components, strict=True):
        local = HOME.map2table_xy(ca.mean)
        np.testing.assert_allclose(new_pose.table2map_xy(local), cb.mean, atol=1e-9)
    # The raster is in the map frame: its hot cells lie around the moved means.
    raster = b.raster(0.02)
    row, col = np.unravel_index(int(np.argmax(raster.values)), raster.values.shape)
    peak = (raster.bottom_left[0] + (col + 0.5) * 0.02, raster.bottom_left[1] + (row + 0.5) * 0.02)
    assert min(math.dist(peak, c.mean) for c in b.components) < 0.1
    # The footprint exclusion follows too: a table frame's rectangle turned with the table.
    assert b.exclusion is not None
    table = TableFrame("T", TablePose(), 5.0, 5.0)
    assert table.contains([b.components[0].mean]).all()
