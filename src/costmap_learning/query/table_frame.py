"""Answers in the map frame for a table's current pose, from a model learned in the table's own frame.

The model and the queries are frame-agnostic: they answer in whatever frame the demonstrations they were
fitted on are in. The table's frame enters at the two boundaries (issue 11 §2):

- data in: :func:`costmap_learning.geometry.demonstrations_in_table_frame` turns the destinations of every
  row on a table whose pose is known into that table's frame before fitting;
- answers out: :class:`TableFramePlacements` takes placed objects given in the map, turns them into the
  table's frame for its *current* pose, asks the model, and turns the answer back: means, covariances,
  orientation means, the 3-sigma boxes (recomputed for the turned covariance, so rasters stay axis-aligned
  in the map), rasters, samples and the footprint exclusion.

Storage answers (drawers, the fridge) are not on the table and stay as the model has them.

The adapters (CLI ``query costmap``/``query location``/``demo``, the ROS node, the HTTP app) build their query
API with :func:`map_placements`: the configured tables (``[tables.NAME]``, :class:`~costmap_learning.config.
TableConfig`) answered at their configured pose, the others in the map frame as learned. The fit paths
(:mod:`costmap_learning.model.cache`, the node's live model through :class:`TableFrameSource`) turn the rows
into the tables' frames with the same poses.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.geometry import TableFrame, TablePose, demonstrations_in_table_frame
from costmap_learning.query.answer import (
    Box,
    Component,
    CostmapAnswer,
    IgnoredObject,
    Orientation,
    PoseExclusion,
    Step,
)
from costmap_learning.query.placements import Placements, parse_placed

if TYPE_CHECKING:
    from costmap_learning.config import Config
    from costmap_learning.model.records import Item
    from costmap_learning.query.table_setting import TableSetting

__all__ = [
    "TableFramePlacements",
    "TableFrameSource",
    "answer_in_map",
    "inverse",
    "map_placements",
    "open_in_table_frame",
    "setting_in_map",
]


_MEMO_ENTRIES = 4096
"""Answers turned into the map that :class:`TableFramePlacements` keeps (then it starts afresh)."""


_MEMO_CHARS = 512
"""Longest request (its strings' characters) whose answer :class:`TableFramePlacements` memoises."""


def _short(key: tuple[Any, ...]) -> bool:
    """Whether a request key is hashable and its strings short enough to memoise."""
    object_type, objects, kwargs, _ = key
    if not isinstance(object_type, str):
        return False
    chars = len(object_type) + sum(len(p.object_type) for p in objects)
    for _, value in kwargs:
        if isinstance(value, str):
            chars += len(value)
        elif not (value is None or isinstance(value, (bool, int, float))):
            return False
    return chars <= _MEMO_CHARS


def inverse(pose: TablePose) -> TablePose:
    """The map's pose in the frame of a table at ``pose``: ``inverse(p).then(p)`` is the identity."""
    x, y = (float(v) for v in pose.map2table_xy([0.0, 0.0]))
    return TablePose(x, y, float(pose.map2table_yaw(0.0)))


@dataclass(frozen=True, eq=False)
class _InMap:
    """An exclusion defined in the table frame, asked with map poses."""

    inner: PoseExclusion
    pose: TablePose

    def blocked(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        return self.inner.blocked(self.pose.map2table_poses(poses))

    @property
    def yaw_matters(self) -> bool:
        """The inner exclusion's: turning the poses into the table's frame does not change it."""
        return bool(getattr(self.inner, "yaw_matters", True))


def _ignored_in_map(ignored: IgnoredObject, pose: TablePose) -> IgnoredObject:
    x, y = (float(v) for v in pose.table2map_xy([ignored.x, ignored.y]))
    return IgnoredObject(ignored.object_type, x, y, ignored.reason)


def _wrapped(yaw: float) -> float:
    """``yaw`` in (-pi, pi], as :meth:`TablePose.table2map_yaw` wraps it."""
    w = math.remainder(yaw, 2.0 * math.pi)
    return math.pi if w <= -math.pi else w


def _component_in_map(c: Component, cos: float, sin: float, pose: TablePose) -> Component:
    """One component turned by R(yaw) = [[cos, -sin], [sin, cos]] and moved to the pose: plain floats, 2 x 2."""
    x, y = c.mean
    mx, my = cos * x - sin * y + pose.x, sin * x + cos * y + pose.y
    (a, b), (e, d) = c.covariance
    # R C: then (R C) R^T.
    r00, r01 = cos * a - sin * e, cos * b - sin * d
    r10, r11 = sin * a + cos * e, sin * b + cos * d
    c00, c01 = r00 * cos - r01 * sin, r00 * sin + r01 * cos
    c10, c11 = r10 * cos - r11 * sin, r10 * sin + r11 * cos
    half_w, half_h = 3.0 * math.sqrt(max(c00, 0.0)), 3.0 * math.sqrt(max(c11, 0.0))
    return Component(
        c.index,
        (mx, my),
        ((c00, c01), (c10, c11)),
        c.weight,
        Box(mx - half_w, my - half_h, 2.0 * half_w, 2.0 * half_h),
        Orientation(_wrapped(c.orientation.mean + pose.yaw), c.orientation.variance),
    )


def answer_in_map(answer: CostmapAnswer, pose: TablePose) -> CostmapAnswer:
    """A destination answer given in the frame of a table at ``pose``, in the map frame.

    Parameters
    ----------
    answer : CostmapAnswer
        In the table's frame. A storage answer is returned as it is.
    pose : TablePose
        The table's current pose in the map.

    Notes
    -----
    Means, covariances (R C R^T), orientation means and the axis-aligned 3-sigma boxes of the turned
    covariances are computed with floats (a query's few components do not pay numpy's per-call cost); the
    exclusion turns map poses into the table's frame before its own test.
    """
    if answer.step is Step.STORAGE or pose.is_identity:
        return answer
    cos, sin = math.cos(pose.yaw), math.sin(pose.yaw)
    return CostmapAnswer(
        object_type=answer.object_type,
        group=answer.group,
        step=answer.step,
        components=tuple(_component_in_map(c, cos, sin, pose) for c in answer.components),
        relations=answer.relations,
        ignored=tuple(_ignored_in_map(i, pose) for i in answer.ignored),
        model_version=answer.model_version,
        dropped=answer.dropped,
        exclusion=None if answer.exclusion is None else _InMap(answer.exclusion, pose),
    )


def setting_in_map(setting: TableSetting, pose: TablePose) -> TableSetting:
    """A demo's table setting (:func:`~costmap_learning.query.table_setting.set_table`) made in the frame of a
    table at ``pose``, with every placed pose in the map."""
    if pose.is_identity:
        return setting
    steps = []
    for s in setting.steps:
        x, y = (float(v) for v in pose.table2map_xy([s.x, s.y]))
        steps.append(dataclasses.replace(s, x=x, y=y, yaw=float(pose.table2map_yaw(s.yaw))))
    return dataclasses.replace(setting, steps=tuple(steps))


class TableFramePlacements:
    """The query API of a model learned in its tables' frames, answering in the map frame.

    Parameters
    ----------
    placements : Placements
        Over a model fitted on demonstrations in the tables' frames
        (:func:`~costmap_learning.geometry.demonstrations_in_table_frame`).
    poses : mapping of str to TablePose
        Each table's current pose in the map, by the table name the groups carry. A table without one is
        answered in the model's own frame (the identity).
    follow : mapping of str to callable, optional
        Tables whose current pose is read anew for every query: ``follow[name]()`` returns it (e.g.
        :meth:`costmap_learning.adapters.ros.table_frame.TfTablePose.pose`); it takes precedence over ``poses``.
    model_frames : mapping of str to TablePose, optional
        Where a table's frame lies in the model's frame, for a model *not* learned in that table's frame: a
        model of map coordinates has its table at the rectangle of its placements, so that a followed pose
        moves the answers by how far the table moved from there. The identity (a model in the table's
        frame) when not given.

    Notes
    -----
    :meth:`costmap` takes placed objects in the map frame and answers in the map frame; :meth:`in_table`
    answers the same request in the table's frame, which does not depend on where the table stands. The
    names that need no frame (:meth:`resolve_group`, :meth:`resolve_item`, :meth:`matching_groups`,
    :meth:`symbolic_location`, :attr:`model`, :attr:`vocabulary`) are the wrapped :class:`Placements`'.
    """

    def __init__(
        self,
        placements: Placements,
        poses: Mapping[str, TablePose],
        *,
        follow: Mapping[str, Callable[[], TablePose]] | None = None,
        model_frames: Mapping[str, TablePose] | None = None,
    ) -> None:
        self.placements: Placements = placements
        self.poses: dict[str, TablePose] = dict(poses)
        self.follow: dict[str, Callable[[], TablePose]] = dict(follow or {})
        self.model_frames: dict[str, TablePose] = dict(model_frames or {})
        self._memo: dict[tuple[Any, ...], CostmapAnswer] = {}

    # -- what needs no frame -------------------------------------------------------------------------------

    @property
    def model(self) -> Any:
        """The wrapped model (:class:`~costmap_learning.model.records.PlacementModel`)."""
        return self.placements.model

    @property
    def vocabulary(self) -> Any:
        """The wrapped vocabulary (:class:`~costmap_learning.query.vocabulary.Vocabulary`)."""
        return self.placements.vocabulary

    def resolve_group(self, *, kitchen: str = "", human: str = "", table: str = "", context: str = "") -> GroupKey:
        """See :meth:`Placements.resolve_group`."""
        return self.placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)

    def resolve_item(self, key: GroupKey, object_type: str) -> Item:
        """See :meth:`Placements.resolve_item`."""
        return self.placements.resolve_item(key, object_type)

    def matching_groups(
        self, *, kitchen: str = "", human: str = "", table: str = "", context: str = ""
    ) -> list[GroupKey]:
        """See :meth:`Placements.matching_groups`."""
        return self.placements.matching_groups(kitchen=kitchen, human=human, table=table, context=context)

    def symbolic_location(self, object_type: str, **kwargs: Any) -> str:
        """See :meth:`Placements.symbolic_location`: a name, the same in every frame."""
        return self.placements.symbolic_location(object_type, **kwargs)

    # -- frames ----------------------------------------------------------------------------------------------

    def table_pose(self, table: str) -> TablePose:
        """The model's frame in the map for table ``table`` now: its current pose after its model frame."""
        follow = self.follow.get(table)
        current = follow() if follow is not None else self.poses.get(table)
        if current is None:
            return TablePose()
        model_frame = self.model_frames.get(table)
        return current if model_frame is None else current.then(inverse(model_frame))

    def pose_of(self, table: str = "", **names: str) -> TablePose:
        """The current pose of the model's frame for the table a request names (resolved as any query's group)."""
        key = self.placements.resolve_group(table=table, **names)
        return self.table_pose(key[2])

    def table_in_map(self, key: GroupKey) -> TableFrame:
        """The top a group's objects stay on (:meth:`Placements.table_of`), where it stands in the map now."""
        top = self.placements.table_of(key)
        return top.moved_to(self.table_pose(key[2]).then(top.pose))

    def moved(self, table: str, pose: TablePose) -> TableFramePlacements:
        """The same model, with ``table`` at ``pose`` (e.g. read from tf)."""
        follow = {k: v for k, v in self.follow.items() if k != table}
        return TableFramePlacements(
            self.placements, {**self.poses, table: pose}, follow=follow, model_frames=self.model_frames
        )

    # -- answers -----------------------------------------------------------------------------------------------

    def in_table(
        self, object_type: str, *, placed: Iterable[Any] | None = None, pose: TablePose | None = None, **kwargs: Any
    ) -> CostmapAnswer:
        """The answer in the table's frame; ``placed`` in the map, for the table at ``pose`` (default: its current)."""
        names = {k: kwargs[k] for k in ("kitchen", "human", "table", "context") if k in kwargs}
        where = pose if pose is not None else self.pose_of(**names)
        objects = parse_placed(placed, max_abs_coordinate=self.placements.max_abs_coordinate)
        if where.is_identity:
            return self.placements.costmap(object_type, placed=objects, **kwargs)
        local = []
        for p in objects:
            x, y = (float(v) for v in where.map2table_xy([p.x, p.y]))
            local.append((p.object_type, x, y))
        return self.placements.costmap(object_type, placed=local, **kwargs)

    def costmap(self, object_type: str, *, placed: Iterable[Any] | None = None, **kwargs: Any) -> CostmapAnswer:
        """Like :meth:`Placements.costmap`, with ``placed`` and the answer in the map frame."""
        names = {k: kwargs[k] for k in ("kitchen", "human", "table", "context") if k in kwargs}
        pose = self.pose_of(**names)
        objects = parse_placed(placed, max_abs_coordinate=self.placements.max_abs_coordinate)
        # The wrapped model never changes: an answer is memoised by its request and the table's pose, as
        # Placements memoises its own (short names only, so distinct long names do not accumulate).
        key = (object_type, objects, tuple(sorted(kwargs.items())), pose)
        short = _short(key)
        if short:
            hit = self._memo.get(key)
            if hit is not None:
                return hit
        answer = answer_in_map(self.in_table(object_type, placed=objects, pose=pose, **kwargs), pose)
        if short:
            if len(self._memo) >= _MEMO_ENTRIES:
                self._memo.clear()
            self._memo[key] = answer
        return answer

    def set_table(self, *, seed: int = 0, **names: str) -> TableSetting:
        """The demo (:func:`~costmap_learning.query.table_setting.set_table`) set in the table's frame, in the map."""
        from costmap_learning.query.table_setting import set_table

        key = self.placements.resolve_group(**names)
        setting = set_table(self.placements, kitchen=key[0], human=key[1], table=key[2], context=key[3], seed=seed)
        return setting_in_map(setting, self.table_pose(key[2]))


def map_placements(placements: Placements, config: Config) -> TableFramePlacements:
    """The query API the adapters serve: ``placements`` answered in the map at each configured table's pose.

    ``placements`` must be over a model fitted with ``config``'s tables (the cache and the store paths do
    that); without configured tables every answer is the model's own (the map frame).
    """
    return TableFramePlacements(placements, config.table_poses())


# -- data in: a store whose rows come in the tables' frames ---------------------------------------------------


class TableFrameSource:
    """A demonstration store whose :meth:`load` and :meth:`snapshot` give the rows in their tables' frames.

    For fits that read a store themselves (the node's live model, also in its worker process): every other
    member is the wrapped store's.

    Parameters
    ----------
    store : DemonstrationStore
        Read only; writes go to the store itself.
    poses : mapping of str to TablePose
        Each table's pose in the map while it was demonstrated on (:meth:`Config.table_poses`).
    """

    def __init__(self, store: Any, poses: Mapping[str, TablePose]) -> None:
        self.store = store
        self.poses: dict[str, TablePose] = dict(poses)

    def load(self, groups: Iterable[GroupKey] | None = None) -> Demonstrations:
        """The rows of the given groups (all when None), destinations in their tables' frames."""
        return demonstrations_in_table_frame(self.store.load(groups), self.poses)

    def snapshot(self, groups: Iterable[GroupKey] | None = None, *, minimum_sample_size: int = 10) -> Any:
        """The store's snapshot with its demonstrations in their tables' frames."""
        snap = self.store.snapshot(groups, minimum_sample_size=minimum_sample_size)
        return dataclasses.replace(snap, demonstrations=demonstrations_in_table_frame(snap.demonstrations, self.poses))

    def revision(self) -> int:
        """The wrapped store's revision."""
        return int(self.store.revision())

    def content_version(self) -> str:
        """The wrapped store's content version."""
        return str(self.store.content_version())

    def groups_changed_since(self, revision: int) -> set[GroupKey]:
        """The wrapped store's groups with rows after ``revision``."""
        return set(self.store.groups_changed_since(revision))

    def __getattr__(self, name: str) -> Any:
        if name in ("store", "poses"):  # not set yet (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.store, name)


def open_in_table_frame(opener: Callable[[], Any], poses: Mapping[str, TablePose]) -> TableFrameSource:
    """``TableFrameSource(opener(), poses)``: a picklable opener (with :func:`functools.partial`) for workers."""
    return TableFrameSource(opener(), poses)
