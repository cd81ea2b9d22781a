"""Footprints in answers: leave out poses where the requested object would overlap a placed one or hang off the table.

An answer for type o, given placed objects, gets a :class:`FootprintExclusion`: a pose (x, y, yaw) of o is
*blocked* when o's footprint (the object catalogue's, turned by yaw) at that pose overlaps the footprint of
any placed object, or reaches beyond the table's top (:mod:`costmap_learning.geometry`). Then

- :meth:`CostmapAnswer.raster <costmap_learning.query.answer.CostmapAnswer.raster>` sets the blocked cells
  to 0 (a cell's pose is its centre, with the yaw of the component most probable there);
- :meth:`CostmapAnswer.sample <costmap_learning.query.answer.CostmapAnswer.sample>` draws only free poses
  (rejection sampling; the same seed still gives the same poses);
- a component whose whole 3-sigma core is blocked (all :data:`CORE_POINTS` poses of it: its mean and rings
  at 1, 2 and 3 sigma, with its orientation mean) is *dropped* from the answer, and
  :attr:`CostmapAnswer.dropped <costmap_learning.query.answer.CostmapAnswer.dropped>` says which and why.
  The remaining components' weights are renormalised. So the GetCostmap reply keeps its fields, with fewer
  components; when nothing is left the answer is :class:`~costmap_learning.errors.NoFreePlacementError`.

A placed object is given as (type, x, y), without its yaw: its footprint is turned by the orientation mean of
the component it falls into. Objects without a footprint are points.

Stacking: people put a bowl on the plate and lay cutlery and cups over the plate's rim (in the real
demonstrations a bowl's centre is a median 3.5 cm from the nearest plate's, a soup spoon's 9 cm), so an
overlap is allowed where one object may rest on the other (:func:`may_stack`): the other is a dish (class
``dishes``) with a larger footprint, and the resting one is a setting item (dishes, cutlery, drinkware). Two
plates, two bowls, two cups, two pieces of cutlery, or a cereal box and anything, may not overlap.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from costmap_learning.errors import NoFreePlacementError
from costmap_learning.geometry import (
    FootprintSet,
    TableFrame,
    blocked_few,
    footprint_half_extents,
    hangs_off,
    overlap_matrix,
    overlaps_any,
)
from costmap_learning.objects import Footprint, ObjectInfo
from costmap_learning.query.answer import Component, CostmapAnswer, Dropped

__all__ = [
    "CORE_POINTS",
    "FootprintExclusion",
    "PlacedFootprint",
    "core_poses",
    "exclude_blocked",
    "kept_components",
    "may_stack",
    "table_of_placements",
]

SETTING_CLASSES = ("dishes", "cutlery", "drinkware")
"""Classes of objects that may rest on a larger dish."""


def _area(info: ObjectInfo) -> float:
    fp = info.footprint
    if fp is None:
        return 0.0
    return math.pi * fp.length * fp.length / 4.0 if fp.shape == "disc" else fp.length * fp.width


def may_stack(a: ObjectInfo, b: ObjectInfo) -> bool:
    """Whether ``a`` and ``b`` may overlap because one rests on the other (see the module docstring)."""
    for top, bottom in ((a, b), (b, a)):
        if (
            bottom.object_class == "dishes"
            and top.object_class in SETTING_CLASSES
            and bottom.footprint is not None
            and _area(bottom) > _area(top)
        ):
            return True
    return False


_RINGS = (1.0, 2.0, 3.0)
_ANGLES = 16
CORE_POINTS = 1 + len(_RINGS) * _ANGLES
"""Poses of a component's 3-sigma core that are tested: the mean and 16 points on each of the 1, 2 and
3-sigma ellipses."""


class PlacedFootprint(NamedTuple):
    """A placed object as the footprint test sees it: its type, outline and pose (same frame as the answer)."""

    object_type: str
    footprint: Footprint | None
    x: float
    y: float
    yaw: float
    stacks: bool = False
    """Whether the requested object may overlap it (:func:`may_stack`): then it blocks nothing."""


@dataclass(frozen=True, eq=False)
class FootprintExclusion:
    """The poses an answer for one type leaves out: overlapping a placed object, or off the table.

    Attributes
    ----------
    object_type : str
        The requested type.
    footprint : Footprint or None
        Its outline; ``None`` is a point.
    placed : tuple of PlacedFootprint
    table : TableFrame or None
        The table the object must stay on; ``None`` means no such test.
    """

    object_type: str
    footprint: Footprint | None
    placed: tuple[PlacedFootprint, ...] = ()
    table: TableFrame | None = None
    _blocking: tuple[PlacedFootprint, ...] = field(init=False, repr=False)
    _shapes: FootprintSet = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # The placed objects that block (not those the requested one may rest on or under), as one set for
        # the vectorised tests.
        blocking = tuple([other for other in self.placed if not other.stacks])
        object.__setattr__(self, "_blocking", blocking)
        shapes = FootprintSet.of_placed([(o.footprint, o.x, o.y, o.yaw) for o in blocking])
        object.__setattr__(self, "_shapes", shapes)

    @property
    def yaw_matters(self) -> bool:
        """Whether a pose's yaw can change :meth:`blocked`: only for a rectangle (a disc turns into itself)."""
        return self.footprint is not None and self.footprint.shape == "rectangle"

    def blocked(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """Whether each pose (x, y, yaw) of ``poses`` (n, 3) is blocked: shape (n,).

        One vectorised test of every pose against every blocking placed object
        (:func:`~costmap_learning.geometry.overlaps_any`), and one against the table's edge.
        """
        out = overlaps_any(self.footprint, poses, self._shapes)
        if self.table is not None:
            out |= hangs_off(self.footprint, poses, self.table)
        return out

    def blocked_few(self, poses: Sequence[tuple[float, float, float]]) -> list[bool]:
        """:meth:`blocked` for a few poses given as floats, e.g. the means of an answer's components."""
        return blocked_few(self.footprint, poses, self._shapes, self.table)

    def why(self, pose: Sequence[float]) -> str:
        """What blocks ``pose`` (x, y, yaw): the first placed object it overlaps, or the table's edge."""
        p = np.asarray([pose], dtype=np.float64)
        hits = np.flatnonzero(overlap_matrix(self.footprint, p, self._shapes)[0])
        if hits.size:
            other = self._blocking[int(hits[0])]
            return f"overlaps the {other.object_type} placed at ({other.x:.3f}, {other.y:.3f})"
        if self.table is not None and hangs_off(self.footprint, p, self.table)[0]:
            return f"hangs off the table {self.table.name}"
        return "free"


_ANGLE_STEPS = np.arange(_ANGLES) * (2.0 * math.pi / _ANGLES)
_CORE_OFFSETS = np.vstack(
    [np.zeros((1, 2)), *[r * np.column_stack([np.cos(_ANGLE_STEPS), np.sin(_ANGLE_STEPS)]) for r in _RINGS]]
)
"""The core's points for a unit covariance, shape (CORE_POINTS, 2): the origin, then the rings."""


def _cores(components: Sequence[Component]) -> npt.NDArray[np.float64]:
    """The :data:`CORE_POINTS` core poses of each of ``components`` (k), shape (k, CORE_POINTS, 3)."""
    chol = np.linalg.cholesky(np.array([c.covariance for c in components], dtype=np.float64))
    means = np.array([c.mean for c in components], dtype=np.float64)
    xy = means[:, None, :] + np.einsum("pj,kij->kpi", _CORE_OFFSETS, chol)
    yaw = np.broadcast_to(np.array([c.orientation.mean for c in components])[:, None, None], (*xy.shape[:2], 1))
    return np.concatenate([xy, yaw], axis=2)


def core_poses(component: Component) -> npt.NDArray[np.float64]:
    """The :data:`CORE_POINTS` poses of a component's 3-sigma core that are tested, shape (CORE_POINTS, 3)."""
    return np.asarray(_cores([component])[0], dtype=np.float64)


_PROBES = tuple(1 + 2 * _ANGLES + i for i in (0, 8, 4, 12, 2, 6, 10, 14))
"""Core points tried one by one before the whole core is tested: half of the 3-sigma ring, spread around it
(the points farthest from a placed object that covers the mean, so usually one of the first is free)."""


def _probe_offsets(covariance: tuple[tuple[float, float], tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """The offsets from a component's mean of its :data:`_PROBES` core points, for its ``covariance``; memoised.

    The same arithmetic as :func:`_cores` (one component's Cholesky factor times the unit core), so
    ``mean + offset`` is, bit for bit, the pose :func:`_cores` gives.
    """
    try:
        return _memo_probe_offsets(covariance)
    except TypeError:  # a covariance given as arrays is not hashable: computed, not memoised
        return _compute_probe_offsets(covariance)


def _compute_probe_offsets(
    covariance: tuple[tuple[float, float], tuple[float, float]],
) -> tuple[tuple[float, float], ...]:
    chol = np.linalg.cholesky(np.array([covariance], dtype=np.float64))
    offsets = np.einsum("pj,kij->kpi", _CORE_OFFSETS, chol)[0]
    return tuple((float(offsets[i, 0]), float(offsets[i, 1])) for i in _PROBES)


_memo_probe_offsets = functools.lru_cache(maxsize=4096)(_compute_probe_offsets)


def _core_has_a_free_probe(component: Component, exclusion: FootprintExclusion) -> bool:
    """Whether one of the component's :data:`_PROBES` core points is free, testing them one at a time."""
    mx, my = component.mean
    yaw = component.orientation.mean
    for dx, dy in _probe_offsets(component.covariance):
        if not exclusion.blocked_few([(mx + dx, my + dy, yaw)])[0]:
            return True
    return False


def exclude_blocked(answer: CostmapAnswer, exclusion: FootprintExclusion, *, drop: bool = True) -> CostmapAnswer:
    """``answer`` with ``exclusion`` attached and, if ``drop``, the components whose 3-sigma core is blocked left out.

    Raises
    ------
    NoFreePlacementError
        If every component of the answer is dropped.
    """
    kept, dropped = kept_components(
        answer.object_type, answer.group, answer.components, answer.dropped, exclusion, drop=drop
    )
    return CostmapAnswer(
        object_type=answer.object_type,
        group=answer.group,
        step=answer.step,
        components=kept,
        relations=answer.relations,
        ignored=answer.ignored,
        model_version=answer.model_version,
        dropped=dropped,
        exclusion=exclusion,
    )


def kept_components(
    object_type: str,
    group: tuple[str, ...],
    components: tuple[Component, ...],
    dropped: tuple[Dropped, ...],
    exclusion: FootprintExclusion,
    *,
    drop: bool = True,
) -> tuple[tuple[Component, ...], tuple[Dropped, ...]]:
    """What :func:`exclude_blocked` keeps of an answer's ``components`` (weights renormalised), and the dropped.

    ``object_type``, ``group`` and ``dropped`` are the answer's; the returned dropped ones are those and the
    components left out here. The parts of an answer, so that a query makes its answer only once.

    Raises
    ------
    NoFreePlacementError
        If every component of the answer is dropped.
    """
    gone: list[int] = []
    if drop and components:
        # The means first, all at once: a component whose mean is free is not fully blocked (the common case).
        means = [(c.mean[0], c.mean[1], c.orientation.mean) for c in components]
        at_mean = exclusion.blocked_few(means)
        if any(at_mean):
            # A core with one free point is not fully blocked: a few points in floats first, usually enough;
            # only the components whose probes are all blocked get the whole vectorised core test.
            suspects = [
                j
                for j, blocked in enumerate(at_mean)
                if blocked and not _core_has_a_free_probe(components[j], exclusion)
            ]
            if suspects:
                cores = _cores([components[j] for j in suspects])[:, 1:]
                core_blocked = exclusion.blocked(cores.reshape(-1, 3)).reshape(cores.shape[:2])
                whole = [bool(b) for b in np.all(core_blocked, axis=1).tolist()]
                gone = [j for j, all_blocked in zip(suspects, whole, strict=True) if all_blocked]
            if gone:
                more = list(dropped)
                for j in gone:
                    reason = f"its 3-sigma core is blocked: the mean {exclusion.why(means[j])}"
                    more.append(Dropped(components[j].index, reason))
                dropped = tuple(more)
    kept = [c for j, c in enumerate(components) if j not in gone] if gone else components
    if not kept:
        reasons = "; ".join(f"component {d.component} {d.reason.split(': ', 1)[-1]}" for d in dropped)
        raise NoFreePlacementError(
            f"no free placement left for {object_type} in {'/'.join(group)}: every component's "
            f"3-sigma core is blocked by placed objects' footprints or the table's edge ({reasons})"
        )
    if len(kept) < len(components):
        total = sum(c.weight for c in kept)
        kept = [Component(c.index, c.mean, c.covariance, c.weight / total, c.box, c.orientation) for c in kept]
    return tuple(kept), dropped


def table_of_placements(
    name: str, placements: Sequence[tuple[Footprint | None, npt.NDArray[np.float64], npt.NDArray[np.float64]]]
) -> TableFrame:
    """The default table: the axis-aligned rectangle that holds every demonstrated object's footprint.

    Parameters
    ----------
    name : str
    placements : sequence of (footprint, xy (n, 2), yaw (n,))
        Per object type, its footprint and its demonstrated positions and yaws.
    """
    lows, highs = [], []
    for footprint, xy, yaw in placements:
        points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if points.shape[0] == 0:
            continue
        half = footprint_half_extents(footprint, np.asarray(yaw, dtype=np.float64).reshape(-1))
        lows.append((points - half).min(axis=0))
        highs.append((points + half).max(axis=0))
    if not lows:
        raise ValueError(f"table {name!r}: no placements to take its rectangle from")
    lo, hi = np.min(lows, axis=0), np.max(highs, axis=0)
    return TableFrame.from_bounds(
        name, float(lo[0]), float(max(hi[0], lo[0] + 1e-3)), float(lo[1]), float(max(hi[1], lo[1] + 1e-3))
    )
