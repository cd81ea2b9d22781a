"""The node survives a restart of the ROS master (issue 8.5).

A roscore of this test's own (not the session's) is started on a free port, a node on the bundled data
registers with it, and the roscore is stopped and started again on the same port. Within 5 s of the new
master answering, a new client finds the services and gets an answer, and the node has logged the restart.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")

from costmap_learning.srv import GetSymbolicLocation, GetSymbolicLocationRequest  # noqa: E402

RECOVERY_DEADLINE = 5.0
START_TIMEOUT = 120.0


def _start_master(tools: SimpleNamespace, port: int, env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as out:
        process = subprocess.Popen(
            ["roscore", "-p", str(port)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    deadline = time.monotonic() + 30
    while not tools.master_is_up(env["ROS_MASTER_URI"]):
        if process.poll() is not None or time.monotonic() > deadline:
            pytest.fail(f"roscore did not come up:\n{log.read_text(errors='replace')[-2000:]}")
        time.sleep(0.05)
    return process


@pytest.fixture()
def own_master(
    monkeypatch: pytest.MonkeyPatch, ros_tools: SimpleNamespace
) -> Iterator[tuple[int, dict[str, str], Path]]:
    if shutil.which("roscore") is None:
        pytest.skip("roscore not found; install Debian's ros-core package (SPEC 5.1)")
    home = Path(tempfile.mkdtemp(prefix="costmap_learning_restart_"))
    port = ros_tools.free_port()
    env = ros_tools.ros_environment(port, home)
    # In-process clients look the master up in os.environ on every call.
    monkeypatch.setenv("ROS_MASTER_URI", env["ROS_MASTER_URI"])
    try:
        yield port, env, home
    finally:
        shutil.rmtree(home, ignore_errors=True)


def _ask(service: str, timeout: float) -> str | None:
    """The BOWL storage location from a new client, or None when the service cannot be found or called."""
    try:
        rospy.wait_for_service(service, timeout=timeout)
        proxy = rospy.ServiceProxy(service, GetSymbolicLocation)
        return str(proxy(GetSymbolicLocationRequest(object_type="BOWL", name="ALICE", context="BREAKFAST")).location)
    except (rospy.ROSException, rospy.ServiceException, OSError):
        return None


def test_services_come_back_after_a_master_restart(
    own_master: tuple[int, dict[str, str], Path], ros_tools: SimpleNamespace
) -> None:
    port, env, home = own_master
    master = _start_master(ros_tools, port, env, home / "roscore.log")
    node_log = home / "node.log"
    with node_log.open("wb") as out:
        node = subprocess.Popen(
            [sys.executable, "-m", "costmap_learning.adapters.ros.node", "__name:=restart_node"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + START_TIMEOUT
        first = None
        while first is None and time.monotonic() < deadline and node.poll() is None:
            first = _ask("/get_symbolic_location", timeout=1.0)
        assert first, node_log.read_text(errors="replace")

        ros_tools.stop_process_group(master)
        assert not ros_tools.master_is_up(env["ROS_MASTER_URI"])
        master = _start_master(ros_tools, port, env, home / "roscore.log")
        back = time.monotonic()
        answer = None
        while answer is None and time.monotonic() - back < RECOVERY_DEADLINE:
            answer = _ask("/get_symbolic_location", timeout=0.2)
        log = node_log.read_text(errors="replace")
        assert answer == first, f"no answer within {RECOVERY_DEADLINE} s of the master's restart:\n{log}"
        assert "restarted" in log and re.search(r"registered \d+ services, 3 publications", log), log
        assert node.poll() is None
        # The services are listed again, as rosservice list shows them.
        listed = subprocess.run(["rosservice", "list"], env=env, capture_output=True, text=True, timeout=60)
        assert "/get_costmap" in listed.stdout.split()
    finally:
        ros_tools.stop_process_group(node)
        ros_tools.stop_process_group(master)
