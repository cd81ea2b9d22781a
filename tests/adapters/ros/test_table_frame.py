"""The table's pose from tf: Debian's static_transform_publisher on a real roscore, read with tf2_ros."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.adapters.ros.table_frame import yaw_of_quaternion
from costmap_learning.geometry import TablePose
from costmap_learning.query import Placements
from costmap_learning.query.table_frame import TableFramePlacements

PUBLISHER = Path("/usr/lib/tf2_ros/static_transform_publisher")

READER = """
import json, sys
import rospy
from costmap_learning.adapters.ros.table_frame import TfTablePose
from costmap_learning.errors import QueryError
rospy.init_node("table_frame_reader", anonymous=True, disable_signals=True)
reader = TfTablePose(sys.argv[1], "map", timeout=float(sys.argv[2]))
try:
    pose = reader.pose()
    print(json.dumps({"x": pose.x, "y": pose.y, "yaw": pose.yaw}))
except QueryError as exc:
    print(json.dumps({"error": str(exc)}))
"""


def test_yaw_of_quaternion_by_hand() -> None:
    half = 0.35
    assert math.isclose(yaw_of_quaternion(0.0, 0.0, math.sin(half), math.cos(half)), 0.7)
    assert math.isclose(yaw_of_quaternion(0.0, 0.0, 1.0, 0.0), math.pi)
    assert yaw_of_quaternion(0.0, 0.0, 0.0, 1.0) == 0.0


def _read(env: dict[str, str], frame: str, timeout: float) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", READER, frame, str(timeout)], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr[-2000:]
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_the_table_pose_comes_from_tf_and_the_answer_follows_it(
    roscore: dict[str, str], stop_process: Callable[[subprocess.Popen[bytes]], None], bundled_placements: Placements
) -> None:
    if not PUBLISHER.is_file():
        pytest.skip(f"{PUBLISHER} not found; install Debian's python3-tf2-ros / tf2-ros packages")
    # static_transform_publisher x y z yaw pitch roll frame_id child_frame_id
    publisher = subprocess.Popen(
        [str(PUBLISHER), "0.4", "-0.3", "0.72", "1.2", "0", "0", "map", "island_table"],
        env=roscore,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        pose = _read(roscore, "island_table", 10.0)
        assert pose.keys() == {"x", "y", "yaw"}, pose
        assert math.isclose(float(pose["x"]), 0.4, abs_tol=1e-9)  # type: ignore[arg-type]
        assert math.isclose(float(pose["y"]), -0.3, abs_tol=1e-9)  # type: ignore[arg-type]
        assert math.isclose(float(pose["yaw"]), 1.2, abs_tol=1e-9)  # type: ignore[arg-type]
        missing = _read(roscore, "no_such_table", 0.5)
        assert "no tf transform from 'map' to the table frame 'no_such_table'" in str(missing["error"])
    finally:
        stop_process(publisher)
    # The answer for the table at tf's pose: the model's (table-frame) means, turned and moved by it.
    current = TablePose(float(pose["x"]), float(pose["y"]), float(pose["yaw"]))  # type: ignore[arg-type]
    key = next(iter(bundled_placements.model.groups))
    names = {"kitchen": key[0], "human": key[1], "table": key[2], "context": key[3]}
    served = TableFramePlacements(bundled_placements, {key[2]: current})
    local = bundled_placements.costmap("BOWL", **names)
    in_map = served.costmap("BOWL", **names)
    for a, b in zip(local.components, in_map.components, strict=True):
        np.testing.assert_allclose(current.table2map_xy(a.mean), b.mean, atol=1e-9)
        assert abs(math.remainder(a.orientation.mean + 1.2 - b.orientation.mean, 2 * math.pi)) < 1e-9
