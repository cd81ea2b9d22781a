"""The table's frame and object footprints: rigid 2-D transforms and overlap tests, pure numpy.

Frames
------
``map``: the frame the demonstrations were recorded in (the kitchen's map), metres and radians.
``table``: the frame of one table. Its origin is the centre of the table's top, its x axis runs along the
table's ``length``, its y axis along its ``width``. A :class:`TablePose` ``(x, y, yaw)`` is the table frame's
origin and heading in the map, so ``map_xy = R(yaw) @ table_xy + (x, y)`` and ``map_yaw = table_yaw + yaw``.
Names carry the direction: :meth:`TablePose.table2map_xy` takes table-frame positions to the map.

Footprints
----------
A :class:`~costmap_learning.objects.Footprint` is a disc (diameter ``length``) or a rectangle ``length`` x
``width`` whose ``length`` runs along the object's own yaw. An object without a footprint is a point. Two
footprints *overlap* when their interiors intersect by more than :data:`TOUCH_TOLERANCE` (objects that only
touch do not overlap); a footprint *hangs off* a table when any part of it lies outside the table's top by
more than the tolerance.

All functions are vectorised over candidate poses: ``poses`` is an ``(n, 3)`` array of (x, y, yaw) in one
frame, and the answer is an ``(n,)`` boolean array.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import ConfigError, clip
from costmap_learning.objects import Footprint

__all__ = [
    "TOUCH_TOLERANCE",
    "TableFrame",
    "TablePose",
    "demonstrations_in_table_frame",
    "footprint_half_extents",
    "footprints_overlap",
    "hangs_off",
]

TOUCH_TOLERANCE = 1e-6
"""Metres by which two footprints may interpenetrate (or a footprint pass a table edge) and still count as
touching: floating-point noise, not an overlap."""

FloatArray = npt.NDArray[np.float64]


def _finite(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"{what} must be a number, got {clip(value)}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{what} must be finite, got {clip(value)}")
    return number


def _wrap(yaw: FloatArray) -> FloatArray:
    """Angles wrapped into (-pi, pi]."""
    wrapped = np.remainder(yaw + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped <= -np.pi, np.pi, wrapped)


@dataclass(frozen=True)
class TablePose:
    """The table frame's origin and heading in the map: metres and radians.

    The identity (0, 0, 0) makes the table frame the map frame.
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"table pose {name}"))

    @property
    def rotation(self) -> FloatArray:
        """R(yaw), shape (2, 2): table-frame vectors to map-frame vectors."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s], [s, c]])

    @property
    def is_identity(self) -> bool:
        """Whether the table frame is the map frame."""
        return self.x == 0.0 and self.y == 0.0 and self.yaw == 0.0

    def table2map_xy(self, xy: npt.ArrayLike) -> FloatArray:
        """Positions, shape (n, 2) (or (2,)), from the table frame to the map."""
        points = np.asarray(xy, dtype=np.float64)
        return np.asarray(points @ self.rotation.T + np.array([self.x, self.y]), dtype=np.float64)

    def map2table_xy(self, xy: npt.ArrayLike) -> FloatArray:
        """Positions, shape (n, 2) (or (2,)), from the map to the table frame."""
        points = np.asarray(xy, dtype=np.float64)
        return np.asarray((points - np.array([self.x, self.y])) @ self.rotation, dtype=np.float64)

    def table2map_yaw(self, yaw: npt.ArrayLike) -> FloatArray:
        """Yaws from the table frame to the map, wrapped into (-pi, pi]."""
        return _wrap(np.asarray(yaw, dtype=np.float64) + self.yaw)

    def map2table_yaw(self, yaw: npt.ArrayLike) -> FloatArray:
        """Yaws from the map to the table frame, wrapped into (-pi, pi]."""
        return _wrap(np.asarray(yaw, dtype=np.float64) - self.yaw)

    def table2map_covariance(self, covariance: npt.ArrayLike) -> FloatArray:
        """Covariances, shape (k, 2, 2) (or (2, 2)), from the table frame to the map: R C R^T."""
        r = self.rotation
        return np.asarray(r @ np.asarray(covariance, dtype=np.float64) @ r.T, dtype=np.float64)

    def map2table_covariance(self, covariance: npt.ArrayLike) -> FloatArray:
        """Covariances, shape (k, 2, 2) (or (2, 2)), from the map to the table frame: R^T C R."""
        r = self.rotation
        return np.asarray(r.T @ np.asarray(covariance, dtype=np.float64) @ r, dtype=np.float64)

    def table2map_poses(self, poses: npt.ArrayLike) -> FloatArray:
        """Poses (x, y, yaw), shape (n, 3), from the table frame to the map."""
        p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        return np.column_stack([self.table2map_xy(p[:, :2]), self.table2map_yaw(p[:, 2])])

    def map2table_poses(self, poses: npt.ArrayLike) -> FloatArray:
        """Poses (x, y, yaw), shape (n, 3), from the map to the table frame."""
        p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        return np.column_stack([self.map2table_xy(p[:, :2]), self.map2table_yaw(p[:, 2])])

    def then(self, other: TablePose) -> TablePose:
        """The composition ``self`` after ``other``: a pose given in frame ``self`` of a frame ``other``."""
        x, y = self.table2map_xy([other.x, other.y])
        return TablePose(float(x), float(y), float(self.table2map_yaw(other.yaw)))


@dataclass(frozen=True)
class TableFrame:
    """A table: its pose in the map and the size of its top (``length`` along its x axis, ``width`` along y).

    Attributes
    ----------
    name : str
        The ``to-location`` the rows name, e.g. ``IslandArea``.
    pose : TablePose
        The centre of the top and its heading, in the map.
    length, width : float
        Metres.
    """

    name: str
    pose: TablePose
    length: float
    width: float

    def __post_init__(self) -> None:
        for name in ("length", "width"):
            value = _finite(getattr(self, name), f"table {self.name!r} {name}")
            if value <= 0.0:
                raise ConfigError(f"table {self.name!r} {name} must be a positive number of metres, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_bounds(cls, name: str, x_min: float, x_max: float, y_min: float, y_max: float) -> TableFrame:
        """The axis-aligned rectangle [x_min, x_max] x [y_min, y_max] of the map: its centre, yaw 0."""
        return cls(name, TablePose((x_min + x_max) / 2.0, (y_min + y_max) / 2.0, 0.0), x_max - x_min, y_max - y_min)

    @classmethod
    def around(cls, name: str, xy: npt.ArrayLike, padding: float = 0.0) -> TableFrame:
        """The axis-aligned rectangle of the map that holds the positions ``xy`` (n, 2), grown by ``padding``."""
        points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if points.shape[0] == 0:
            raise ConfigError(f"table {name!r}: no placements to take its rectangle from")
        lo = points.min(axis=0) - padding
        hi = points.max(axis=0) + padding
        # A degenerate rectangle (one placement, or all on a line) still gets an area.
        hi = np.maximum(hi, lo + 1e-3)
        return cls.from_bounds(name, float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))

    def moved_to(self, pose: TablePose) -> TableFrame:
        """The same table at another pose."""
        return TableFrame(self.name, pose, self.length, self.width)

    def corners(self) -> FloatArray:
        """The top's four corners in the map, shape (4, 2), counter-clockwise from (-length/2, -width/2)."""
        hl, hw = self.length / 2.0, self.width / 2.0
        return self.pose.table2map_xy(np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]]))

    def contains(self, xy: npt.ArrayLike, margin: float = 0.0) -> npt.NDArray[np.bool_]:
        """Whether map positions ``xy`` (n, 2) lie on the top grown by ``margin`` metres."""
        local = np.atleast_2d(self.pose.map2table_xy(xy))
        return np.asarray(
            (np.abs(local[:, 0]) <= self.length / 2.0 + margin) & (np.abs(local[:, 1]) <= self.width / 2.0 + margin)
        )


def footprint_half_extents(footprint: Footprint | None, yaw: npt.ArrayLike) -> FloatArray:
    """Half the axis-aligned bounding box of a footprint turned by ``yaw`` (n,): shape (n, 2), metres."""
    yaws = np.atleast_1d(np.asarray(yaw, dtype=np.float64))
    if footprint is None:
        return np.zeros((yaws.shape[0], 2))
    if footprint.shape == "disc":
        return np.full((yaws.shape[0], 2), footprint.length / 2.0)
    c, s = np.abs(np.cos(yaws)), np.abs(np.sin(yaws))
    hl, hw = footprint.length / 2.0, footprint.width / 2.0
    return np.column_stack([c * hl + s * hw, s * hl + c * hw])


def hangs_off(footprint: Footprint | None, poses: npt.ArrayLike, table: TableFrame) -> npt.NDArray[np.bool_]:
    """Whether footprints at map ``poses`` (n, 3) reach beyond the table's top by more than the tolerance."""
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    local = table.pose.map2table_poses(p)
    half = footprint_half_extents(footprint, local[:, 2])
    limit = np.array([table.length / 2.0, table.width / 2.0]) + TOUCH_TOLERANCE
    return np.asarray(np.any(np.abs(local[:, :2]) + half > limit, axis=1))


def _rect_axes(yaw: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit x and y axes of objects at ``yaw`` (n,): two (n, 2) arrays."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c, s]), np.column_stack([-s, c])


def _half_sizes(footprint: Footprint | None) -> tuple[float, float]:
    if footprint is None:
        return 0.0, 0.0
    return footprint.length / 2.0, footprint.width / 2.0


def footprints_overlap(
    footprint: Footprint | None,
    poses: npt.ArrayLike,
    other: Footprint | None,
    other_pose: tuple[float, float, float],
) -> npt.NDArray[np.bool_]:
    """Whether ``footprint`` at each of ``poses`` (n, 3) overlaps ``other`` at ``other_pose`` (x, y, yaw).

    Both poses are in the same frame. Discs against discs compare centre distance with the radii; a disc
    against a rectangle clamps the disc's centre into the rectangle; two rectangles use the separating-axis
    test over the four edge normals. An object without a footprint is a point.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    n = p.shape[0]
    ox, oy, oyaw = (float(v) for v in other_pose)
    a_disc = footprint is None or footprint.shape == "disc"
    b_disc = other is None or other.shape == "disc"
    if a_disc and b_disc:
        ra = _half_sizes(footprint)[0]
        rb = _half_sizes(other)[0]
        d = np.hypot(p[:, 0] - ox, p[:, 1] - oy)
        return np.asarray(d < ra + rb - TOUCH_TOLERANCE)
    if a_disc or b_disc:
        # One disc (radius r) against one rectangle: the distance from the disc's centre to the rectangle.
        if b_disc:
            r = _half_sizes(other)[0]
            hl, hw = _half_sizes(footprint)
            centre = np.array([ox, oy]) - p[:, :2]
            ux, uy = _rect_axes(p[:, 2])
        else:
            r = _half_sizes(footprint)[0]
            hl, hw = _half_sizes(other)
            centre = p[:, :2] - np.array([ox, oy])
            ux, uy = _rect_axes(np.full(n, oyaw))
        lx = np.einsum("ij,ij->i", centre, ux)
        ly = np.einsum("ij,ij->i", centre, uy)
        dx = np.maximum(np.abs(lx) - hl, 0.0)
        dy = np.maximum(np.abs(ly) - hw, 0.0)
        inside = (np.abs(lx) < hl) & (np.abs(ly) < hw)
        if r == 0.0:
            # A point overlaps a rectangle only when it lies strictly inside, beyond the tolerance.
            return np.asarray((np.abs(lx) < hl - TOUCH_TOLERANCE) & (np.abs(ly) < hw - TOUCH_TOLERANCE))
        return np.asarray(inside | (np.hypot(dx, dy) < r - TOUCH_TOLERANCE))
    # Two rectangles: separating axes are the edge normals of both.
    ahl, ahw = _half_sizes(footprint)
    bhl, bhw = _half_sizes(other)
    aux, auy = _rect_axes(p[:, 2])
    bux, buy = _rect_axes(np.full(n, oyaw))
    delta = np.array([ox, oy]) - p[:, :2]
    separated = np.zeros(n, dtype=bool)
    for axis in (aux, auy, bux, buy):
        ra = ahl * np.abs(np.einsum("ij,ij->i", aux, axis)) + ahw * np.abs(np.einsum("ij,ij->i", auy, axis))
        rb = bhl * np.abs(np.einsum("ij,ij->i", bux, axis)) + bhw * np.abs(np.einsum("ij,ij->i", buy, axis))
        dist = np.abs(np.einsum("ij,ij->i", delta, axis))
        separated |= dist >= ra + rb - TOUCH_TOLERANCE
    return np.asarray(~separated)


def demonstrations_in_table_frame(demos: Demonstrations, poses: Mapping[str, TablePose]) -> Demonstrations:
    """The demonstrations with each row's destination in the frame of its table (the data-in boundary).

    Parameters
    ----------
    demos : Demonstrations
        In the map frame.
    poses : mapping of str to TablePose
        The pose each table had while it was demonstrated on, by the table name the rows carry
        (``table_name``). Rows of tables without a pose keep their map coordinates (the identity).

    Returns
    -------
    Demonstrations
        ``to_xy`` and ``to_yaw`` in the tables' frames; storage poses (``from_*``) stay in the map, since
        drawers and the fridge do not move with a table.
    """
    to_xy = demos.to_xy.copy()
    to_yaw = demos.to_yaw.copy()
    for name, pose in poses.items():
        rows = demos.table == name
        if not rows.any() or pose.is_identity:
            continue
        to_xy[rows] = pose.map2table_xy(demos.to_xy[rows])
        to_yaw[rows] = pose.map2table_yaw(demos.to_yaw[rows])
    return dataclasses.replace(demos, to_xy=to_xy, to_yaw=to_yaw)
