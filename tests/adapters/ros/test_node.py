"""The ROS node against a real roscore: answers equal the Python API's, bad calls fail cleanly (issue 4).

Three nodes run as separate processes, the way a user starts them:

- ``/get_costmap`` ...: ``python -m costmap_learning.adapters.ros.node`` on the real data;
- ``/multi/...``: ``costmap-learning ros --equal-weights`` on the bundled data, which has two humans and
  two contexts;
- ``/launched/...``: ``roslaunch costmap_learning costmap_learning.launch`` with the repository on
  ROS_PACKAGE_PATH, which runs ``nodes/costmap_learning_node`` with its shebang.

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

from costmap_learning.adapters.ros.node import PlacementServices, guarded  # noqa: E402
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


def expected_costmap(answer: CostmapAnswer) -> dict[str, list[float]]:
    comps = answer.components
    return {
        "means": [v for c in comps for v in c.mean],
        "covs": [v for c in comps for row in c.covariance for v in row],
        "weights": [c.weight for c in comps],
        "bottem_lefts": [(c.box.x, c.box.y, 0.0) for c in comps],
        "widths": [c.box.width for c in comps],
        "heights": [c.box.height for c in comps],
        "angles": [v for c in comps for v in (c.orientation.mean, c.orientation.variance)],
    }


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
    assert received_costmap(response) == expected_costmap(answer)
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
    assert {key: printed[key] for key in expected} == expected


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
        assert proxy(costmap_request("SPOON", context="BREAKFAST", name="ALICE")).weights, label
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
    expected = expected_costmap(api.costmap(object_type, placed=placed))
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
    assert received_costmap(response) == expected_costmap(answer)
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
        ["rostopic", "echo", "-n", "2", f"{topic}/info"],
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
    for info, (object_type, placed, _) in ((late, first), (live, second)):
        raster = api.costmap(object_type, placed=placed).raster(0.01)
        assert (info["width"], info["height"]) == (raster.columns, raster.rows)
        assert math.isclose(info["origin"]["position"]["x"], raster.bottom_left[0])
        assert math.isclose(info["origin"]["position"]["y"], raster.bottom_left[1])


def test_parameters_and_ready_are_logged(nodes: dict[str, Node]) -> None:
    log = nodes["real"].log_text()
    assert f"data={REAL_DATA}" in log
    assert re.search(r"ready: (fitted|loaded) .* in \d+\.\d\d s", log), log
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
