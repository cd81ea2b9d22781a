"""The table frame's transforms and the footprint overlap tests, checked on cases worked out by hand."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from costmap_learning import geometry
from costmap_learning.errors import ConfigError
from costmap_learning.geometry import (
    TOUCH_TOLERANCE,
    FootprintSet,
    TableFrame,
    TablePose,
    footprint_half_extents,
    footprints_overlap,
    hangs_off,
    overlap_matrix,
    overlaps_any,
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


# --- The vectorised tests against a simple per-pose reference -------------------------------------------------
#
# The reference works pose by pose and pair by pair in plain floats, by other means than the package: a
# rectangle is its four corners, projected on each edge normal of both (separating axes from corners), a disc
# against a rectangle is the clamped nearest point, and a table is its corners' extent.

TOL = TOUCH_TOLERANCE


def _corners(fp: Footprint, x: float, y: float, yaw: float) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = fp.length / 2, fp.width / 2
    return [(x + c * u - s * v, y + s * u + c * v) for u, v in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]


def _normals(yaw: float) -> list[tuple[float, float]]:
    return [(math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))]


def _rect_point_gap(fp: Footprint, pose: tuple[float, float, float], px: float, py: float) -> tuple[bool, bool, float]:
    """(strictly inside, inside by more than TOL on both axes, distance) of a point to a turned rectangle."""
    x, y, yaw = pose
    u = (px - x) * math.cos(yaw) + (py - y) * math.sin(yaw)
    v = -(px - x) * math.sin(yaw) + (py - y) * math.cos(yaw)
    hl, hw = fp.length / 2, fp.width / 2
    nearest_u, nearest_v = min(max(u, -hl), hl), min(max(v, -hw), hw)
    inside = abs(u) < hl and abs(v) < hw
    deep = abs(u) < hl - TOL and abs(v) < hw - TOL
    return inside, deep, math.hypot(u - nearest_u, v - nearest_v)


def reference_overlap(
    a: Footprint | None, pa: tuple[float, float, float], b: Footprint | None, pb: tuple[float, float, float]
) -> bool:
    """Whether footprint ``a`` at ``pa`` overlaps ``b`` at ``pb`` by more than the tolerance."""
    a_round = a is None or a.shape == "disc"
    b_round = b is None or b.shape == "disc"
    ra = 0.0 if a is None else a.length / 2
    rb = 0.0 if b is None else b.length / 2
    if a_round and b_round:
        return math.hypot(pa[0] - pb[0], pa[1] - pb[1]) < ra + rb - TOL
    if a_round or b_round:
        rect, rect_pose, r, centre = (b, pb, ra, pa) if a_round else (a, pa, rb, pb)
        assert rect is not None
        inside, deep, gap = _rect_point_gap(rect, rect_pose, centre[0], centre[1])
        return deep if r == 0.0 else inside or gap < r - TOL
    assert a is not None and b is not None
    ca, cb = _corners(a, *pa), _corners(b, *pb)
    for nx, ny in _normals(pa[2]) + _normals(pb[2]):
        proj_a = [nx * cx + ny * cy for cx, cy in ca]
        proj_b = [nx * cx + ny * cy for cx, cy in cb]
        if min(max(proj_a), max(proj_b)) - max(min(proj_a), min(proj_b)) <= TOL:
            return False
    return True


def reference_hangs_off(fp: Footprint | None, pose: tuple[float, float, float], table: TableFrame) -> bool:
    tx, ty, tyaw = table.pose.x, table.pose.y, table.pose.yaw

    def local(px: float, py: float) -> tuple[float, float]:
        return (
            (px - tx) * math.cos(tyaw) + (py - ty) * math.sin(tyaw),
            -(px - tx) * math.sin(tyaw) + (py - ty) * math.cos(tyaw),
        )

    if fp is None or fp.shape == "disc":
        r = 0.0 if fp is None else fp.length / 2
        u, v = local(pose[0], pose[1])
        return abs(u) + r > table.length / 2 + TOL or abs(v) + r > table.width / 2 + TOL
    return any(
        abs(u) > table.length / 2 + TOL or abs(v) > table.width / 2 + TOL
        for u, v in (local(cx, cy) for cx, cy in _corners(fp, *pose))
    )


sizes = st.floats(0.01, 0.4)
shapes = st.one_of(
    st.none(),
    sizes.map(Footprint.disc),
    st.tuples(sizes, sizes).map(lambda lw: Footprint.rectangle(*lw)),
)
near = st.floats(-0.5, 0.5, allow_nan=False)
poses_st = st.tuples(near, near, angle)


@given(
    mine=shapes,
    candidates=st.lists(poses_st, min_size=1, max_size=40),
    others=st.lists(st.tuples(shapes, poses_st), min_size=1, max_size=6),
)
def test_vectorised_overlaps_agree_with_the_per_pose_reference(
    mine: Footprint | None,
    candidates: list[tuple[float, float, float]],
    others: list[tuple[Footprint | None, tuple[float, float, float]]],
) -> None:
    shapes_set = FootprintSet.of([fp for fp, _ in others], [pose for _, pose in others])
    matrix = overlap_matrix(mine, candidates, shapes_set)
    expected = [[reference_overlap(mine, c, fp, pose) for fp, pose in others] for c in candidates]
    assert matrix.tolist() == expected
    # Both ways of overlaps_any: pair by pair in plain floats (a query's few pairs), and vectorised.
    for small in (10**6, 0):
        with mock.patch.object(geometry, "_SMALL", small):
            assert overlaps_any(mine, candidates, shapes_set).tolist() == [any(row) for row in expected]
    for j, (fp, pose) in enumerate(others):
        assert footprints_overlap(mine, candidates, fp, pose).tolist() == [row[j] for row in expected]


def _touching(
    mine: Footprint | None, other: Footprint | None, yaw: float, along: bool, gap: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Poses at which ``mine`` and ``other`` are ``gap`` apart (negative: interpenetrating), edge to edge.

    Both turned by ``yaw``; ``mine`` sits beside ``other`` along the common x axis (``along``) or y axis.
    """

    def half(fp: Footprint | None) -> float:
        if fp is None:
            return 0.0
        return fp.length / 2 if along or fp.shape == "disc" else fp.width / 2

    d = half(mine) + half(other) + gap
    ux, uy = (math.cos(yaw), math.sin(yaw)) if along else (-math.sin(yaw), math.cos(yaw))
    return (0.1 + d * ux, -0.2 + d * uy, yaw), (0.1, -0.2, yaw)


EXAMPLES = [None, PLATE, Footprint.disc(0.09), KNIFE, BOX, Footprint.rectangle(0.07, 0.07)]


@pytest.mark.parametrize("mine", EXAMPLES)
@pytest.mark.parametrize("other", EXAMPLES)
@settings(max_examples=15, deadline=None)
@given(yaw=angle, along=st.booleans())
def test_touching_is_not_overlapping_and_the_tolerance_decides(
    mine: Footprint | None, other: Footprint | None, yaw: float, along: bool
) -> None:
    # Edge to edge (the discs' centres on the line through the rectangles' centres, the sides parallel):
    # apart or touching within the tolerance do not overlap, 2 tolerances deep do (when both have an area
    # that can be entered: a point never overlaps a point).
    for gap, overlapping in ((1e-3, False), (0.0, False), (-0.5 * TOL, False), (-2 * TOL, True)):
        pa, pb = _touching(mine, other, yaw, along, gap)
        if mine is None and other is None:
            overlapping = False
        got = overlap_matrix(mine, [pa], FootprintSet.of([other], [pb]))[0, 0]
        assert bool(got) == overlapping == reference_overlap(mine, pa, other, pb), (gap, pa, pb)
        assert overlaps_any(mine, [pa], FootprintSet.of([other], [pb]))[0] == overlapping


@pytest.mark.parametrize("face", ["x", "y"])
@pytest.mark.parametrize("knife_first", [True, False])
def test_a_turned_rectangles_corner_against_a_face(face: str, knife_first: bool) -> None:
    # A knife turned by 30 degrees whose nearest corner meets the +x (or +y) face of an axis-aligned box,
    # 4.6 (or 9) cm from the face's middle: only the box's edge normal decides; the knife's own axes show
    # more overlap.
    turn = math.radians(30.0)
    hl, hw = KNIFE.length / 2, KNIFE.width / 2
    for gap, overlapping in ((0.0, False), (-0.5 * TOL, False), (-2 * TOL, True)):
        if face == "x":
            knife = (BOX.length / 2 + hl * math.cos(turn) + hw * math.sin(turn) + gap, 0.0, turn)
        else:
            knife = (0.0, BOX.width / 2 + hl * math.sin(turn) + hw * math.cos(turn) + gap, turn)
        box = (0.0, 0.0, 0.0)
        if knife_first:
            got = footprints_overlap(KNIFE, [knife], BOX, box)[0]
            one = overlaps_any(KNIFE, [knife], FootprintSet.of([BOX], [box]))[0]
        else:
            got = footprints_overlap(BOX, [box], KNIFE, knife)[0]
            one = overlaps_any(BOX, [box], FootprintSet.of([KNIFE], [knife]))[0]
        assert bool(got) == bool(one) == overlapping == reference_overlap(KNIFE, knife, BOX, box), gap


def test_a_disc_touching_a_rectangles_corner() -> None:
    r = PLATE.length / 2
    corner = (BOX.length / 2, BOX.width / 2)
    for gap, overlapping in ((0.0, False), (-0.5 * TOL, False), (-2 * TOL, True)):
        t = (r + gap) / math.sqrt(2.0)
        pose = (corner[0] + t, corner[1] + t, 0.0)
        got = footprints_overlap(PLATE, [pose], BOX, (0.0, 0.0, 0.0))[0]
        one = overlaps_any(PLATE, [pose], FootprintSet.of([BOX], [(0.0, 0.0, 0.0)]))[0]
        assert bool(got) == bool(one) == overlapping == reference_overlap(PLATE, pose, BOX, (0.0, 0.0, 0.0))


@given(
    mine=shapes,
    size=st.tuples(st.floats(0.3, 2.0), st.floats(0.3, 2.0)),
    table_pose=st.tuples(finite, finite, angle),
    candidates=st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), angle), min_size=1, max_size=80),
)
def test_hangs_off_agrees_with_the_per_pose_reference(
    mine: Footprint | None,
    size: tuple[float, float],
    table_pose: tuple[float, float, float],
    candidates: list[tuple[float, float, float]],
) -> None:
    table = TableFrame("T", TablePose(*table_pose), *size)
    # Candidates given in the table's frame, put into the map, so that many are near the edges.
    in_map = table.pose.table2map_poses(np.array(candidates))
    expected = [reference_hangs_off(mine, (float(x), float(y), float(yaw)), table) for x, y, yaw in in_map]
    assert hangs_off(mine, in_map, table).tolist() == expected


def test_many_poses_take_the_vectorised_broad_phase_and_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    # More pairs than the plain-Python broad phase takes, and blocks of a few poses: the same answers.
    rng = np.random.default_rng(7)
    candidates = np.column_stack([rng.uniform(-0.5, 0.5, (500, 2)), rng.uniform(-math.pi, math.pi, 500)])
    others = [(PLATE, (0.0, 0.0, 0.0)), (KNIFE, (0.3, 0.1, 0.4)), (None, (-0.2, 0.3, 0.0)), (BOX, (0.1, -0.3, 2.0))]
    shapes_set = FootprintSet.of([fp for fp, _ in others], [pose for _, pose in others])
    table = TableFrame("T", TablePose(0.05, -0.02, 0.3), 0.9, 0.8)
    for mine in (PLATE, KNIFE, None):
        expected = [[reference_overlap(mine, tuple(c), fp, pose) for fp, pose in others] for c in candidates.tolist()]
        off = [reference_hangs_off(mine, tuple(c), table) for c in candidates.tolist()]
        for chunk in (1 << 16, 7):
            monkeypatch.setattr(geometry, "_CHUNK", chunk)
            assert overlap_matrix(mine, candidates, shapes_set).tolist() == expected
            assert overlaps_any(mine, candidates, shapes_set).tolist() == [any(row) for row in expected]
            assert hangs_off(mine, candidates, table).tolist() == off
        assert 0 < sum(off) < len(off) and 0 < sum(map(any, expected)) < len(expected)  # both answers occur


def test_footprint_set_keeps_the_given_order_and_checks_lengths() -> None:
    shapes_set = FootprintSet.of([KNIFE, PLATE, None], [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)])
    assert len(shapes_set) == 3 and shapes_set.discs == 2
    # A plate next to each: overlaps the knife (column 0) and the plate (column 1), the point too (column 2).
    got = overlap_matrix(PLATE, [(0.1, 0.0, 0.0), (1.1, 0.0, 0.0), (2.1, 0.0, 0.0)], shapes_set)
    assert got.tolist() == [[True, False, False], [False, True, False], [False, False, True]]
    with pytest.raises(ValueError, match="2 footprints but 1 poses"):
        FootprintSet.of([KNIFE, PLATE], [(0.0, 0.0, 0.0)])
    empty = FootprintSet.of([], [])
    assert overlap_matrix(PLATE, [(0.0, 0.0, 0.0)], empty).shape == (1, 0)
    assert overlaps_any(PLATE, [(0.0, 0.0, 0.0)], empty).tolist() == [False]
