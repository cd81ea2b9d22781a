"""The table frame's transforms and the footprint overlap tests, checked on cases worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from costmap_learning.errors import ConfigError
from costmap_learning.geometry import (
    TableFrame,
    TablePose,
    footprint_half_extents,
    footprints_overlap,
    hangs_off,
)
from costmap_learning.objects import Footprint

PLATE = Footprint.disc(0.28)
KNIFE = Footprint.rectangle(0.22, 0.02)
BOX = Footprint.rectangle(0.2, 0.1)

finite = st.floats(-5.0, 5.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def test_a_quarter_turn_by_hand() -> None:
    pose = TablePose(1.0, 2.0, math.pi / 2)
    np.testing.assert_allclose(pose.table2map_xy([[1.0, 0.0]]), [[1.0, 3.0]], atol=1e-12)
    np.testing.assert_allclose(pose.map2table_xy([[1.0, 3.0]]), [[1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(pose.table2map_yaw([0.0, math.pi]), [math.pi / 2, -math.pi / 2], atol=1e-12)
    # A spread along the table's x axis becomes a spread along the map's y axis.
    np.testing.assert_allclose(pose.table2map_covariance(np.diag([4.0, 1.0])), np.diag([1.0, 4.0]), atol=1e-12)


@given(finite, finite, angle, finite, finite, angle)
def test_map_and_table_transforms_invert_each_other(
    x: float, y: float, yaw: float, px: float, py: float, pyaw: float
) -> None:
    pose = TablePose(x, y, yaw)
    poses = np.array([[px, py, pyaw]])
    back = pose.map2table_poses(pose.table2map_poses(poses))
    np.testing.assert_allclose(back[:, :2], poses[:, :2], atol=1e-9)
    assert abs(math.remainder(float(back[0, 2]) - pyaw, 2 * math.pi)) < 1e-9
    cov = np.array([[0.02, 0.005], [0.005, 0.01]])
    np.testing.assert_allclose(pose.map2table_covariance(pose.table2map_covariance(cov)), cov, atol=1e-12)
    # Distances are kept.
    a, b = pose.table2map_xy([[px, py], [0.0, 0.0]])
    assert math.isclose(float(np.linalg.norm(a - b)), math.hypot(px, py), abs_tol=1e-9)


def test_yaws_are_wrapped_into_minus_pi_pi() -> None:
    pose = TablePose(0.0, 0.0, 3.0)
    out = pose.table2map_yaw([3.0, -math.pi, math.pi])
    assert np.all(out > -math.pi) and np.all(out <= math.pi)
    assert math.isclose(float(out[0]), 6.0 - 2 * math.pi)


def test_composition_of_poses() -> None:
    a = TablePose(1.0, 0.0, math.pi / 2)
    b = TablePose(2.0, 0.0, math.pi / 2)
    ab = a.then(b)
    np.testing.assert_allclose([ab.x, ab.y, ab.yaw], [1.0, 2.0, math.pi], atol=1e-12)
    p = np.array([[0.3, -0.2, 0.1]])
    np.testing.assert_allclose(ab.table2map_poses(p), a.table2map_poses(b.table2map_poses(p)), atol=1e-12)


def test_bad_poses_and_sizes_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="table pose yaw must be finite"):
        TablePose(0.0, 0.0, math.nan)
    with pytest.raises(ConfigError, match="table pose x must be a number"):
        TablePose("1", 0.0, 0.0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="width must be a positive number"):
        TableFrame("T", TablePose(), 1.0, 0.0)


def test_table_from_bounds_and_contains() -> None:
    table = TableFrame.from_bounds("IslandArea", -1.32, -0.515, 0.565, 3.02)
    assert math.isclose(table.pose.x, -0.9175) and math.isclose(table.length, 0.805)
    assert table.contains([[-0.6, 1.0], [-0.5, 1.0]]).tolist() == [True, False]
    turned = TableFrame("T", TablePose(0.0, 0.0, math.pi / 2), 2.0, 1.0)  # long side along the map's y
    assert turned.contains([[0.0, 0.9], [0.9, 0.0]]).tolist() == [True, False]
    np.testing.assert_allclose(np.sort(turned.corners()[:, 1]), [-1.0, -1.0, 1.0, 1.0], atol=1e-12)


def test_discs_overlap_when_closer_than_their_radii() -> None:
    poses = np.array([[0.27, 0.0, 0.0], [0.28, 0.0, 0.0], [0.29, 0.0, 1.0]])
    assert footprints_overlap(PLATE, poses, PLATE, (0.0, 0.0, 0.0)).tolist() == [True, False, False]


def test_disc_against_a_turned_rectangle() -> None:
    # A knife lying along y at x = 0.15: its near edge is at x = 0.14, exactly the plate's rim (touching).
    knife_along_y = (0.15, 0.0, math.pi / 2)
    plates = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [-0.01, 0.0, 0.0], [0.0, 0.3, 0.0]])
    assert footprints_overlap(PLATE, plates, KNIFE, knife_along_y).tolist() == [False, True, False, False]
    # The same knife along x is 22 cm long: from x = 0.04 to 0.26, inside the plate.
    assert footprints_overlap(PLATE, plates[:1], KNIFE, (0.15, 0.0, 0.0)).tolist() == [True]
    # Symmetric: the rectangle as the candidate.
    knives = np.array([[0.149, 0.0, math.pi / 2], [0.15, 0.0, math.pi / 2]])
    assert footprints_overlap(KNIFE, knives, PLATE, (0.0, 0.0, 0.0)).tolist() == [True, False]


def test_rectangles_use_separating_axes() -> None:
    # Two 0.2 x 0.1 boxes side by side along x touch at 0.2; turned by 90 degrees the other one's half
    # length along x is 0.05, so they touch at 0.15.
    poses = np.array([[0.19, 0.0, 0.0], [0.2, 0.0, 0.0], [0.14, 0.0, math.pi / 2], [0.15, 0.0, math.pi / 2]])
    assert footprints_overlap(BOX, poses, BOX, (0.0, 0.0, 0.0)).tolist() == [True, False, True, False]
    # Diagonal: a box turned 45 degrees whose corner points at the other's corner region; the axis-aligned
    # boxes would overlap, the turned ones do not.
    d = 0.15
    turned = np.array([[d, d, math.pi / 4]])
    assert footprints_overlap(BOX, turned, BOX, (0.0, 0.0, 0.0)).tolist() == [False]
    aabb_a = footprint_half_extents(BOX, [math.pi / 4])[0]
    assert aabb_a[0] + 0.1 > d and aabb_a[1] + 0.05 > d  # their bounding boxes do overlap


def test_points_and_missing_footprints() -> None:
    assert footprints_overlap(None, np.array([[0.1, 0.0, 0.0]]), PLATE, (0.0, 0.0, 0.0)).tolist() == [True]
    assert footprints_overlap(None, np.array([[0.0, 0.0, 0.0]]), None, (0.0, 0.0, 0.0)).tolist() == [False]
    assert footprints_overlap(
        None, np.array([[0.05, 0.0, 0.0], [0.0, 0.05, 0.0]]), KNIFE, (0.0, 0.0, 0.0)
    ).tolist() == [
        True,
        False,
    ]


def test_hanging_off_the_table() -> None:
    table = TableFrame("T", TablePose(1.0, 1.0, math.pi / 2), 2.0, 1.0)  # map x in [0.5, 1.5], y in [0, 2]
    plates = np.array([[1.0, 1.0, 0.0], [1.36, 1.0, 0.0], [1.37, 1.0, 0.0], [1.0, 1.86, 0.0]])
    assert hangs_off(PLATE, plates, table).tolist() == [False, False, True, False]
    # A knife along the map's x at x = 1.38 reaches 1.49: on; turned along y it reaches only 1.39.
    knives = np.array([[1.38, 1.0, 0.0], [1.4, 1.0, 0.0], [1.48, 1.0, math.pi / 2]])
    assert hangs_off(KNIFE, knives, table).tolist() == [False, True, False]
