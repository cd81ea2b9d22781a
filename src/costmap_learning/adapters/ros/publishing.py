"""What the node publishes for rviz: the last costmap answer as a cost grid, and poses sampled from it.

``~costmap_grid`` (nav_msgs/OccupancyGrid) uses ROS cost semantics, as rviz's "costmap" colour scheme and
costmap_2d read them:

- ``0`` the best place (the cell of highest density), rising linearly to
- ``100`` no support: no returned component's 3-sigma box holds the cell's centre (or its density
  rounds to 0);
- ``-1`` outside the table: not part of where the object can go.

For a destination answer the grid covers the table's rectangle (``[table]`` of the config, default the
IslandArea of the real data) and any part of the answer's boxes beyond it; the cells whose centre lies on
the table carry costs, the others -1. A storage answer is not on the table: its grid covers the answer's
boxes, and every cell carries a cost. Cost = 100 - round(100 v), where v is the mixture density at the cell's
centre divided by the largest such density over the costed cells. Rows run along +y and columns along +x,
starting at ``info.origin`` (the grid's corner at minimum x and y), as OccupancyGrid prescribes.

``~samples`` (visualization_msgs/MarkerArray) holds arrows at poses sampled from the answer (seed 0). Both
topics are latched, so a new subscriber gets the last answer, and are only built while someone listens.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import numpy.typing as npt
import rospy
from geometry_msgs.msg import Point

from costmap_learning.config import TableRect
from costmap_learning.errors import CostmapLearningError, QueryError
from costmap_learning.query import CostmapAnswer, Step

__all__ = ["MAX_PUBLISHED_CELLS", "AnswerPublisher", "CostGrid", "cost_grid"]

MAX_PUBLISHED_CELLS = 4_000_000
"""Largest grid the node publishes; a finer one is skipped with a warning."""

NO_SUPPORT = 100
OUTSIDE = -1


class CostGrid:
    """A cost grid: corner at minimum x and y, resolution, and int8 costs of shape (rows, columns)."""

    __slots__ = ("bottom_left", "costs", "resolution")

    def __init__(self, bottom_left: tuple[float, float], resolution: float, costs: npt.NDArray[np.int8]) -> None:
        self.bottom_left = bottom_left
        self.resolution = resolution
        self.costs = costs


def cost_grid(answer: CostmapAnswer, table: TableRect, resolution: float) -> CostGrid:
    """The answer as ROS costs on a grid covering the table (destination answers) or the boxes (storage).

    Parameters
    ----------
    answer : CostmapAnswer
    table : TableRect
        The destination table, map frame.
    resolution : float
        Cell edge, metres.

    Returns
    -------
    CostGrid
        ``costs[row, col]`` covers x in [x0 + col r, x0 + (col + 1) r), y in [y0 + row r, y0 + (row + 1) r);
        values 0 (best) .. 100 (no support), -1 (outside the table); see the module docstring.

    Raises
    ------
    QueryError
        When the grid would exceed :data:`MAX_PUBLISHED_CELLS`.
    """
    comps = answer.components
    boxes = np.array([(c.box.x, c.box.y, c.box.x + c.box.width, c.box.y + c.box.height) for c in comps])
    storage = answer.step is Step.STORAGE
    x0, y0 = float(boxes[:, 0].min()), float(boxes[:, 1].min())
    x1, y1 = float(boxes[:, 2].max()), float(boxes[:, 3].max())
    if not storage:
        x0, y0, x1, y1 = min(x0, table.x_min), min(y0, table.y_min), max(x1, table.x_max), max(y1, table.y_max)
    columns = max(1, math.ceil((x1 - x0) / resolution - 1e-9))
    rows = max(1, math.ceil((y1 - y0) / resolution - 1e-9))
    if columns * rows > MAX_PUBLISHED_CELLS:
        raise QueryError(
            f"a {resolution:g} m grid over {x1 - x0:.2f} x {y1 - y0:.2f} m has {columns * rows} cells, more than "
            f"{MAX_PUBLISHED_CELLS}; set ~grid_resolution coarser"
        )
    xs = x0 + (np.arange(columns) + 0.5) * resolution
    ys = y0 + (np.arange(rows) + 0.5) * resolution
    in_box = np.zeros((rows, columns), dtype=bool)
    log_terms = []
    for c, (bx0, by0, bx1, by1) in zip(comps, boxes, strict=True):
        cov = np.array(c.covariance)
        inv = np.linalg.inv(cov)
        dx = (xs - c.mean[0])[None, :]
        dy = (ys - c.mean[1])[:, None]
        q = inv[0, 0] * dx * dx + (inv[0, 1] + inv[1, 0]) * dx * dy + inv[1, 1] * dy * dy
        log_norm = math.log(max(c.weight, 1e-300)) - 0.5 * math.log(float(np.linalg.det(cov)))
        log_terms.append(log_norm - 0.5 * q)
        in_box |= ((ys >= by0) & (ys <= by1))[:, None] & ((xs >= bx0) & (xs <= bx1))[None, :]
    if storage:
        costed = np.ones((rows, columns), dtype=bool)
    else:
        on_x = (xs >= table.x_min) & (xs <= table.x_max)
        on_y = (ys >= table.y_min) & (ys <= table.y_max)
        costed = on_y[:, None] & on_x[None, :]
    supported = in_box & costed
    costs = np.full((rows, columns), OUTSIDE, dtype=np.int8)
    costs[costed] = NO_SUPPORT
    if supported.any():
        stacked = np.stack(log_terms)
        shift = float(stacked[:, supported].max())  # the best costed cell gets density 1 after the shift
        density = np.exp(stacked - shift).sum(axis=0)
        density /= density[supported].max()
        costs[supported] = (NO_SUPPORT - np.rint(NO_SUPPORT * density[supported])).astype(np.int8)
    return CostGrid((x0, y0), float(resolution), costs)


class AnswerPublisher:
    """Publishes the latest costmap answer from a background thread, only while someone listens.

    Building the messages never delays a service response: :meth:`offer` only stores the answer and, when
    a topic has a subscriber that has not seen it, wakes the thread.
    """

    def __init__(self, frame_id: str, resolution: float, samples: int, table: TableRect) -> None:
        from nav_msgs.msg import OccupancyGrid
        from visualization_msgs.msg import MarkerArray

        self.frame_id = frame_id
        self.resolution = resolution
        self.samples = samples
        self.table = table
        self._latest: CostmapAnswer | None = None
        self._pending = False
        self._condition = threading.Condition()
        # The answer each topic last carried; its latch already serves that one to new subscribers.
        self._sent: dict[str, CostmapAnswer | None] = {"grid": None, "markers": None}
        listener = _Resend(self)
        self._grid = rospy.Publisher(
            "~costmap_grid", OccupancyGrid, queue_size=1, latch=True, subscriber_listener=listener
        )
        self._markers = rospy.Publisher("~samples", MarkerArray, queue_size=1, latch=True, subscriber_listener=listener)
        self._thread = threading.Thread(target=self._run, name="costmap_learning_publisher", daemon=True)
        self._thread.start()

    def _topics(self) -> dict[str, Any]:
        return {"grid": self._grid, "markers": self._markers if self.samples > 0 else None}

    def _due(self) -> list[str]:
        """Topics with a subscriber that have not carried the latest answer yet."""
        return [
            name
            for name, publisher in self._topics().items()
            if publisher is not None
            and self._latest is not None
            and self._sent[name] is not self._latest
            and publisher.get_num_connections() > 0
        ]

    def offer(self, answer: CostmapAnswer | None = None) -> None:
        """Keep ``answer`` (``None``: a subscriber joined) and wake the publisher if a topic needs it."""
        if answer is not None:
            self._latest = answer
        # Without a subscriber (the usual case) a request pays for two counts, not for the lock.
        if not any(p is not None and p.get_num_connections() > 0 for p in self._topics().values()):
            return
        with self._condition:
            if self._due():
                self._pending = True
                self._condition.notify()

    def _run(self) -> None:
        while not rospy.is_shutdown():
            with self._condition:
                while not self._pending:
                    self._condition.wait(timeout=1.0)
                    if rospy.is_shutdown():
                        return
                self._pending = False
                answer, due = self._latest, self._due()
            if answer is None:
                continue
            try:
                if "grid" in due:
                    self._grid.publish(self.grid_message(answer))
                if "markers" in due:
                    self._markers.publish(self.marker_message(answer))
            except (CostmapLearningError, rospy.ROSException) as err:
                rospy.logwarn("could not publish the last costmap: %s", err)
            with self._condition:
                for name in due:
                    self._sent[name] = answer

    def grid_message(self, answer: CostmapAnswer) -> Any:
        """The answer as a nav_msgs/OccupancyGrid of :func:`cost_grid` costs."""
        from nav_msgs.msg import OccupancyGrid

        grid = cost_grid(answer, self.table, self.resolution)
        message = OccupancyGrid()
        message.header.stamp = rospy.Time.now()
        message.header.frame_id = self.frame_id
        message.info.map_load_time = message.header.stamp
        message.info.resolution = grid.resolution
        message.info.height, message.info.width = grid.costs.shape
        message.info.origin.position = Point(grid.bottom_left[0], grid.bottom_left[1], 0.0)
        message.info.origin.orientation.w = 1.0
        message.data = grid.costs.ravel().tolist()
        return message

    def marker_message(self, answer: CostmapAnswer) -> Any:
        """Arrows at ``samples`` poses drawn from the answer (seed 0), after a DELETEALL."""
        from visualization_msgs.msg import Marker, MarkerArray

        stamp = rospy.Time.now()
        markers = [Marker(action=Marker.DELETEALL)]
        for i, (x, y, yaw) in enumerate(answer.sample(self.samples, seed=0)):
            marker = Marker(type=Marker.ARROW, action=Marker.ADD, id=i, ns=f"costmap_learning/{answer.object_type}")
            marker.header.stamp = stamp
            marker.header.frame_id = self.frame_id
            marker.pose.position = Point(float(x), float(y), 0.0)
            marker.pose.orientation.z = math.sin(float(yaw) / 2.0)
            marker.pose.orientation.w = math.cos(float(yaw) / 2.0)
            marker.scale.x, marker.scale.y, marker.scale.z = 0.08, 0.01, 0.01
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.1, 0.4, 0.9, 0.8
            markers.append(marker)
        return MarkerArray(markers=markers)


class _Resend(rospy.SubscribeListener):  # type: ignore[misc]
    def __init__(self, publisher: AnswerPublisher) -> None:
        self.publisher = publisher

    def peer_subscribe(self, topic_name: str, topic_publish: Any, peer_publish: Any) -> None:
        self.publisher.offer()
