"""The ROS node against a real roscore: answers equal the Python API's, bad calls fail cleanly (issue 4).

Three nodes run as separate processes, the way a user starts them:

- ``/get_costmap`` ...: ``python -m costmap_learning.adapters.ros.node`` on the real data;
- ``/multi/...``: ``costmap-learning ros --equal-weights`` on the bundled data, which has two humans and
  two contexts;
- ``/launched/...``: ``roslaunch costmap_learning costmap_learning.launch`` with the repository on
  ROS_PACKAGE_PATH, which runs ``nodes/costmap_learning_node`` with its shebang;
- ``/lenient/...``: ``costmap-learning ros --data REAL --lenient-names``, the flags every command takes.

Clients are ``rospy.ServiceProxy`` in this process and the ``rosservice call`` command line.
"""

from __future__ import annotations

import io
import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")
yaml = pytest.importorskip("yaml", reason="PyYAML is needed to read rosservice's output")

from costmap_learning.adapters.ros.publishing import cost_grid  # noqa: E402
from costmap_learning.adapters.ros.services import PlacementServices, costmap_response, guarded  # noqa: E402
from costmap_learning.config import TableRect  # noqa: E402
from costmap_learning.errors import (  # noqa: E402
    CostmapLearningError,
    NoFreePlacementError,
    QueryError,
    UnknownNameError,
    UnknownObjectTypeError,
)
from costmap_learning.model.cache import load_or_fit  # noqa: E402
from costmap_learning.query import CostmapAnswer, Placements, Step  # noqa: E402
from costmap_learning.srv import (  # noqa: E402
    GetCostmap,
    GetCostmapGrid,
    GetCostmapGridRequest,
    GetCostmapRequest,
    GetSymbolicLocation,
    GetSymbolicLocationRequest,
)

REPO = Path(__file__).resolve().parents[3]
REAL_DATA = REPO / ".." / "shared" / "data" / "vr_table_setting_thomas.csv"
START_TIMEOUT = 120.0

if not REAL_DATA.is_file():
    pytest.skip(
        f"the real demonstrations are not at {REAL_DATA}; the CI clone has ../shared/data beside the repository",
        allow_module_level=True,
    )


# -- processes ----------------------------------------------------------------------------------------------


class Node:
    """A node process and the namespace of its services."""

    def __init__(self, process: subprocess.Popen[bytes], namespace: str, log: Path) -> None:
        self.process = process
        self.namespace = namespace
        self.log = log

    def service(self, name: str) -> str:
        return f"{self.namespace}/{name}"

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


def _start(command: list[str], env: dict[str, str], namespace: str, log: Path) -> Node:
    with log.open("wb") as out:
        process = subprocess.Popen(
            command,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    return Node(process, namespace, log)


def _wait_ready(node: Node) -> None:
    deadline = time.monotonic() + START_TIMEOUT
    names = [node.service(n) for n in ("get_costmap", "get_symbolic_location", "get_costmap_grid")]
    while time.monotonic() < deadline:
        if node.process.poll() is not None:
            pytest.fail(f"node {node.namespace or '/'} exited with {node.process.returncode}:\n{node.log_text()}")
        try:
            for name in names:
                rospy.wait_for_service(name, timeout=0.5)
            return
        except rospy.ROSException:
            continue
    pytest.fail(f"node {node.namespace or '/'} did not offer {names} within {START_TIMEOUT} s:\n{node.log_text()}")


@pytest.fixture(scope="module")
def nodes(
    roscore: dict[str, str],
    tmp_path_factory: pytest.TempPathFactory,
    stop_process: Callable[[subprocess.Popen[bytes]], None],
) -> Iterator[dict[str, Node]]:
    """The three nodes, started in parallel and stopped by process group."""
    logs = tmp_path_factory.mktemp("node_logs")
    python = [sys.executable, "-m", "costmap_learning.adapters.ros.node"]
    launch_env = dict(roscore, ROS_PACKAGE_PATH=os.pathsep.join([str(REPO), roscore.get("ROS_PACKAGE_PATH", "")]))
    started = {
        "real": _start([*python, f"_data:={REAL_DATA}"], roscore, "", logs / "real.log"),
        "multi": _start(
            [sys.executable, "-m", "costmap_learning.adapters.cli", "ros", "__ns:=/multi", "--equal-weights"],
            roscore,
            "/multi",
            logs / "multi.log",
        ),
        "launched": _start(
            [
                "roslaunch",
                "costmap_learning",
                "costmap_learning.launch",
                f"data:={REAL_DATA}",
                "ns:=/launched",
            ],
            launch_env,
            "/launched",
            logs / "launched.log",
        ),
        "lenient": _start(
            [
                sys.executable,
                "-m",
                "costmap_learning.adapters.cli",
                "ros",
                "--data",
                str(REAL_DATA),
                "--lenient-names",
                "__ns:=/lenient",
                "__name:=lenient_node",
            ],
            roscore,
            "/lenient",
            logs / "lenient.log",
        ),
    }
    try:
        for node in started.values():
            _wait_ready(node)
        yield started
    finally:
        for node in started.values():
            stop_process(node.process)


@pytest.fixture(scope="module")
def api() -> Placements:
    """The Python API over the real data, fitted independently of the nodes' cache."""
    model, _ = load_or_fit(REAL_DATA, use_cache=False)
    return Placements(model)


@pytest.fixture(scope="module")
def multi_api() -> Placements:
    """The Python API over the bundled data (two humans, two contexts)."""
    model, _ = load_or_fit(None, use_cache=False)
    return Placements(model)


# -- expected messages, written independently of the node's translation ---------------------------------


def _half_side(covariance: Any) -> float:
    """Half the side of the wire's square: 3 sqrt of the covariance's larger eigenvalue (issue 8.1)."""
    (a, b), (_, d) = covariance
    return 3.0 * math.sqrt((a + d) / 2 + math.sqrt(((a - d) / 2) ** 2 + b * b))


def expected_costmap(answer: CostmapAnswer) -> dict[str, list[Any]]:
    comps = answer.components
    half = [_half_side(c.covariance) for c in comps]
    return {
        "means": [v for c in comps for v in c.mean],
        "covs": [v for c in comps for row in c.covariance for v in row],
        "weights": [c.weight for c in comps],
        "bottem_lefts": [(c.mean[0] - h, c.mean[1] - h, 0.0) for c, h in zip(comps, half, strict=True)],
        "widths": [2 * h for h in half],
        "heights": [2 * h for h in half],
        "angles": [v for c in comps for v in (c.orientation.mean, c.orientation.variance)],
    }


def assert_costmaps_equal(received: dict[str, list[Any]], expected: dict[str, list[Any]]) -> None:
    """Equal, the boxes to rounding (they are computed, not copied)."""
    boxes = ("bottem_lefts", "widths", "heights")
    assert {k: v for k, v in received.items() if k not in boxes} == {
        k: v for k, v in expected.items() if k not in boxes
    }
    assert len(received["widths"]) == len(expected["widths"])
    for key in boxes:
        for got, want in zip(received[key], expected[key], strict=True):
            assert got == pytest.approx(want, rel=1e-12, abs=1e-12), key


def received_costmap(response: Any) -> dict[str, list[Any]]:
    return {
        "means": list(response.means),
        "covs": list(response.covs),
        "weights": list(response.weights),
        "bottem_lefts": [(p.x, p.y, p.z) for p in response.bottem_lefts],
        "widths": list(response.widths),
        "heights": list(response.heights),
        "angles": list(response.angles),
    }


def costmap_request(object_type: str, placed: list[tuple[str, float, float]] = (), **fields: Any) -> Any:  # type: ignore[assignment]
    return GetCostmapRequest(
        object_type=object_type,
        placed_object_types=[p[0] for p in placed],
        placed_x_object_positions=[p[1] for p in placed],
        placed_y_object_positions=[p[2] for p in placed],
        context=fields.get("context", ""),
        name=fields.get("name", ""),
        kitchen=fields.get("kitchen", ""),
        table_id=fields.get("table_id", ""),
        location=fields.get("location", ""),
    )


@pytest.fixture(scope="module")
def queries(api: Placements) -> dict[str, tuple[str, list[tuple[str, float, float]], str]]:
    """(object type, placed objects, location) for each step, positions taken from the model itself."""
    spoons = api.costmap("SPOON").components
    bowls = api.costmap("BOWL").components
    cut = [("SPOON", *spoons[0].mean)]
    relational = [("BOWL", *bowls[0].mean)]
    storage = api.symbolic_location("SPOON", storage=True)
    return {
        "nothing placed": ("SPOON", [], ""),
        "cut": ("SPOON", cut, ""),
        "relational": ("SPOON", relational, ""),
        "storage": ("SPOON", relational, storage),
        "cup among several": ("CUP", [("PLATE", *api.costmap("PLATE").components[0].mean), *cut], ""),
    }


EXPECTED_STEPS = {
    "nothing placed": Step.ALL,
    "cut": Step.CUT,
    "relational": Step.RELATIONAL,
    "storage": Step.STORAGE,
}


# -- rospy client -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["nothing placed", "cut", "relational", "storage", "cup among several"])
@pytest.mark.parametrize("which", ["real", "launched"])
def test_costmap_equals_the_python_api(
    nodes: dict[str, Node], api: Placements, queries: dict[str, Any], case: str, which: str
) -> None:
    object_type, placed, location = queries[case]
    answer = api.costmap(object_type, placed=placed, location=location or None)
    if case in EXPECTED_STEPS:
        assert answer.step is EXPECTED_STEPS[case]
    proxy = rospy.ServiceProxy(nodes[which].service("get_costmap"), GetCostmap)
    response = proxy(costmap_request(object_type, placed, location=location))
    assert_costmaps_equal(received_costmap(response), expected_costmap(answer))
    assert math.isclose(sum(response.weights), 1.0)


@pytest.mark.parametrize("storage", [True, False])
def test_symbolic_location_equals_the_python_api(nodes: dict[str, Node], api: Placements, storage: bool) -> None:
    proxy = rospy.ServiceProxy(nodes["real"].service("get_symbolic_location"), GetSymbolicLocation)
    for object_type in ("BOWL", "SPOON", "CUP", "MILK", "KnifeTable"):
        response = proxy(GetSymbolicLocationRequest(object_type=object_type, storage=storage))
        assert response.location == api.symbolic_location(object_type, storage=storage)
    assert proxy(GetSymbolicLocationRequest(object_type="BOWL", storage=False)).location == "IslandArea"


def test_grid_equals_the_python_api_raster(nodes: dict[str, Node], api: Placements, queries: dict[str, Any]) -> None:
    object_type, placed, _ = queries["relational"]
    answer = api.costmap(object_type, placed=placed)
    raster = answer.raster(0.02)
    proxy = rospy.ServiceProxy(nodes["real"].service("get_costmap_grid"), GetCostmapGrid)
    request = GetCostmapGridRequest(
        object_type=object_type,
        placed_object_types=[p[0] for p in placed],
        placed_x_object_positions=[p[1] for p in placed],
        placed_y_object_positions=[p[2] for p in placed],
        resolution=0.02,
    )
    response = proxy(request)
    assert (response.resolution, response.rows, response.columns) == (0.02, raster.rows, raster.columns)
    assert (response.bottom_left.x, response.bottom_left.y, response.bottom_left.z) == (
        *raster.bottom_left,
        0.0,
    )
    assert list(response.values) == raster.values.ravel().tolist()
    assert response.step == "relational"
    assert list(response.weights) == [c.weight for c in answer.components]
    assert list(response.angles) == [v for c in answer.components for v in (c.orientation.mean, c.orientation.variance)]
    # Row-major with rows along +y: the cell holding a component's mean is its local maximum region.
    mean_x, mean_y = answer.components[0].mean
    row = math.floor((mean_y - response.bottom_left.y) / response.resolution)
    column = math.floor((mean_x - response.bottom_left.x) / response.resolution)
    assert response.values[row * response.columns + column] == raster.values[row, column] > 0.5

    default = proxy(GetCostmapGridRequest(object_type="SPOON", resolution=0.0))
    assert default.resolution == 0.01


# -- rosservice command line --------------------------------------------------------------------------------


def rosservice_call(env: dict[str, str], service: str, args: dict[str, Any]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["rosservice", "call", service, yaml.safe_dump(args, default_flow_style=True).strip()],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize("case", ["nothing placed", "cut", "relational", "storage"])
def test_rosservice_command_line_gets_the_python_api_answer(
    roscore: dict[str, str], nodes: dict[str, Node], api: Placements, queries: dict[str, Any], case: str
) -> None:
    object_type, placed, location = queries[case]
    args = {
        "object_type": object_type,
        "placed_x_object_positions": [p[1] for p in placed],
        "placed_y_object_positions": [p[2] for p in placed],
        "placed_object_types": [p[0] for p in placed],
        "location": location,
    }
    result = rosservice_call(roscore, "/get_costmap", args)
    assert result.returncode == 0, result.stderr
    printed = yaml.safe_load(result.stdout)
    expected = expected_costmap(api.costmap(object_type, placed=placed, location=location or None))
    printed["bottem_lefts"] = [(p["x"], p["y"], p["z"]) for p in printed["bottem_lefts"]]
    assert_costmaps_equal({key: printed[key] for key in expected}, expected)


def test_rosservice_command_line_symbolic_location(
    roscore: dict[str, str], nodes: dict[str, Node], api: Placements
) -> None:
    for storage in (True, False):
        result = rosservice_call(roscore, "/get_symbolic_location", {"object_type": "BOWL", "storage": storage})
        assert result.returncode == 0, result.stderr
        assert yaml.safe_load(result.stdout) == {"location": api.symbolic_location("BOWL", storage=storage)}


def test_rosservice_command_line_reports_the_package_error(roscore: dict[str, str], nodes: dict[str, Node]) -> None:
    result = rosservice_call(roscore, "/get_costmap", {"object_type": "TEAPOT"})
    assert result.returncode != 0
    assert "unknown object type 'TEAPOT'" in result.stderr


# -- bad requests -------------------------------------------------------------------------------------------


def _bad_requests(
    api: Placements, multi_api: Placements
) -> list[tuple[str, str, Any, type[CostmapLearningError], Any]]:
    """(label, node, request, expected error type, the Python API call that raises the same error)."""
    spoons = api.costmap("SPOON").components
    every_spoon = [("SPOON", *c.mean) for c in spoons]
    mismatched = costmap_request("SPOON", [("BOWL", -0.7, 1.2)])
    mismatched.placed_y_object_positions = [1.2, 1.3]
    return [
        (
            "unknown type",
            "real",
            costmap_request("TEAPOT"),
            UnknownObjectTypeError,
            lambda: api.costmap("TEAPOT"),
        ),
        ("arrays of different lengths", "real", mismatched, QueryError, None),
        (
            "NaN",
            "real",
            costmap_request("SPOON", [("BOWL", math.nan, 1.2)]),
            QueryError,
            lambda: api.costmap("SPOON", placed=[("BOWL", math.nan, 1.2)]),
        ),
        (
            "non-physical coordinates",
            "real",
            costmap_request("SPOON", [("BOWL", 1e300, 1e300)]),
            QueryError,
            lambda: api.costmap("SPOON", placed=[("BOWL", 1e300, 1e300)]),
        ),
        (
            "unknown context where several exist",
            "multi",
            costmap_request("SPOON", context="LUNCH", name="ALICE"),
            UnknownNameError,
            lambda: multi_api.costmap("SPOON", context="LUNCH", human="ALICE"),
        ),
        (
            "unknown name where several exist",
            "multi",
            costmap_request("SPOON", context="BREAKFAST", name="CAROL"),
            UnknownNameError,
            lambda: multi_api.costmap("SPOON", context="BREAKFAST", human="CAROL"),
        ),
        (
            "no free placement left",
            "real",
            costmap_request("SPOON", every_spoon),
            NoFreePlacementError,
            lambda: api.costmap("SPOON", placed=every_spoon),
        ),
    ]


def test_bad_requests_fail_with_the_package_message_and_the_node_keeps_serving(
    nodes: dict[str, Node], api: Placements, multi_api: Placements
) -> None:
    for label, which, request, error_type, python_call in _bad_requests(api, multi_api):
        if python_call is None:
            message = "must hold one entry per placed object, got 1, 1 and 2 entries"
        else:
            with pytest.raises(error_type) as raised:
                python_call()
            message = str(raised.value)
        proxy = rospy.ServiceProxy(nodes[which].service("get_costmap"), GetCostmap)
        with pytest.raises(rospy.ServiceException, match=re.escape(message)):
            proxy(request)
        # The next call works.
        names = {"context": "BREAKFAST", "name": "ALICE"} if which == "multi" else {}
        assert proxy(costmap_request("SPOON", **names)).weights, label
        assert nodes[which].process.poll() is None, label
    assert "refused a request: unknown object type 'TEAPOT'" in nodes["real"].log_text()
    assert "Traceback" not in nodes["real"].log_text()


def test_bad_symbolic_location_requests(nodes: dict[str, Node], multi_api: Placements) -> None:
    proxy = rospy.ServiceProxy(nodes["multi"].service("get_symbolic_location"), GetSymbolicLocation)
    with pytest.raises(UnknownNameError) as raised:
        multi_api.symbolic_location("BOWL", human="ALICE")
    with pytest.raises(rospy.ServiceException, match=re.escape(str(raised.value))):
        proxy(GetSymbolicLocationRequest(object_type="BOWL", name="ALICE"))
    with pytest.raises(rospy.ServiceException, match="unknown object type 'TEAPOT'"):
        proxy(GetSymbolicLocationRequest(object_type="TEAPOT", context="BRUNCH", name="BOB"))
    response = proxy(GetSymbolicLocationRequest(object_type="BOWL", context="BRUNCH", name="BOB", storage=True))
    assert response.location == multi_api.symbolic_location("BOWL", context="BRUNCH", human="BOB", storage=True)


def test_bad_grid_resolution(nodes: dict[str, Node]) -> None:
    proxy = rospy.ServiceProxy(nodes["real"].service("get_costmap_grid"), GetCostmapGrid)
    with pytest.raises(rospy.ServiceException, match="resolution must be a positive number"):
        proxy(GetCostmapGridRequest(object_type="SPOON", resolution=-0.01))
    with pytest.raises(rospy.ServiceException, match="resolution must be a positive number"):
        proxy(GetCostmapGridRequest(object_type="SPOON", resolution=math.nan))


# -- concurrency --------------------------------------------------------------------------------------------


def test_eight_threads_times_two_hundred_calls(
    nodes: dict[str, Node], api: Placements, queries: dict[str, Any]
) -> None:
    object_type, placed, _ = queries["relational"]
    expected = received_costmap(costmap_response(api.costmap(object_type, placed=placed)))
    location = api.symbolic_location("SPOON", storage=True)
    errors: list[str] = []
    counts = [0] * 8

    def client(index: int) -> None:
        costmap = rospy.ServiceProxy(nodes["real"].service("get_costmap"), GetCostmap, persistent=True)
        symbolic = rospy.ServiceProxy(
            nodes["real"].service("get_symbolic_location"), GetSymbolicLocation, persistent=True
        )
        try:
            for call in range(200):
                if call % 2:
                    got = symbolic(GetSymbolicLocationRequest(object_type="SPOON", storage=True)).location
                    ok = got == location
                else:
                    ok = received_costmap(costmap(costmap_request(object_type, placed))) == expected
                if not ok:
                    errors.append(f"thread {index} call {call}: wrong answer")
                counts[index] += 1
        except Exception as err:
            errors.append(f"thread {index}: {type(err).__name__}: {err}")
        finally:
            costmap.close()
            symbolic.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    assert errors == []
    assert counts == [200] * 8
    assert nodes["real"].process.poll() is None


def test_the_cli_node_answers_with_equal_weights(nodes: dict[str, Node], multi_api: Placements) -> None:
    proxy = rospy.ServiceProxy(nodes["multi"].service("get_costmap"), GetCostmap)
    response = proxy(costmap_request("CUP", context="BRUNCH", name="BOB"))
    answer = multi_api.costmap("CUP", context="BRUNCH", human="BOB", equal_weights=True)
    assert_costmaps_equal(received_costmap(response), expected_costmap(answer))
    assert len(set(response.weights)) == 1


def _read_message(stream: Any, timeout: float = 30.0) -> dict[str, Any]:
    """The next YAML document that ``rostopic echo`` prints, up to its ``---`` line."""
    lines: list[str] = []
    done = threading.Event()

    def read() -> None:
        for line in stream:
            if line.strip() == "---":
                break
            lines.append(line)
        done.set()

    threading.Thread(target=read, daemon=True).start()
    assert done.wait(timeout), "rostopic echo printed no message"
    return dict(yaml.safe_load("".join(lines)))


def test_the_last_answer_is_published_for_rviz(
    roscore: dict[str, str], nodes: dict[str, Node], api: Placements, queries: dict[str, Any]
) -> None:
    topic = "/costmap_learning_node/costmap_grid"
    proxy = rospy.ServiceProxy(nodes["real"].service("get_costmap"), GetCostmap)
    first, second = queries["cut"], queries["relational"]
    proxy(costmap_request(first[0], first[1]))
    echo = subprocess.Popen(
        ["rostopic", "echo", "-n", "2", topic],
        env=roscore,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        # A new subscriber gets the answer given while nobody listened ...
        late = _read_message(echo.stdout)
        # ... and, while it listens, every new answer.
        proxy(costmap_request(second[0], second[1]))
        live = _read_message(echo.stdout)
    finally:
        echo.kill()
        echo.wait()
    table = TableRect()
    for message, (object_type, placed, _) in ((late, first), (live, second)):
        grid = cost_grid(api.costmap(object_type, placed=placed), table, 0.01)
        info = message["info"]
        assert (info["height"], info["width"]) == grid.costs.shape
        assert math.isclose(info["origin"]["position"]["x"], grid.bottom_left[0])
        assert math.isclose(info["origin"]["position"]["y"], grid.bottom_left[1])
        # ROS cost semantics over the whole table: 0 best, 100 no support, -1 outside the table (issue 8.6).
        assert info["origin"]["position"]["x"] <= table.x_min and info["origin"]["position"]["y"] <= table.y_min
        assert info["width"] * 0.01 >= table.x_max - table.x_min
        assert list(message["data"]) == grid.costs.ravel().tolist()
        # The best cell is 0 and the worst on the table 100; cells off the table (a wide component's 3 sigma box
        # may reach past its edge) are -1.
        assert 0 in message["data"] and max(message["data"]) == 100 and min(message["data"]) >= -1


def test_parameters_and_ready_are_logged(nodes: dict[str, Node]) -> None:
    log = nodes["real"].log_text()
    assert f"data={REAL_DATA}" in log
    assert re.search(r"ready: (fitted|loaded) .* in \d+\.\d\d s", log), log
    if "ready: fitted" in log:  # a fit shows its progress in the log (no terminal here)
        assert re.search(r"fitted \d+ of \d+ group\(s\) in", log), log
    launched = nodes["launched"].log_text()
    assert "/launched/get_costmap" in launched
    assert "equal_weights=True" in nodes["multi"].log_text()


# -- translation without a master: arbitrary requests give an answer or the package's error ------------------

TEXT = st.one_of(st.sampled_from(["", "SPOON", "BOWL", "CUP", "SpoonSoup", "TABLE-SETTING", "THOMAS"]), st.text())
NUMBER = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    object_type=TEXT,
    types=st.lists(TEXT, max_size=5),
    xs=st.lists(NUMBER, max_size=5),
    ys=st.lists(NUMBER, max_size=5),
    context=TEXT,
    name=TEXT,
    location=TEXT,
    resolution=NUMBER,
)
def test_arbitrary_requests_get_an_answer_or_the_package_error(
    api: Placements,
    object_type: str,
    types: list[str],
    xs: list[float],
    ys: list[float],
    context: str,
    name: str,
    location: str,
    resolution: float,
) -> None:
    services = PlacementServices(api)
    request = GetCostmapGridRequest(
        object_type=object_type,
        placed_object_types=types,
        placed_x_object_positions=xs,
        placed_y_object_positions=ys,
        context=context,
        name=name,
        location=location,
        resolution=resolution,
    )
    for handler in (services.get_costmap, services.get_costmap_grid):
        try:
            response = handler(request)
        except CostmapLearningError:
            continue
        response.serialize(io.BytesIO())  # every answer is a valid message
        assert math.isclose(sum(response.weights), 1.0)
    symbolic = GetSymbolicLocationRequest(object_type=object_type, context=context, name=name, storage=True)
    try:
        assert services.get_symbolic_location(symbolic).location
    except CostmapLearningError:
        pass


def test_guarded_turns_the_package_error_into_a_service_exception(api: Placements) -> None:
    serve = guarded("get_costmap", PlacementServices(api).get_costmap)
    with pytest.raises(UnknownObjectTypeError) as raised:
        api.costmap("TEAPOT")
    with pytest.raises(rospy.ServiceException, match=re.escape(str(raised.value))):
        serve(costmap_request("TEAPOT"))
    assert serve(costmap_request("SPOON")).weights


# -- names, ignored objects, bounded resources (issue 8: 3, 4, 7) --------------------------------------------


def test_a_wrong_name_is_an_error_unless_the_node_is_lenient(nodes: dict[str, Node], api: Placements) -> None:
    strict = rospy.ServiceProxy(nodes["real"].service("get_costmap"), GetCostmap)
    with pytest.raises(rospy.ServiceException, match=r"(?i)unknown .*'ALICE'.*THOMAS"):
        strict(costmap_request("SPOON", name="ALICE"))
    symbolic = rospy.ServiceProxy(nodes["real"].service("get_symbolic_location"), GetSymbolicLocation)
    with pytest.raises(rospy.ServiceException, match=r"(?i)unknown .*'LUNCH'"):
        symbolic(GetSymbolicLocationRequest(object_type="BOWL", context="LUNCH"))
    # `costmap-learning ros --data REAL --lenient-names`: the only member, and one warning per distinct name.
    lenient = rospy.ServiceProxy(nodes["lenient"].service("get_costmap"), GetCostmap)
    expected = expected_costmap(api.costmap("SPOON"))
    for _ in range(3):
        assert_costmaps_equal(received_costmap(lenient(costmap_request("SPOON", name="ALICE"))), expected)
    deadline = time.monotonic() + 10
    while "'ALICE'" not in nodes["lenient"].log_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    warnings = [line for line in nodes["lenient"].log_text().splitlines() if "'ALICE'" in line]
    assert len(warnings) == 1, warnings
    assert "THOMAS" in warnings[0]


def test_an_unknown_placed_type_is_logged(nodes: dict[str, Node]) -> None:
    proxy = rospy.ServiceProxy(nodes["real"].service("get_costmap"), GetCostmap)
    response = proxy(costmap_request("SPOON", [("BOWLL", -0.75, 1.06)]))
    assert response.weights
    deadline = time.monotonic() + 10
    while "'BOWLL'" not in nodes["real"].log_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "ignored the placed object 'BOWLL' at (-0.750, 1.060)" in nodes["real"].log_text()


def test_a_huge_grid_is_refused_by_the_node(nodes: dict[str, Node]) -> None:
    proxy = rospy.ServiceProxy(nodes["real"].service("get_costmap_grid"), GetCostmapGrid)
    with pytest.raises(rospy.ServiceException, match=r"more than the node's ~max_grid_cells \(1000000\)"):
        proxy(GetCostmapGridRequest(object_type="SPOON", resolution=0.00062))
    assert proxy(GetCostmapGridRequest(object_type="SPOON", resolution=0.01)).values


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_distinct_long_names_do_not_grow_the_node(nodes: dict[str, Node]) -> None:
    if not Path("/proc/self/status").is_file():
        pytest.skip("needs /proc to read a process's resident memory")
    node = nodes["lenient"]  # the lenient node resolves every unknown name: the most to remember
    proxy = rospy.ServiceProxy(node.service("get_costmap"), GetCostmap, persistent=True)
    symbolic = rospy.ServiceProxy(node.service("get_symbolic_location"), GetSymbolicLocation, persistent=True)

    def burst(start: int, count: int) -> None:
        for i in range(start, start + count):
            long_text = f"{i:06d}" + "x" * 100_000
            if i % 3 == 0:
                assert proxy(costmap_request("SPOON", context=long_text, name=long_text)).weights
            elif i % 3 == 1:
                with pytest.raises(rospy.ServiceException) as raised:
                    proxy(costmap_request(long_text))
                assert len(str(raised.value)) < 2500  # the echoed type is clipped
            else:
                assert symbolic(GetSymbolicLocationRequest(object_type="BOWL", kitchen=long_text)).location

    try:
        burst(0, 100)  # warm-up: buffers, threads and caches reach their working size
        before = _rss_kib(node.process.pid)
        burst(100, 1000)
        after = _rss_kib(node.process.pid)
    finally:
        proxy.close()
        symbolic.close()
    assert after - before < 10 * 1024, f"RSS grew by {(after - before) / 1024:.1f} MB over 1,000 requests"
    assert "x" * 200 not in node.log_text()
