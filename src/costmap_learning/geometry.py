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
frame, and the answer is an ``(n,)`` boolean array. :func:`overlap_matrix` and :func:`overlaps_any` test
every pose against every footprint of a :class:`FootprintSet` (the placed objects) at once, in numpy arrays;
:func:`footprints_overlap` is the same test against one footprint.
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import ConfigError, clip
from costmap_learning.objects import Footprint

__all__ = [
    "TOUCH_TOLERANCE",
    "FootprintSet",
    "TableFrame",
    "TablePose",
    "blocked_few",
    "demonstrations_in_table_frame",
    "footprint_half_extents",
    "footprints_overlap",
    "hangs_off",
    "overlap_matrix",
    "overlaps_any",
]

TOUCH_TOLERANCE = 1e-6
"""Metres by which two footprints may interpenetrate (or a footprint pass a table edge) and still count as
touching: floating-point noise, not an overlap."""

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ComplexArray = npt.NDArray[np.complex128]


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
    # What :func:`hangs_off` needs of the table, worked out once: the map-to-table turn e^{-i yaw}, the centre
    # as x + iy, and the half sides widened by the tolerance.
    _map2table: complex = field(init=False, repr=False, compare=False)
    _centre: complex = field(init=False, repr=False, compare=False)
    _limits: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("length", "width"):
            value = _finite(getattr(self, name), f"table {self.name!r} {name}")
            if value <= 0.0:
                raise ConfigError(f"table {self.name!r} {name} must be a positive number of metres, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_map2table", complex(math.cos(self.pose.yaw), -math.sin(self.pose.yaw)))
        object.__setattr__(self, "_centre", complex(self.pose.x, self.pose.y))
        limits = np.array([self.length / 2.0, self.width / 2.0]) + TOUCH_TOLERANCE
        limits.setflags(write=False)
        object.__setattr__(self, "_limits", limits)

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


def _half_sizes(footprint: Footprint | None) -> tuple[float, float]:
    if footprint is None:
        return 0.0, 0.0
    return footprint.length / 2.0, footprint.width / 2.0


def _reach(footprint: Footprint | None) -> float:
    """The radius of the smallest disc about the object's centre that holds its footprint (0 for a point)."""
    if footprint is None:
        return 0.0
    if footprint.shape == "disc":
        return footprint.length / 2.0
    # Widened by a part in 1e9 so that rounding never puts a corner outside it.
    return math.hypot(footprint.length, footprint.width) / 2.0 * (1.0 + 1e-9)


# Positions are handled as complex numbers x + iy, and a heading yaw as e^{i yaw}: turning a map vector into
# an object's frame is then one multiplication by the conjugate heading, and few numpy calls per test keep a
# query fast. A query tests few poses (the means of an answer's components) against few placed objects; for
# so few pairs a broad phase in plain Python (centres farther apart than the sum of the circumradii cannot
# overlap; a footprint whose circumradius stays inside the table's top does not hang off) decides most
# pairs, and the few it leaves are tested exactly in plain floats too (overlaps) or vectorised (the table).

_SMALL = 64
"""Up to this many pose-footprint pairs (or poses against a table), the broad phase runs in plain Python."""

_CHUNK = 1 << 16
"""Pose-footprint pairs tested per block of poses, so that a raster of millions of cells stays in memory."""


def _as_poses(poses: npt.ArrayLike) -> FloatArray:
    """``poses`` as an (n, 3) float array whose rows are contiguous (so x, y can be viewed as complex)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim < 2:
        p = p.reshape(1, -1)
    if p.strides[-1] != p.itemsize:
        p = np.ascontiguousarray(p)
    return p


def _positions(p: FloatArray) -> ComplexArray:
    """x + iy of poses ``p`` (n, 3) from :func:`_as_poses`: shape (n,), a view."""
    return p[:, :2].view(np.complex128)[:, 0]


_Row = tuple[complex, complex, complex, float]
"""A footprint of a :class:`FootprintSet`: centre x + iy, heading e^{i yaw}, half length + i half width,
circumradius."""


class _Arrays(NamedTuple):
    centres: ComplexArray
    heading: ComplexArray
    half_length: FloatArray
    half_width: FloatArray
    reach: FloatArray


@dataclass(frozen=True, eq=False)
class FootprintSet:
    """``m`` footprints at poses of one frame, held for the tests of many poses against all of them at once.

    Make it with :meth:`of`. Discs (and points, radius 0) come first, then rectangles, since the two are
    tested differently: footprint ``j`` given to :meth:`of` is entry ``position[j]`` here.

    Attributes
    ----------
    rows : tuple of (complex, complex, complex, float)
        Per footprint: its centre x + iy, its heading e^{i yaw} (1 for discs and points), its half sides
        (half length + i half width; a disc's radius in both, 0 for a point), its circumradius.
    discs : int
        How many of the rows are discs or points.
    position : tuple of int
        The row of footprint ``j`` given to :meth:`of`.
    """

    rows: tuple[_Row, ...]
    discs: int
    position: tuple[int, ...]

    @classmethod
    def of(cls, footprints: Sequence[Footprint | None], poses: Sequence[Sequence[float]]) -> FootprintSet:
        """The ``footprints`` (m; ``None`` is a point) at ``poses`` (m of (x, y, yaw))."""
        if len(poses) != len(footprints):
            raise ValueError(f"{len(footprints)} footprints but {len(poses)} poses")
        return cls.of_placed([(f, x, y, yaw) for f, (x, y, yaw) in zip(footprints, poses, strict=True)])

    @classmethod
    def of_placed(cls, placed: Sequence[tuple[Footprint | None, float, float, float]]) -> FootprintSet:
        """:meth:`of` for footprints given with their poses, as ``(footprint, x, y, yaw)`` each."""
        discs: list[_Row] = []
        rects: list[_Row] = []
        where: list[int] = []
        for footprint, x, y, yaw in placed:
            if footprint is None or footprint.shape == "disc":
                r = 0.0 if footprint is None else footprint.length / 2.0
                where.append(len(discs))
                discs.append((complex(x, y), 1.0 + 0.0j, complex(r, r), r))
            else:
                where.append(-1 - len(rects))
                half = complex(footprint.length / 2.0, footprint.width / 2.0)
                rects.append((complex(x, y), complex(math.cos(yaw), math.sin(yaw)), half, _reach(footprint)))
        d = len(discs)
        if not rects:  # discs and points only: each keeps its place
            return cls(tuple(discs), d, _in_order(d))
        return cls(tuple(discs + rects), d, tuple([i if i >= 0 else d - 1 - i for i in where]))

    def __len__(self) -> int:
        return len(self.rows)

    @functools.cached_property
    def arrays(self) -> _Arrays:
        """The rows as arrays, shape (m,) each: centres, headings, half lengths, half widths, circumradii."""
        centres, heading, halves, reach = np.array(self.rows, dtype=np.complex128).reshape(-1, 4).T
        return _Arrays(centres, heading, halves.real, halves.imag, reach.real)


@functools.lru_cache(maxsize=64)
def _in_order(n: int) -> tuple[int, ...]:
    """``tuple(range(n))``, made once per ``n``."""
    return tuple(range(n))


def _disc_against(radius: float, z: ComplexArray, others: FootprintSet) -> BoolArray:
    """A disc (a point, radius 0) at positions ``z`` (n,) against ``others``: (n, m) overlaps."""
    d, a = others.discs, others.arrays
    out = np.empty((z.shape[0], len(others)), dtype=bool)
    if d:
        gap = np.abs(z[:, None] - a.centres[:d])
        np.less(gap, (radius + a.half_length[:d]) - TOUCH_TOLERANCE, out=out[:, :d])
    if d < len(others):
        # The disc's centre in each rectangle's frame, folded into its first quadrant.
        local = (z[:, None] - a.centres[d:]) * np.conj(a.heading[d:])
        ax, ay = np.abs(local.real), np.abs(local.imag)
        hl, hw = a.half_length[d:], a.half_width[d:]
        if radius == 0.0:
            # A point overlaps a rectangle only when it lies strictly inside, beyond the tolerance.
            out[:, d:] = (ax < hl - TOUCH_TOLERANCE) & (ay < hw - TOUCH_TOLERANCE)
        else:
            gap = np.hypot(np.maximum(ax - hl, 0.0), np.maximum(ay - hw, 0.0))
            out[:, d:] = ((ax < hl) & (ay < hw)) | (gap < radius - TOUCH_TOLERANCE)
    return out


def _rectangle_against(
    half_length: float, half_width: float, z: ComplexArray, yaw: FloatArray, others: FootprintSet
) -> BoolArray:
    """A rectangle at positions ``z`` (n,) and yaws ``yaw`` (n,) against ``others``: (n, m) overlaps."""
    d, a = others.discs, others.arrays
    out = np.empty((z.shape[0], len(others)), dtype=bool)
    unturn = np.exp(-1j * yaw)[:, None]
    if d:
        # The discs' centres in the rectangle's frame, folded into its first quadrant.
        local = (a.centres[:d] - z[:, None]) * unturn
        ax, ay = np.abs(local.real), np.abs(local.imag)
        radius = a.half_length[:d]
        strict = np.where(radius == 0.0, TOUCH_TOLERANCE, 0.0)  # a point: strictly inside
        inside = (ax < half_length - strict) & (ay < half_width - strict)
        gap = np.hypot(np.maximum(ax - half_length, 0.0), np.maximum(ay - half_width, 0.0))
        out[:, :d] = inside | (gap < radius - TOUCH_TOLERANCE)
    if d < len(others):
        # Two rectangles: the separating-axis test over the edge normals of both.
        delta = a.centres[d:] - z[:, None]
        heading = a.heading[d:]
        in_a = delta * unturn
        in_b = delta * np.conj(heading)
        relative = heading * unturn  # e^{i (yaw_b - yaw_a)}
        c, s = np.abs(relative.real), np.abs(relative.imag)
        bl, bw = a.half_length[d:], a.half_width[d:]
        separated = (
            (np.abs(in_a.real) >= half_length + (bl * c + bw * s) - TOUCH_TOLERANCE)
            | (np.abs(in_a.imag) >= half_width + (bl * s + bw * c) - TOUCH_TOLERANCE)
            | (np.abs(in_b.real) >= (half_length * c + half_width * s) + bl - TOUCH_TOLERANCE)
            | (np.abs(in_b.imag) >= (half_length * s + half_width * c) + bw - TOUCH_TOLERANCE)
        )
        np.logical_not(separated, out=out[:, d:])
    return out


def _pair_overlaps(footprint: Footprint | None, p: FloatArray, others: FootprintSet) -> BoolArray:
    """The (n, m) overlaps of ``footprint`` at poses ``p`` (n, 3) with ``others``, in ``others``' row order."""
    z = _positions(p)
    if footprint is None or footprint.shape == "disc":
        return _disc_against(_half_sizes(footprint)[0], z, others)
    return _rectangle_against(*_half_sizes(footprint), z, p[:, 2], others)


def overlap_matrix(footprint: Footprint | None, poses: npt.ArrayLike, others: FootprintSet) -> BoolArray:
    """Whether ``footprint`` at each of ``poses`` (n, 3) overlaps each of ``others`` (m): shape (n, m).

    Vectorised over all the pairs. Discs against discs compare the centres' distance with the radii; a disc
    against a rectangle measures the distance from the disc's centre to the rectangle, in the rectangle's
    frame; two rectangles use the separating-axis test over the four edge normals. An object without a
    footprint is a point. Column ``j`` is the ``j``-th footprint given to :meth:`FootprintSet.of`.
    """
    p = _as_poses(poses)
    n, m = p.shape[0], len(others)
    if m == 0 or n == 0:
        return np.zeros((n, m), dtype=bool)
    step = max(1, _CHUNK // m)
    if n <= step:
        out = _pair_overlaps(footprint, p, others)
    else:
        out = np.concatenate([_pair_overlaps(footprint, p[i : i + step], others) for i in range(0, n, step)])
    return out[:, list(others.position)]


def _one_pair(footprint: Footprint | None, pose: Sequence[float], row: _Row, disc: bool) -> bool:
    """The test of :func:`overlap_matrix` for one pose and one footprint (``row`` of a set), in plain floats.

    The same formulas, in the same order, as the vectorised kernels (:func:`_disc_against`,
    :func:`_rectangle_against`), for the few pairs of a query, where numpy's per-call cost would dominate.
    """
    centre, heading, half, _ = row
    z = complex(pose[0], pose[1])
    if footprint is None or footprint.shape == "disc":
        radius = 0.0 if footprint is None else footprint.length / 2.0
        if disc:
            return abs(z - centre) < (radius + half.real) - TOUCH_TOLERANCE
        local = (z - centre) * heading.conjugate()
        ax, ay = abs(local.real), abs(local.imag)
        hl, hw = half.real, half.imag
        if radius == 0.0:
            return ax < hl - TOUCH_TOLERANCE and ay < hw - TOUCH_TOLERANCE
        gap = math.hypot(max(ax - hl, 0.0), max(ay - hw, 0.0))
        return (ax < hl and ay < hw) or gap < radius - TOUCH_TOLERANCE
    half_length, half_width = footprint.length / 2.0, footprint.width / 2.0
    unturn = cmath.exp(-1j * pose[2])
    if disc:
        local = (centre - z) * unturn
        ax, ay = abs(local.real), abs(local.imag)
        radius = half.real
        strict = TOUCH_TOLERANCE if radius == 0.0 else 0.0
        inside = ax < half_length - strict and ay < half_width - strict
        gap = math.hypot(max(ax - half_length, 0.0), max(ay - half_width, 0.0))
        return inside or gap < radius - TOUCH_TOLERANCE
    delta = centre - z
    in_a = delta * unturn
    in_b = delta * heading.conjugate()
    relative = heading * unturn
    c, s = abs(relative.real), abs(relative.imag)
    bl, bw = half.real, half.imag
    return not (
        abs(in_a.real) >= half_length + (bl * c + bw * s) - TOUCH_TOLERANCE
        or abs(in_a.imag) >= half_width + (bl * s + bw * c) - TOUCH_TOLERANCE
        or abs(in_b.real) >= (half_length * c + half_width * s) + bl - TOUCH_TOLERANCE
        or abs(in_b.imag) >= (half_length * s + half_width * c) + bw - TOUCH_TOLERANCE
    )


def _overlaps_few(
    footprint: Footprint | None, poses: Sequence[Sequence[float]], others: FootprintSet, reach: float | None = None
) -> list[bool]:
    """:func:`overlaps_any` for a few ``poses`` given as floats, pair by pair: the broad phase, then the exact test.

    ``reach`` is :func:`_reach` of ``footprint``, when the caller has it.
    """
    if reach is None:
        reach = _reach(footprint)
    rows = others.rows
    d = others.discs
    out = []
    for pose in poses:
        z = complex(pose[0], pose[1])
        hit = False
        for j, row in enumerate(rows):  # a loop, not any() over a generator: a query's few pairs are cheaper so
            if abs(z - row[0]) < reach + row[3] and _one_pair(footprint, pose, row, j < d):
                hit = True
                break
        out.append(hit)
    return out


def _near_the_edge(
    footprint: Footprint | None, poses: Sequence[Sequence[float]], table: TableFrame, reach: float | None = None
) -> list[int]:
    """Which of a few ``poses`` (floats) are not clearly on the table: their circumradius passes its edge.

    ``reach`` is :func:`_reach` of ``footprint``, when the caller has it.
    """
    if reach is None:
        reach = _reach(footprint)
    inner_x, inner_y = table.length / 2.0 - reach, table.width / 2.0 - reach
    out = []
    for i, pose in enumerate(poses):
        local = (complex(pose[0], pose[1]) - table._centre) * table._map2table
        if abs(local.real) > inner_x or abs(local.imag) > inner_y:
            out.append(i)
    return out


def blocked_few(
    footprint: Footprint | None,
    poses: Sequence[tuple[float, float, float]],
    others: FootprintSet,
    table: TableFrame | None,
) -> list[bool]:
    """Whether ``footprint`` at each of a few ``poses`` (x, y, yaw) overlaps any of ``others`` or hangs off ``table``.

    :func:`overlaps_any` and :func:`hangs_off` (``table`` ``None``: no table test) for poses given as floats
    (a query's component means), without the arrays: the same tests, pair by pair.
    """
    reach = _reach(footprint)
    if table is None:
        return _overlaps_few(footprint, poses, others, reach) if others.rows else [False] * len(poses)
    # _overlaps_few and _near_the_edge in one loop over the poses: each pose's x + iy made once.
    rows = others.rows
    d = others.discs
    inner_x, inner_y = table.length / 2.0 - reach, table.width / 2.0 - reach
    centre, map2table = table._centre, table._map2table
    out = []
    edge = []
    for i, pose in enumerate(poses):
        z = complex(pose[0], pose[1])
        hit = False
        for j, row in enumerate(rows):
            if abs(z - row[0]) < reach + row[3] and _one_pair(footprint, pose, row, j < d):
                hit = True
                break
        out.append(hit)
        local = (z - centre) * map2table
        if abs(local.real) > inner_x or abs(local.imag) > inner_y:
            edge.append(i)
    if edge:
        off = _hangs_off(footprint, _as_poses([poses[i] for i in edge]), table)
        for i, hangs in zip(edge, off.tolist(), strict=True):
            out[i] = out[i] or hangs
    return out


def overlaps_any(footprint: Footprint | None, poses: npt.ArrayLike, others: FootprintSet) -> BoolArray:
    """Whether ``footprint`` at each of ``poses`` (n, 3) overlaps any of ``others``: shape (n,).

    The test of :func:`overlap_matrix`, done only for the pairs within reach (centres closer than the sum of
    the circumradii, as two overlapping footprints always are). Up to :data:`_SMALL` pairs (a query's few
    component means against its placed objects) both phases run in plain floats; more are vectorised.
    """
    p = _as_poses(poses)
    n, m = p.shape[0], len(others)
    out = np.zeros(n, dtype=bool)
    if m == 0 or n == 0:
        return out
    if n * m <= _SMALL:
        return np.array(_overlaps_few(footprint, p.tolist(), others), dtype=bool)
    reach = _reach(footprint)
    step = max(1, _CHUNK // m)
    a = others.arrays
    for i in range(0, n, step):
        block = p[i : i + step]
        close = (np.abs(_positions(block)[:, None] - a.centres) < reach + a.reach).any(axis=1)
        if close.any():
            rows_near = np.flatnonzero(close)
            out[i + rows_near] = _pair_overlaps(footprint, block[rows_near], others).any(axis=1)
    return out


def footprints_overlap(
    footprint: Footprint | None,
    poses: npt.ArrayLike,
    other: Footprint | None,
    other_pose: tuple[float, float, float],
) -> BoolArray:
    """Whether ``footprint`` at each of ``poses`` (n, 3) overlaps ``other`` at ``other_pose`` (x, y, yaw).

    Both poses are in the same frame; the test is that of :func:`overlap_matrix`.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    return overlap_matrix(footprint, poses, FootprintSet.of([other], [other_pose]))[:, 0]


def hangs_off(footprint: Footprint | None, poses: npt.ArrayLike, table: TableFrame) -> BoolArray:
    """Whether footprints at map ``poses`` (n, 3) reach beyond the table's top by more than the tolerance.

    A disc reaches its radius from its centre along both of the table's axes; a rectangle its half extents
    along them at its yaw. Only poses whose circumradius reaches the edge are tested exactly.
    """
    p = _as_poses(poses)
    n = p.shape[0]
    if n <= _SMALL:
        # Clearly on the table: the circumradius stays inside the top (without the tolerance).
        rows = _near_the_edge(footprint, p.tolist(), table)
        out = np.zeros(n, dtype=bool)
        if rows:
            out[rows] = _hangs_off(footprint, p[rows], table)
        return out
    return _hangs_off(footprint, p, table)


def _hangs_off(footprint: Footprint | None, p: FloatArray, table: TableFrame) -> BoolArray:
    """:func:`hangs_off` for poses ``p`` (n, 3) from :func:`_as_poses`, vectorised."""
    local = (_positions(p) - table._centre) * table._map2table
    offsets = np.abs(local.view(np.float64).reshape(-1, 2))  # |x|, |y| in the table's frame
    limits = table._limits
    out: BoolArray = np.any(offsets + _reach(footprint) > limits, axis=1)
    if footprint is None or footprint.shape == "disc" or not out.any():
        return out
    rows = np.flatnonzero(out)
    turn = np.exp(1j * (p[rows, 2] - table.pose.yaw))  # the rectangle's heading in the table's frame
    c, s = np.abs(turn.real), np.abs(turn.imag)
    hl, hw = _half_sizes(footprint)
    half = np.column_stack([c * hl + s * hw, s * hl + c * hw])
    out[rows] = (offsets[rows] + half > limits).any(axis=1)
    return out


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
