"""The table's current pose in the map, read from tf (tf2_ros from Debian's python3-tf2-ros).

A node whose ``~table_frame`` is set answers for the table where tf says it is now: it looks up the transform
``map_frame`` → ``table_frame`` and hands it to
:class:`~costmap_learning.query.table_frame.TableFramePlacements` as a
:class:`~costmap_learning.geometry.TablePose` (x, y and the yaw about z; the table is taken to lie flat).
"""

from __future__ import annotations

import math
from typing import Any

from costmap_learning.errors import QueryError
from costmap_learning.geometry import TablePose

__all__ = ["TfTablePose", "yaw_of_quaternion"]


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
