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
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from costmap_learning.geometry import TablePose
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

__all__ = ["TableFramePlacements", "answer_in_map"]


@dataclass(frozen=True, eq=False)
class _InMap:
    """An exclusion defined in the table frame, asked with map poses."""

    inner: PoseExclusion
    pose: TablePose

    def blocked(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        return self.inner.blocked(self.pose.map2table_poses(poses))


def _ignored_in_map(ignored: IgnoredObject, pose: TablePose) -> IgnoredObject:
    x, y = (float(v) for v in pose.table2map_xy([ignored.x, ignored.y]))
    return IgnoredObject(ignored.object_type, x, y, ignored.reason)


def answer_in_map(answer: CostmapAnswer, pose: TablePose) -> CostmapAnswer:
    """A destination answer given in the frame of a table at ``pose``, in the map frame.

    Parameters
    ----------
    answer : CostmapAnswer
        In the table's frame. A storage answer is returned as it is.
    pose : TablePose
        The table's current pose in the map.
    """
    if answer.step is Step.STORAGE or pose.is_identity:
        return answer
    components = []
    for c in answer.components:
        mean = pose.table2map_xy(np.asarray(c.mean))
        cov = pose.table2map_covariance(np.asarray(c.covariance))
        half_w = 3.0 * math.sqrt(float(cov[0, 0]))
        half_h = 3.0 * math.sqrt(float(cov[1, 1]))
        mx, my = float(mean[0]), float(mean[1])
        components.append(
            Component(
                c.index,
                (mx, my),
                ((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
                c.weight,
                Box(mx - half_w, my - half_h, 2.0 * half_w, 2.0 * half_h),
                Orientation(float(pose.table2map_yaw(c.orientation.mean)), c.orientation.variance),
            )
        )
    return CostmapAnswer(
        object_type=answer.object_type,
        group=answer.group,
        step=answer.step,
        components=tuple(components),
        relations=answer.relations,
        ignored=tuple(_ignored_in_map(i, pose) for i in answer.ignored),
        model_version=answer.model_version,
        dropped=answer.dropped,
        exclusion=None if answer.exclusion is None else _InMap(answer.exclusion, pose),
    )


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

    Notes
    -----
    :meth:`costmap` takes placed objects in the map frame and answers in the map frame; :meth:`in_table`
    answers the same request in the table's frame, which does not depend on where the table stands.
    """

    def __init__(self, placements: Placements, poses: Mapping[str, TablePose]) -> None:
        self.placements: Placements = placements
        self.poses: dict[str, TablePose] = dict(poses)

    def pose_of(self, table: str = "", **names: str) -> TablePose:
        """The current pose of the table a request names (resolved as any query's group)."""
        key = self.placements.resolve_group(table=table, **names)
        return self.poses.get(key[2], TablePose())

    def moved(self, table: str, pose: TablePose) -> TableFramePlacements:
        """The same model, with ``table`` at ``pose`` (e.g. read from tf)."""
        return TableFramePlacements(self.placements, {**self.poses, table: pose})

    def in_table(
        self, object_type: str, *, placed: Iterable[Any] | None = None, pose: TablePose | None = None, **kwargs: Any
    ) -> CostmapAnswer:
        """The answer in the table's frame; ``placed`` in the map, for the table at ``pose`` (default: its current)."""
        names = {k: kwargs[k] for k in ("kitchen", "human", "table", "context") if k in kwargs}
        where = pose if pose is not None else self.pose_of(**names)
        objects = parse_placed(placed, max_abs_coordinate=self.placements.max_abs_coordinate)
        local = []
        for p in objects:
            x, y = (float(v) for v in where.map2table_xy([p.x, p.y]))
            local.append((p.object_type, x, y))
        return self.placements.costmap(object_type, placed=local, **kwargs)

    def costmap(self, object_type: str, *, placed: Iterable[Any] | None = None, **kwargs: Any) -> CostmapAnswer:
        """Like :meth:`Placements.costmap`, with ``placed`` and the answer in the map frame."""
        names = {k: kwargs[k] for k in ("kitchen", "human", "table", "context") if k in kwargs}
        pose = self.pose_of(**names)
        return answer_in_map(self.in_table(object_type, placed=placed, pose=pose, **kwargs), pose)
