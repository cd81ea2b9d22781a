"""The table's current pose in the map, read from tf (tf2_ros from Debian's python3-tf2-ros).

A node whose ``~table_frame`` is set answers for the table where tf says it is now: it looks up the transform
``map_frame`` → ``table_frame`` and hands it to
:class:`~costmap_learning.query.table_frame.TableFramePlacements` as a
:class:`~costmap_learning.geometry.TablePose` (x, y and the yaw about z; the table is taken to lie flat).

:func:`follower` decides, once at start-up, which table ``~table_frame`` follows; :class:`TableFollower` wraps
every served :class:`~costmap_learning.query.Placements` (also each one a live model swaps in) so that it
answers in the map.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from costmap_learning.adapters.ros.parameters import NodeParams
from costmap_learning.config import Config, TableRect
from costmap_learning.errors import ConfigError, QueryError
from costmap_learning.geometry import TableFrame, TablePose
from costmap_learning.query import Placements
from costmap_learning.query.table_frame import TableFramePlacements

__all__ = ["TableFollower", "TfTablePose", "bounding_rect", "follower", "placements_rectangle", "yaw_of_quaternion"]

logger = logging.getLogger(__name__)


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The rotation about z of a unit quaternion (x, y, z, w), radians in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class TfTablePose:
    """Reads a table frame's pose in the map from tf.

    Parameters
    ----------
    table_frame : str
        The tf frame of the table (its origin the centre of its top, x along its length).
    map_frame : str
        The frame answers are given in; ``"map"`` by default.
    timeout : float
        Seconds a lookup may wait for the transform.

    Notes
    -----
    Needs an initialised rospy node. The listener is created once and buffers the transforms it hears.
    """

    def __init__(self, table_frame: str, map_frame: str = "map", timeout: float = 1.0) -> None:
        import rospy
        import tf2_ros

        self.table_frame: str = table_frame
        self.map_frame: str = map_frame
        self.timeout: float = float(timeout)
        self._rospy: Any = rospy
        self._tf2: Any = tf2_ros
        self._buffer: Any = tf2_ros.Buffer()
        self._listener: Any = tf2_ros.TransformListener(self._buffer)

    def pose(self) -> TablePose:
        """The table's latest pose in the map.

        Raises
        ------
        QueryError
            If tf has no transform between the two frames within the timeout.
        """
        try:
            stamped = self._buffer.lookup_transform(
                self.map_frame, self.table_frame, self._rospy.Time(0), self._rospy.Duration(self.timeout)
            )
        except (self._tf2.LookupException, self._tf2.ConnectivityException, self._tf2.ExtrapolationException) as exc:
            raise QueryError(
                f"no tf transform from {self.map_frame!r} to the table frame {self.table_frame!r} within "
                f"{self.timeout} s ({exc}); is the table's frame published (e.g. by a static_transform_publisher)?"
            ) from exc
        t = stamped.transform.translation
        q = stamped.transform.rotation
        return TablePose(float(t.x), float(t.y), yaw_of_quaternion(q.x, q.y, q.z, q.w))


class TableFollower:
    """Turns the served :class:`Placements` (in the tables' frames) into answers in the map.

    Each configured table (``[tables.NAME]``) is answered at its configured pose. With ``~table_frame`` one
    table is followed instead: its pose is looked up in tf for every query (a lookup of the latest
    transform in the listener's buffer, no waiting while tf has it), so an answer is always for where the
    table is at that moment. A followed table without a configured pose was learned in the map frame; its
    frame there is taken to be the rectangle of its placements (centre, yaw 0), and the answers move by how
    far tf says the table moved from there.

    Parameters
    ----------
    config : Config
    tf_pose : callable, optional
        The followed table's current pose in the map (``TfTablePose.pose``).
    table : str
        The name (``table_name``) of the followed table.
    """

    def __init__(self, config: Config, tf_pose: Callable[[], TablePose] | None = None, table: str = "") -> None:
        self.poses = config.table_poses()
        self.tf_pose = tf_pose
        self.table = table

    @property
    def active(self) -> bool:
        """Whether answers need turning at all (a configured pose or a followed table)."""
        return bool(self.poses) or self.tf_pose is not None

    def wrap(self, placements: Placements) -> TableFramePlacements:
        """``placements`` answering in the map, for the tables' current poses."""
        follow = {self.table: self.tf_pose} if self.tf_pose is not None else {}
        model_frames: dict[str, TablePose] = {}
        if self.tf_pose is not None and self.table not in self.poses:
            model_frames[self.table] = placements_rectangle(placements, self.table).pose
        return TableFramePlacements(placements, self.poses, follow=follow, model_frames=model_frames)


def placements_rectangle(placements: Placements, table: str) -> TableFrame:
    """The axis-aligned rectangle holding every group's top of ``table`` (:meth:`Placements.table_of`)."""
    corners = [placements.table_of(key).corners() for key in placements.model.groups if key[2] == table]
    if not corners:
        raise ConfigError(f"the model has no group on the table {table!r}; its tables are {_tables(placements)}")
    return TableFrame.around(table, np.vstack(corners))


def _tables(placements: Placements) -> list[str]:
    return sorted({key[2] for key in placements.model.groups})


def follower(params: NodeParams, config: Config, placements: Placements) -> TableFollower:
    """The node's :class:`TableFollower`: ``~table_frame`` read from tf, for the one table it can mean.

    Raises
    ------
    ConfigError
        When ``~table_frame`` is set and the table is ambiguous: neither one configured table nor a model
        on one table.
    """
    if params.table_frame is None:
        return TableFollower(config)
    configured = [t.name for t in config.tables]
    tables = _tables(placements)
    if len(configured) == 1:
        table = configured[0]
    elif len(tables) == 1:
        table = tables[0]
    else:
        raise ConfigError(
            f"~table_frame {params.table_frame!r} names one table, but the model has tables {tables} and the "
            f"config configures {configured or 'none'}; configure exactly one [tables.NAME] to follow"
        )
    reader = TfTablePose(params.table_frame, params.frame_id)
    logger.info(
        "following table %s by the tf frame %s in %s, read per query", table, params.table_frame, params.frame_id
    )
    return TableFollower(config, reader.pose, table)


def bounding_rect(top: TableFrame) -> TableRect:
    """The axis-aligned rectangle of the map around a (turned) table top, for the published grid."""
    corners = top.corners()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return TableRect(top.name, float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
