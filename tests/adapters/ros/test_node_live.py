"""Learning while serving through the ROS node (issue 12 section 2), against a real roscore and SQLite store.

The node runs as ``python -m costmap_learning.adapters.ros.node _store:=FILE`` in a process of its own; a
client in this process calls ``~add_demonstrations``, ``~model_info`` and ``get_costmap``. The faults are
real: ``kill -9`` of the node's process at chosen moments (in the middle of a stream of adds, during a refit),
two writers at once (the node and the ``costmap-learning add`` command), then a restart on the same store.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")

from costmap_learning.adapters.ros.parameters import NodeParams  # noqa: E402
from costmap_learning.adapters.ros.services import (  # noqa: E402
    LiveServices,
    PlacementServices,
    costmap_response,
    guarded,
    rows_from_table,
)
from costmap_learning.config import Config, load_config  # noqa: E402
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA  # noqa: E402
from costmap_learning.errors import ConfigError, DataFileError  # noqa: E402
from costmap_learning.model.fitting import fit_model  # noqa: E402
from costmap_learning.query import Placements  # noqa: E402
from costmap_learning.srv import (  # noqa: E402
    AddDemonstrations,
    AddDemonstrationsRequest,
    GetCostmap,
    GetCostmapRequest,
    ModelInfo,
    ModelInfoRequest,
)
from costmap_learning.store import open_store  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT = 180.0
REFIT_TIMEOUT = 180.0
GROUPS = {("ALICE", "BREAKFAST"), ("BOB", "BRUNCH")}
HELD_OUT = 48  # rows of ALICE/BREAKFAST that clients add while the node serves
CONFIG = "[fit]\nk_max = 4\nn_jobs = 1\n"  # cheaper fits: the machine is shared


# -- data ---------------------------------------------------------------------------------------------------------


def bundled_rows() -> tuple[list[str], list[dict[str, str]]]:
    """The header and the rows of two groups of the bundled CSV."""
    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = [r for r in reader if (r["human_name"], r["context"]) in GROUPS]
        return list(reader.fieldnames or []), rows


def write_csv(path: Path, header: list[str], rows: list[dict[str, str]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return path


def request_of(header: list[str], rows: list[dict[str, str]], episode: str = "") -> Any:
    return AddDemonstrationsRequest(columns=header, values=[r[c] for r in rows for c in header], episode=episode)


class Data:
    """A store of the bundled rows of two groups without the last HELD_OUT of ALICE/BREAKFAST, and those rows."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.header, rows = bundled_rows()
        alice = [i for i, r in enumerate(rows) if r["human_name"] == "ALICE"]
        later = set(alice[-HELD_OUT:])
        self.held_out = [r for i, r in enumerate(rows) if i in later]
        self.config = root / "config.toml"
        self.config.write_text(CONFIG)
        self.store = root / "store.sqlite"
        self.cache = root / "cache"
        with open_store(self.store) as store:
            store.import_csv(
                write_csv(root / "initial.csv", self.header, [r for i, r in enumerate(rows) if i not in later])
            )

    def count(self) -> int:
        with open_store(self.store) as store:
            return int(store.count())

    def revision(self) -> int:
        with open_store(self.store) as store:
            return int(store.revision())

    def expected_placements(self) -> Placements:
        """The Python API over a fit of everything the store holds now."""
        config = load_config(self.config)
        with open_store(self.store) as store:
            return Placements(fit_model(store.load(), config.fit))


# -- the node process -----------------------------------------------------------------------------------------


class Node:
    """``python -m costmap_learning.adapters.ros.node _store:=...`` in a session of its own."""

    def __init__(
        self, data: Data, env: dict[str, str], name: str, log: Path, tools: Any, extra: tuple[str, ...] = ()
    ) -> None:
        self.tools = tools  # the ros_tools fixture: descendants and proc_stat of tests/adapters/ros/conftest.py
        self.name = name
        self.log = log
        command = [
            sys.executable,
            "-m",
            "costmap_learning.adapters.ros.node",
            f"_store:={data.store}",
            f"_config:={data.config}",
            f"_cache_dir:={data.cache}",
            "_refit_period:=0.5",
            "_publish_grid:=false",
            f"__name:={name}",
            *extra,
        ]
        with log.open("ab") as out:
            self.process = subprocess.Popen(
                command, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.add = rospy.ServiceProxy(f"/{name}/add_demonstrations", AddDemonstrations)
        self.info_proxy = rospy.ServiceProxy(f"/{name}/model_info", ModelInfo)
        self.costmap = rospy.ServiceProxy("/get_costmap", GetCostmap)

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def wait_ready(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                pytest.fail(f"node {self.name} exited with {self.process.returncode}:\n{self.log_text()}")
            try:
                rospy.wait_for_service(f"/{self.name}/model_info", timeout=0.5)
            except rospy.ROSException:
                continue
            if "ready: " in self.log_text():  # logged right after the services: the log is whole up to it
                return
            time.sleep(0.05)
        pytest.fail(f"node {self.name} did not come up within {START_TIMEOUT} s:\n{self.log_text()}")

    def info(self) -> Any:
        return self.info_proxy(ModelInfoRequest())

    def wait_for_revision(self, revision: int) -> Any:
        deadline = time.monotonic() + REFIT_TIMEOUT
        while time.monotonic() < deadline:
            info = self.info()
            if info.revision >= revision and not info.refitting:
                return info
            time.sleep(0.2)
        pytest.fail(f"node {self.name} did not learn store revision {revision}:\n{self.log_text()[-4000:]}")

    def kill9(self) -> dict[int, str]:
        """``kill -9`` the node's own process (not its group); returns its descendants as they were."""
        children: dict[int, str] = self.tools.descendants(self.process.pid)
        os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=10)
        return children

    def wait_gone(self, pids: dict[int, str], timeout: float = 30.0) -> list[int]:
        """The processes of ``pids`` (pid: start time) still alive after ``timeout``; those are then killed."""
        deadline = time.monotonic() + timeout
        alive = list(pids)
        while time.monotonic() < deadline:
            alive = [
                pid
                for pid, started in pids.items()
                if (stat := self.tools.proc_stat(pid)) is not None and stat[19] == started and stat[0] != "Z"
            ]
            if not alive:
                return []
            time.sleep(0.2)
        for pid in alive:
            os.kill(pid, signal.SIGKILL)
        return alive


SPOON = GetCostmapRequest(
    object_type="SPOON",
    name="ALICE",
    context="BREAKFAST",
    placed_object_types=["BOWL"],
    placed_x_object_positions=[-0.66],
    placed_y_object_positions=[2.23],
)


def wire(response: Any) -> tuple[Any, ...]:
    return (
        tuple(response.means),
        tuple(response.covs),
        tuple(response.weights),
        tuple((p.x, p.y) for p in response.bottem_lefts),
        tuple(response.angles),
    )


def expected_wire(placements: Placements) -> tuple[Any, ...]:
    answer = placements.costmap(
        "SPOON", human="ALICE", context="BREAKFAST", placed=[("BOWL", -0.66, 2.23)], equal_weights=False
    )
    return wire(costmap_response(answer))


@pytest.fixture
def started(
    roscore: dict[str, str],
    tmp_path: Path,
    stop_process: Callable[[subprocess.Popen[bytes]], None],
    ros_tools: Any,
) -> Iterator[Callable[..., Node]]:
    """Starts nodes (waiting until they serve) and stops them all at the end."""
    nodes: list[Node] = []

    def start(data: Data, name: str = "live_node", extra: tuple[str, ...] = ()) -> Node:
        node = Node(data, roscore, name, tmp_path / f"{name}-{len(nodes)}.log", ros_tools, extra)  # a log per process
        nodes.append(node)
        node.wait_ready()
        return node

    try:
        yield start
    finally:
        for node in nodes:
            if node.process.poll() is None:
                stop_process(node.process)


# -- through the node -----------------------------------------------------------------------------------------


def test_added_rows_are_committed_before_the_reply_and_learned_by_the_next_version(
    started: Callable[..., Node], tmp_path: Path
) -> None:
    data = Data(tmp_path)
    node = started(data)
    before = node.info()
    assert before.version >= 1 and before.revision == before.store_revision == 1
    assert sorted(before.groups) == [
        "KITCHEN/ALICE/rectangular_table/BREAKFAST",
        "KITCHEN/BOB/rectangular_table/BRUNCH",
    ]
    assert before.source == str(data.store)
    old_answer = wire(node.costmap(SPOON))
    count = data.count()

    rows = [dict(r, episode="") for r in data.held_out]  # the call's episode is every row's
    reply = node.add(request_of(data.header, rows, episode="ALICE-BREAKFAST-LIVE"))
    assert (reply.added, reply.revision, reply.model_version) == (HELD_OUT, 2, before.version)
    assert data.count() == count + HELD_OUT  # committed when the reply came
    with open_store(data.store) as store:
        assert list(store.load().episode).count("ALICE-BREAKFAST-LIVE") == HELD_OUT

    after = node.wait_for_revision(2)
    assert after.version == before.version + 1 and after.last_error == ""
    assert wire(node.costmap(SPOON)) == expected_wire(data.expected_placements()) != old_answer
    log = node.log_text()
    assert "refitting 1 group(s) for store revision 2: KITCHEN/ALICE/rectangular_table/BREAKFAST" in log
    assert f"serving model version {after.version} (store revision 2" in log


def test_a_bad_row_rejects_the_whole_call_and_the_node_keeps_serving(
    started: Callable[..., Node], tmp_path: Path
) -> None:
    data = Data(tmp_path)
    node = started(data)
    count = data.count()
    rows = [dict(r) for r in data.held_out[:3]]
    rows[1]["to-x"] = "left of the plate"
    with pytest.raises(rospy.ServiceException, match=r"row 1.*to-x"):
        node.add(request_of(data.header, rows))
    with pytest.raises(rospy.ServiceException, match="do not fill rows of the 15 columns"):
        node.add(AddDemonstrationsRequest(columns=data.header, values=["KITCHEN"] * 7))
    assert data.count() == count
    info = node.info()
    assert info.store_revision == 1 and info.refitting is False
    assert wire(node.costmap(SPOON)) == expected_wire(data.expected_placements())
    assert "add_demonstrations refused a request" in node.log_text()


def test_queries_during_refits_get_the_old_or_the_new_answer(started: Callable[..., Node], tmp_path: Path) -> None:
    data = Data(tmp_path)
    node = started(data)
    answers: dict[int, tuple[Any, ...]] = {1: expected_wire(data.expected_placements())}
    seen: list[tuple[Any, ...]] = []
    errors: list[BaseException] = []
    done = threading.Event()

    def query() -> None:
        costmap = rospy.ServiceProxy("/get_costmap", GetCostmap, persistent=True)
        try:
            while not done.is_set():
                seen.append(wire(costmap(SPOON)))
        except BaseException as exc:  # reported below
            errors.append(exc)
        finally:
            costmap.close()

    threads = [threading.Thread(target=query) for _ in range(2)]
    for thread in threads:
        thread.start()
    try:
        for part in (data.held_out[: HELD_OUT // 2], data.held_out[HELD_OUT // 2 :]):
            revision = node.add(request_of(data.header, part)).revision
            node.wait_for_revision(revision)
            answers[revision] = expected_wire(data.expected_placements())
    finally:
        done.set()
        for thread in threads:
            thread.join()
    assert not errors
    assert len(set(answers.values())) == 3
    assert set(seen) <= set(answers.values())
    assert answers[3] in seen[-2:]


def test_kill_9_during_a_stream_of_adds_loses_no_acknowledged_row(started: Callable[..., Node], tmp_path: Path) -> None:
    data = Data(tmp_path)
    node = started(data)
    initial = data.count()
    acknowledged: list[int] = []
    failed: list[BaseException] = []
    batches = [data.held_out[i : i + 4] for i in range(0, HELD_OUT, 4)]

    def writer() -> None:
        add = rospy.ServiceProxy(f"/{node.name}/add_demonstrations", AddDemonstrations)
        for batch in batches * 4:
            try:
                acknowledged.append(add(request_of(data.header, batch)).added)
            except (rospy.ServiceException, OSError) as exc:
                failed.append(exc)
                return

    thread = threading.Thread(target=writer)
    thread.start()
    while len(acknowledged) < 10 and thread.is_alive():
        time.sleep(0.01)
    children = node.kill9()  # in the middle of the stream, refits running or pending
    thread.join(timeout=60)
    assert failed, "the writer should have seen the node die"
    assert not node.wait_gone(children), "the node's worker processes outlived it"
    stored = data.count() - initial
    assert stored >= sum(acknowledged) and stored % 4 == 0  # every acknowledged add, and no half add

    again = started(data)
    info = again.wait_for_revision(data.revision())
    assert wire(again.costmap(SPOON)) == expected_wire(data.expected_placements())
    assert info.store_revision == data.revision()


def test_a_node_killed_during_a_refit_restarts_with_the_last_fitted_model_then_refits(
    started: Callable[..., Node], tmp_path: Path
) -> None:
    data = Data(tmp_path)
    node = started(data)
    first = node.add(request_of(data.header, data.held_out[: HELD_OUT // 2]))
    fitted = node.wait_for_revision(first.revision)
    fitted_answer = wire(node.costmap(SPOON))
    second = node.add(request_of(data.header, data.held_out[HELD_OUT // 2 :]))
    deadline = time.monotonic() + REFIT_TIMEOUT
    while f"refitting 1 group(s) for store revision {second.revision}" not in node.log_text():
        assert time.monotonic() < deadline, node.log_text()
        time.sleep(0.01)
    children = node.kill9()  # while the refit runs
    assert f"serving model version {fitted.version + 1}" not in node.log_text(), "the refit finished first"
    assert not node.wait_gone(children), "the node's worker processes outlived it"

    again = started(data)
    log = again.log_text()
    assert f"ready: resumed the saved model of store {data.store}" in log
    assert f"model version {fitted.version}, store revision {first.revision}" in log
    assert "fitted store" not in log
    assert fitted_answer  # served at once; then the missing rows are learned
    caught_up = again.wait_for_revision(second.revision)
    assert caught_up.version == fitted.version + 1
    assert wire(again.costmap(SPOON)) == expected_wire(data.expected_placements())


def test_the_cli_and_the_node_writing_at_once_lose_nothing(started: Callable[..., Node], tmp_path: Path) -> None:
    data = Data(tmp_path)
    node = started(data)
    initial = data.count()
    rows_file = write_csv(tmp_path / "rows.csv", data.header, data.held_out[:6])
    errors: list[BaseException] = []

    def node_writer() -> None:
        add = rospy.ServiceProxy(f"/{node.name}/add_demonstrations", AddDemonstrations)
        try:
            for i in range(0, HELD_OUT, 6):
                add(request_of(data.header, data.held_out[i : i + 6]))
        except BaseException as exc:  # reported below
            errors.append(exc)

    thread = threading.Thread(target=node_writer)
    thread.start()
    command = [sys.executable, "-m", "costmap_learning.adapters.cli", "add", str(rows_file), "--store", str(data.store)]
    for _ in range(4):
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
    thread.join()
    assert not errors
    assert data.count() == initial + HELD_OUT + 4 * 6
    node.wait_for_revision(data.revision())  # the node learns the CLI's rows too (~refit_period)
    assert wire(node.costmap(SPOON)) == expected_wire(data.expected_placements())


def _group_fits_done(dask_scheduler: Any) -> int:
    """On the Dask scheduler: how many of the package's group fits (keys costmap-fit-...) have finished."""
    return sum(
        1 for entry in dask_scheduler.transition_log if str(entry[0]).startswith("costmap-fit") and entry[2] == "memory"
    )


def test_with_scheduler_the_node_fits_and_refits_on_the_dask_cluster(
    started: Callable[..., Node], tmp_path: Path, stop_process: Callable[[subprocess.Popen[bytes]], None]
) -> None:
    distributed = pytest.importorskip("distributed", reason="Dask distributed is not installed")
    data = Data(tmp_path)
    with (
        distributed.LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, host="127.0.0.1"
        ) as cluster,
        distributed.Client(cluster.scheduler_address) as client,
    ):
        node = started(data, extra=(f"_scheduler:={cluster.scheduler_address}",))
        try:
            assert client.run_on_scheduler(_group_fits_done) == 2  # the first fit: both groups
            reply = node.add(request_of(data.header, data.held_out))
            node.wait_for_revision(reply.revision)
            assert client.run_on_scheduler(_group_fits_done) == 3  # the refit of ALICE/BREAKFAST
            assert wire(node.costmap(SPOON)) == expected_wire(data.expected_placements())
        finally:
            stop_process(node.process)
    assert f"scheduler={cluster.scheduler_address}" in node.log_text()


# -- the handlers, in this process ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fixed_services() -> PlacementServices:
    from costmap_learning.model.cache import load_or_fit

    model, _ = load_or_fit(None)
    return PlacementServices(Placements(model))


def test_without_a_store_adding_is_refused_and_model_info_reports_the_fixed_model(
    fixed_services: PlacementServices,
) -> None:
    live = LiveServices(fixed_services)
    header, rows = bundled_rows()
    with pytest.raises(ConfigError, match=r"has no demonstration store.*--store URL"):
        live.add_demonstrations(request_of(header, rows[:1]))
    with pytest.raises(rospy.ServiceException, match="has no demonstration store"):
        guarded("add_demonstrations", live.add_demonstrations)(request_of(header, rows[:1]))
    info = live.model_info(ModelInfoRequest())
    assert (info.version, info.revision, info.store_revision, info.refitting) == (0, 0, 0, False)
    assert len(info.groups) == 4 and info.source.endswith("default_demonstrations.csv")


@pytest.mark.parametrize(
    ("columns", "values", "message"),
    [
        ([], ["a"], "no columns given"),
        (["a", ""], ["1", "2"], r"column 1 \(from 0\) has no name"),
        (["a", "a"], ["1", "2"], "given more than once"),
        (["a", "b"], ["1", "2", "3"], "3 values do not fill rows of the 2 columns"),
        (["a", "b"], [], "0 values do not fill rows"),
    ],
)
def test_a_request_that_is_no_table_is_refused(columns: list[str], values: list[str], message: str) -> None:
    with pytest.raises(DataFileError, match=message):
        rows_from_table(columns, values)


def test_rows_from_table_reads_row_major() -> None:
    assert rows_from_table(["a", "b"], ["1", "2", "3", "4"]) == [{"a": "1", "b": "2"}, {"a": "3", "b": "4"}]


def test_store_and_data_together_are_refused() -> None:
    from costmap_learning.adapters.ros.node import store_url

    with pytest.raises(ConfigError, match="give one of them"):
        store_url(NodeParams(store="s.sqlite", data="d.csv"), Config())
    assert store_url(NodeParams(store="s.sqlite"), Config()) == "s.sqlite"
    assert store_url(NodeParams(), Config()) is None
