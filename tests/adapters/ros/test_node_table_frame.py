"""The node follows its table through tf (issue 11 §2): ``~table_frame`` on a real roscore.

The node fits one group of the bundled data in the frame of its table (``[tables.rectangular_table]`` of the
config, where the table stood while demonstrated) and reads the table's current pose from tf, published by
Debian's ``static_transform_publisher``. Moving the table in tf moves the answer with it: in the map it is
the table-frame answer at the new pose, and in the table's frame it stays equal (to 1e-9).
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("tf2_ros", reason="tf2_ros is not importable; install Debian's python3-tf2-ros")

from costmap_learning.config import load_config  # noqa: E402
from costmap_learning.demonstrations import DEFAULT_DATA  # noqa: E402
from costmap_learning.geometry import TablePose  # noqa: E402
from costmap_learning.model.cache import load_or_fit  # noqa: E402
from costmap_learning.query import Placements  # noqa: E402
from costmap_learning.srv import GetCostmap, GetCostmapRequest, GetSymbolicLocation  # noqa: E402

PUBLISHER = Path("/usr/lib/tf2_ros/static_transform_publisher")
TABLE = "rectangular_table"
HOME = TablePose(-0.9175, 1.7925, 0.0)  # where the bundled data's table stood
FIRST = TablePose(-0.9175, 1.7925, 0.0)  # tf's first pose: where it was demonstrated
SECOND = TablePose(1.4, -0.6, 1.9)  # then the table is carried away and turned
NAMESPACE = "/followed"
START_TIMEOUT = 180.0

if not PUBLISHER.is_file():
    pytest.skip(f"{PUBLISHER} not found; install Debian's tf2-ros package", allow_module_level=True)


def _publish(env: dict[str, str], pose: TablePose) -> subprocess.Popen[bytes]:
    # static_transform_publisher x y z yaw pitch roll frame_id child_frame_id
    return subprocess.Popen(
        [str(PUBLISHER), repr(pose.x), repr(pose.y), "0.72", repr(pose.yaw), "0", "0", "map", "island_table"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(one group's CSV, the config with the table's pose, the model cache directory)."""
    root = tmp_path_factory.mktemp("followed")
    data = root / "alice.csv"
    with DEFAULT_DATA.open(newline="") as f:
        reader = csv.DictReader(f)
        fields = list(reader.fieldnames or [])
        rows = [r for r in reader if r["human_name"] == "ALICE" and r["context"] == "BREAKFAST"]
    with data.open("w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        writer.writerows(rows)
    config = root / "config.toml"
    config.write_text(
        f"[fit]\nn_jobs = 1\n[tables.{TABLE}]\nx = {HOME.x!r}\ny = {HOME.y!r}\nyaw = 0.0\n"
        "length = 0.805\nwidth = 2.455\n"
    )
    return data, config, root / "cache"


@pytest.fixture(scope="module")
def in_table(scene: tuple[Path, Path, Path]) -> Placements:
    """The Python API over the same fit, in the table's frame (the node's cache entry, made by this fit)."""
    data, config_path, cache = scene
    config = load_config(config_path)
    model, _ = load_or_fit(data, config, cache_dir=cache)
    return Placements(model, tables=config.table_frames())


@pytest.fixture(scope="module")
def node(
    roscore: dict[str, str],
    scene: tuple[Path, Path, Path],
    in_table: Placements,
    stop_process: Callable[[subprocess.Popen[bytes]], None],
    ros_tools: SimpleNamespace,
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[dict[str, Any]]:
    data, config, cache = scene
    publisher = _publish(roscore, FIRST)
    log = tmp_path_factory.mktemp("followed_log") / "node.log"
    command = [
        sys.executable,
        "-m",
        "costmap_learning.adapters.ros.node",
        f"_data:={data}",
        f"_config:={config}",
        f"_cache_dir:={cache}",
        "_table_frame:=island_table",
        f"__ns:={NAMESPACE}",
    ]
    with log.open("wb") as out:
        process = subprocess.Popen(
            command, env=roscore, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    state = {"publisher": publisher, "log": log}
    try:
        ros_tools.wait_for_node(process, log, f"{NAMESPACE}/get_costmap", START_TIMEOUT)
        yield state
    finally:
        stop_process(process)
        stop_process(state["publisher"])


def _ask(otype: str, placed: list[tuple[str, float, float]]) -> Any:
    proxy = rospy.ServiceProxy(f"{NAMESPACE}/get_costmap", GetCostmap)
    request = GetCostmapRequest(
        object_type=otype,
        context="BREAKFAST",
        name="ALICE",
        kitchen="",
        table_id="",
        location="",
        placed_object_types=[t for t, _, _ in placed],
        placed_x_object_positions=[x for _, x, _ in placed],
        placed_y_object_positions=[y for _, _, y in placed],
    )
    return proxy(request)


def _means(response: Any) -> np.ndarray:
    return np.asarray(response.means, dtype=float).reshape(-1, 2)


def _check(response: Any, expected_pose: TablePose, in_table: Placements, otype: str, placed_local: list[Any]) -> None:
    """The node's answer is the table-frame answer at ``expected_pose``: means, covariances, yaws, weights."""
    local = in_table.costmap(otype, placed=placed_local, human="ALICE", context="BREAKFAST")
    means = _means(response)
    assert len(means) == len(local.components) > 0
    covs = np.asarray(response.covs, dtype=float).reshape(-1, 2, 2)
    angles = np.asarray(response.angles, dtype=float).reshape(-1, 2)
    for i, c in enumerate(local.components):
        np.testing.assert_allclose(expected_pose.table2map_xy(c.mean), means[i], atol=1e-9)
        np.testing.assert_allclose(expected_pose.table2map_covariance(np.array(c.covariance)), covs[i], atol=1e-9)
        assert abs(math.remainder(c.orientation.mean + expected_pose.yaw - angles[i, 0], 2 * math.pi)) < 1e-9
        assert math.isclose(c.weight, response.weights[i], abs_tol=1e-9)
    # In the table's frame: the table-frame answer itself, wherever the table is.
    np.testing.assert_allclose(expected_pose.map2table_xy(means), [c.mean for c in local.components], atol=1e-9)


def _in_map(pose: TablePose, placed_local: list[tuple[str, float, float]]) -> list[tuple[str, float, float]]:
    return [(t, *(float(v) for v in pose.table2map_xy([x, y]))) for t, x, y in placed_local]


def test_the_answer_follows_the_table_when_tf_moves_it(
    roscore: dict[str, str],
    node: dict[str, Any],
    in_table: Placements,
    stop_process: Callable[[subprocess.Popen[bytes]], None],
) -> None:
    bowl = in_table.costmap("BOWL", human="ALICE", context="BREAKFAST").components[0].mean
    placed_local = [("BOWL", *bowl)]  # in the table's frame
    _check(_ask("BOWL", []), FIRST, in_table, "BOWL", [])
    _check(_ask("SPOON", _in_map(FIRST, placed_local)), FIRST, in_table, "SPOON", placed_local)
    before = _means(_ask("BOWL", []))

    # Carry the table away: a new static transform of the same frame replaces the old one.
    stop_process(node["publisher"])
    node["publisher"] = _publish(roscore, SECOND)
    deadline = time.monotonic() + 30.0
    while np.allclose(_means(_ask("BOWL", [])), before, atol=1e-6):
        assert time.monotonic() < deadline, "the node's answer did not follow the table within 30 s"
        time.sleep(0.2)
    _check(_ask("BOWL", []), SECOND, in_table, "BOWL", [])
    # The same placed objects, carried with the table: the same answer in the table's frame.
    _check(_ask("SPOON", _in_map(SECOND, placed_local)), SECOND, in_table, "SPOON", placed_local)
    # Symbolic locations need no frame.
    location = rospy.ServiceProxy(f"{NAMESPACE}/get_symbolic_location", GetSymbolicLocation)
    assert location("BOWL", "BREAKFAST", "ALICE", "", "", False).location == "IslandArea"
    assert "following table rectangular_table by the tf frame island_table" in node["log"].read_text(errors="replace")


def test_a_node_learning_from_a_store_learns_in_the_table_frame(
    roscore: dict[str, str],
    scene: tuple[Path, Path, Path],
    stop_process: Callable[[subprocess.Popen[bytes]], None],
    ros_tools: SimpleNamespace,
    tmp_path: Path,
) -> None:
    """The live model (``~store``) reads the rows in the table's frame too, and answers in the map."""
    from costmap_learning.model.cache import load_or_fit_store
    from costmap_learning.store import open_store

    data, _, _ = scene
    turned = TablePose(0.5, 2.5, -2.4)  # the table stood here, turned, while demonstrated (and stands here now)
    config_path = tmp_path / "turned.toml"
    config_path.write_text(
        f"[fit]\nn_jobs = 1\n[tables.{TABLE}]\nx = {turned.x!r}\ny = {turned.y!r}\nyaw = {turned.yaw!r}\n"
        "length = 0.805\nwidth = 2.455\n"
    )
    url = str(tmp_path / "demos.db")
    with open_store(url) as store:
        store.import_csv(data)
    config = load_config(config_path)
    with open_store(url, create=False) as store:
        model, _ = load_or_fit_store(store, config, use_cache=False)
    local = Placements(model, tables=config.table_frames()).costmap("BOWL", human="ALICE", context="BREAKFAST")
    namespace = "/stored"
    log = tmp_path / "node.log"
    command = [
        sys.executable,
        "-m",
        "costmap_learning.adapters.ros.node",
        f"_store:={url}",
        f"_config:={config_path}",
        f"_cache_dir:={tmp_path / 'cache'}",
        f"__ns:={namespace}",
    ]
    with log.open("wb") as out:
        process = subprocess.Popen(
            command, env=roscore, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        ros_tools.wait_for_node(process, log, f"{namespace}/get_costmap", START_TIMEOUT)
        proxy = rospy.ServiceProxy(f"{namespace}/get_costmap", GetCostmap)
        response = proxy(
            GetCostmapRequest(object_type="BOWL", context="BREAKFAST", name="ALICE", kitchen="", table_id="")
        )
        means = _means(response)
        assert len(means) == len(local.components) > 0
        for i, c in enumerate(local.components):
            np.testing.assert_allclose(turned.table2map_xy(c.mean), means[i], atol=1e-9)
    finally:
        stop_process(process)
