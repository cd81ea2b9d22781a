"""Which table ``~table_frame`` follows and how its pose turns the answers (no roscore: tf is a callable here)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")

from costmap_learning.adapters.ros.parameters import NodeParams
from costmap_learning.adapters.ros.table_frame import (
    TableFollower,
    bounding_rect,
    follower,
    placements_rectangle,
)
from costmap_learning.config import Config, FitConfig, TableConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.errors import ConfigError
from costmap_learning.geometry import TableFrame, TablePose
from costmap_learning.model.fitting import fit_model
from costmap_learning.query import Placements

TABLE = "rectangular_table"
NAMES = {"human": "ALICE", "context": "BREAKFAST"}


@pytest.fixture(scope="module")
def map_placements() -> Placements:
    """One bundled group fitted in the map frame (no configured table)."""
    demos, _ = load_demonstrations(None)
    demos = demos.select((demos.human == "ALICE") & (demos.context == "BREAKFAST"))
    return Placements(fit_model(demos, FitConfig(n_jobs=1, method="regularised")))


def test_a_table_frame_with_two_tables_and_none_configured_is_refused(map_placements: Placements) -> None:
    model = map_placements.model
    key = next(iter(model.groups))
    other = (key[0], key[1], "round_table", key[3])
    two = Placements(dataclasses.replace(model, groups={key: model.groups[key], other: model.groups[key]}))
    params = NodeParams(table_frame="island_table")
    with pytest.raises(ConfigError, match=r"~table_frame 'island_table' names one table, but the model has tables"):
        follower(params, Config(), two)
    # Without ~table_frame nothing is followed, and without configured tables nothing is turned.
    idle = follower(NodeParams(), Config(), two)
    assert not idle.active


def test_a_followed_map_frame_table_moves_the_answers_by_how_far_it_moved(map_placements: Placements) -> None:
    rectangle = placements_rectangle(map_placements, TABLE)
    assert rectangle.pose.yaw == 0.0
    assert rectangle.contains([c.mean for c in map_placements.costmap("BOWL", **NAMES).components]).all()
    moved = TablePose(1.0, -2.0, 0.8)
    poses = iter([rectangle.pose, moved])  # tf first says the table is where it was demonstrated, then moved
    served = TableFollower(Config(), lambda: next(poses), TABLE).wrap(map_placements)
    before = map_placements.costmap("BOWL", **NAMES)
    same = served.costmap("BOWL", **NAMES)
    after = served.costmap("BOWL", **NAMES)
    for a, b, c in zip(before.components, same.components, after.components, strict=True):
        np.testing.assert_allclose(a.mean, b.mean, atol=1e-9)
        np.testing.assert_allclose(moved.table2map_xy(rectangle.pose.map2table_xy(a.mean)), c.mean, atol=1e-9)


def test_a_configured_table_is_answered_at_its_pose_and_its_grid_covers_it(map_placements: Placements) -> None:
    pose = TablePose(0.5, 0.5, 1.0)
    config = Config(tables=(TableConfig(TABLE, pose.x, pose.y, 0.8, 2.4, yaw=pose.yaw),))
    tables = TableFollower(config)
    assert tables.active
    served = tables.wrap(Placements(map_placements.model, tables=config.table_frames()))
    key = served.resolve_group(**NAMES)
    top = served.table_in_map(key)
    np.testing.assert_allclose([top.pose.x, top.pose.y, top.pose.yaw], [0.5, 0.5, 1.0], atol=1e-12)
    rect = bounding_rect(top)
    corners = TableFrame(TABLE, pose, 0.8, 2.4).corners()
    assert rect.x_min == pytest.approx(corners[:, 0].min()) and rect.y_max == pytest.approx(corners[:, 1].max())
