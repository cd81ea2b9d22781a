"""A node serving a model file (``~model``) answers where the file's recorded table stood, on a real roscore.

One group of the bundled data is fitted in the frame of its table (``[tables.rectangular_table]``) and saved
as ``fit -o`` does, recording the table. The node is started with that file and no config: its answers are
in the map, equal to the Python API's over the same fit with the config.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")

from costmap_learning.config import load_config  # noqa: E402
from costmap_learning.demonstrations import DEFAULT_DATA  # noqa: E402
from costmap_learning.model.cache import fit_from_file  # noqa: E402
from costmap_learning.model.persistence import fitted_tables, save_model  # noqa: E402
from costmap_learning.query import Placements  # noqa: E402
from costmap_learning.query.table_frame import map_placements  # noqa: E402
from costmap_learning.srv import GetCostmap, GetCostmapRequest  # noqa: E402

NAMESPACE = "/recorded"
START_TIMEOUT = 180.0
CENTRE = (-0.9175, 1.7925)  # the bundled table's centre in the map
YAW = 0.3


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the model file, the config it was fitted with): ALICE's breakfast learned in its table's frame."""
    root = tmp_path_factory.mktemp("recorded")
    data = root / "alice.csv"
    with DEFAULT_DATA.open(newline="") as f:
        reader = csv.DictReader(f)
        fields = list(reader.fieldnames or [])
        rows = [r for r in reader if r["human_name"] == "ALICE" and r["context"] == "BREAKFAST"]
    # The table is turned by YAW about its centre, and the demonstrations with it (a table turned under
    # placements that stayed put would leave them hanging off its edges).
    c, s = math.cos(YAW), math.sin(YAW)
    for r in rows:
        dx, dy = float(r["to-x"]) - CENTRE[0], float(r["to-y"]) - CENTRE[1]
        r["to-x"] = repr(CENTRE[0] + c * dx - s * dy)
        r["to-y"] = repr(CENTRE[1] + s * dx + c * dy)
        r["to-orient"] = repr(float(r["to-orient"]) + YAW)
    with data.open("w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        writer.writerows(rows)
    config_path = root / "config.toml"
    config_path.write_text(
        f"[fit]\nn_jobs = 1\n[tables.rectangular_table]\nx = {CENTRE[0]}\ny = {CENTRE[1]}\nyaw = {YAW}\n"
        "length = 0.805\nwidth = 2.455\n"
    )
    config = load_config(config_path)
    model, _ = fit_from_file(data, config)
    return save_model(model, root / "model.json", tables=fitted_tables(model, config.tables)), config_path


@pytest.fixture(scope="module")
def node(
    roscore: dict[str, str],
    saved: tuple[Path, Path],
    stop_process: Callable[[subprocess.Popen[bytes]], None],
    ros_tools: SimpleNamespace,
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Path]:
    log = tmp_path_factory.mktemp("recorded_log") / "node.log"
    command = [sys.executable, "-m", "costmap_learning.adapters.ros.node", f"_model:={saved[0]}", f"__ns:={NAMESPACE}"]
    with log.open("wb") as out:
        process = subprocess.Popen(
            command, env=roscore, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        ros_tools.wait_for_node(process, log, f"{NAMESPACE}/get_costmap", START_TIMEOUT)
        yield log
    finally:
        stop_process(process)


def test_a_node_serving_a_model_file_answers_where_its_recorded_table_stood(
    node: Path, saved: tuple[Path, Path]
) -> None:
    from costmap_learning.model.persistence import load_model

    config = load_config(saved[1])
    expected = map_placements(Placements(load_model(saved[0]), tables=config.table_frames()), config)
    bowl = expected.costmap("BOWL", human="ALICE", context="BREAKFAST").components[0].mean
    proxy = rospy.ServiceProxy(f"{NAMESPACE}/get_costmap", GetCostmap)
    for otype, placed in (("BOWL", []), ("SPOON", [("BOWL", *bowl)])):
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
        response = proxy(request)
        answer = expected.costmap(otype, placed=placed, human="ALICE", context="BREAKFAST")
        means = np.asarray(response.means, dtype=float).reshape(-1, 2)
        np.testing.assert_allclose(means, [c.mean for c in answer.components], atol=1e-9)
        # In the map on the island, not about the origin of the table's frame where the model has them.
        assert (means[:, 1] > 0.5).all()
