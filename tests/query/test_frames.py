"""The table's frame (issue 11 §2): move the demonstrations and the table together, and the answers follow."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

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


def test_inverse_undoes_a_pose() -> None:
    from costmap_learning.query.table_frame import inverse

    for pose in (MOVE, HOME, TablePose(0.3, -2.0, -3.0)):
        back = inverse(pose).then(pose)
        assert max(abs(back.x), abs(back.y), abs(math.remainder(back.yaw, 2 * math.pi))) < 1e-12
        np.testing.assert_allclose(inverse(pose).table2map_xy(pose.table2map_xy([0.2, 0.7])), [0.2, 0.7], atol=1e-12)


def test_a_followed_pose_is_read_per_query_and_a_map_model_moves_by_how_far_the_table_moved(
    models: tuple[PlacementModel, PlacementModel],
) -> None:
    here_model, _ = models
    calls: list[TablePose] = [HOME, MOVE.then(HOME)]
    read = iter(calls)
    followed = TableFramePlacements(Placements(here_model), {}, follow={TABLE: lambda: next(read)})
    local = Placements(here_model).costmap("BOWL", human="ALICE", context="BREAKFAST")
    for pose in calls:  # one tf lookup per query
        answer = followed.costmap("BOWL", human="ALICE", context="BREAKFAST")
        for a, b in zip(local.components, answer.components, strict=True):
            np.testing.assert_allclose(pose.table2map_xy(a.mean), b.mean, atol=1e-9)
    # A model of map coordinates whose table stood at HOME: followed to MOVE.then(HOME), it moves by MOVE.
    demos = _one_group()
    map_model = fit_model(demos, FitConfig(n_jobs=1))
    in_map = Placements(map_model).costmap("BOWL", human="ALICE", context="BREAKFAST")
    moved = TableFramePlacements(Placements(map_model), {TABLE: MOVE.then(HOME)}, model_frames={TABLE: HOME}).costmap(
        "BOWL", human="ALICE", context="BREAKFAST"
    )
    for a, b in zip(in_map.components, moved.components, strict=True):
        np.testing.assert_allclose(MOVE.table2map_xy(a.mean), b.mean, atol=1e-9)


def test_the_demo_is_set_in_the_table_frame_and_printed_in_the_map(
    models: tuple[PlacementModel, PlacementModel],
) -> None:
    from costmap_learning.query.table_setting import set_table

    here_model, _ = models
    there = MOVE.then(HOME)
    served = TableFramePlacements(Placements(here_model), {TABLE: there})
    local = set_table(Placements(here_model), human="ALICE", context="BREAKFAST", seed=2)
    in_map = served.set_table(human="ALICE", context="BREAKFAST", seed=2)
    assert [s.object_type for s in local.steps] == [s.object_type for s in in_map.steps] and local.steps
    for a, b in zip(local.steps, in_map.steps, strict=True):
        np.testing.assert_allclose(there.table2map_xy([a.x, a.y]), [b.x, b.y], atol=1e-9)
        assert abs(math.remainder(a.yaw + there.yaw - b.yaw, 2 * math.pi)) < 1e-9
    # The top the demo keeps objects on, where the table stands now.
    top = served.table_in_map(in_map.group)
    assert top.contains([[b.x, b.y] for b in in_map.steps]).all()


def test_a_store_read_through_table_frame_source_gives_rows_in_the_table_frame(tmp_path: Path) -> None:
    import functools
    import pickle

    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.query.table_frame import TableFrameSource, open_in_table_frame
    from costmap_learning.store import open_store

    url = str(tmp_path / "s.db")
    with open_store(url) as store:
        store.import_csv(DEFAULT_DATA)
    store = open_store(url, create=False)
    try:
        source = TableFrameSource(store, {TABLE: MOVE})
        plain = store.load()
        local = source.load()
        np.testing.assert_allclose(local.to_xy, MOVE.map2table_xy(plain.to_xy), atol=1e-12)
        np.testing.assert_array_equal(local.from_xy, plain.from_xy)
        snap = source.snapshot(minimum_sample_size=10)
        np.testing.assert_allclose(snap.demonstrations.to_xy, local.to_xy, atol=1e-12)
        assert snap.content_version == store.content_version() == source.content_version()
        assert source.revision() == store.revision() and source.url == store.url  # the rest is the store's
        assert source.groups_changed_since(0) == store.groups_changed_since(0)
    finally:
        store.close()
    # The worker's opener pickles, and opens the store in the table frame.
    opener = functools.partial(open_in_table_frame, functools.partial(open_store, url, create=False), {TABLE: MOVE})
    reopened = pickle.loads(pickle.dumps(opener))()
    try:
        np.testing.assert_allclose(reopened.load().to_xy, local.to_xy, atol=1e-12)
    finally:
        reopened.close()


def test_a_map_frame_exclusion_says_whether_yaw_matters_like_its_inner_one(
    models: tuple[PlacementModel, PlacementModel],
) -> None:
    """A raster in the map skips the per-cell yaw scoring exactly when the table-frame raster does."""
    here_model, _ = models
    served = TableFramePlacements(Placements(here_model), {TABLE: HOME})
    for requested, placed in REQUESTS:
        inner = served.in_table(requested, placed=placed, human="ALICE", context="BREAKFAST").exclusion
        outer = served.costmap(requested, placed=placed, human="ALICE", context="BREAKFAST").exclusion
        assert inner is not None and outer is not None
        assert outer.yaw_matters == getattr(inner, "yaw_matters", True)  # type: ignore[attr-defined]
    assert {
        served.costmap(r, placed=p, human="ALICE", context="BREAKFAST").exclusion.yaw_matters  # type: ignore[union-attr]
        for r, p in REQUESTS
    } == {True, False}, "the requests cover a disc (yaw does not matter) and a rectangle"
