"""Fixtures for the ROS adapter tests: a real roscore on a free port of 127.0.0.1.

The ``roscore`` fixture starts Debian's ``roscore -p PORT`` in its own process group, with a temporary
ROS_HOME and log directory and with all traffic on 127.0.0.1, waits until the master answers
``getSystemState``, and yields the environment a client needs (ROS_MASTER_URI, ROS_IP, ROS_HOSTNAME,
ROS_HOME, ROS_LOG_DIR, and a PYTHONPATH under which ``/usr/bin/python3`` tools such as ``rosservice`` can
import ``costmap_learning.srv``). While the fixture is active the same variables are set in ``os.environ``,
because rospy clients in the test process read ROS_MASTER_URI from there. Teardown stops the master by
its process group, SIGINT first, then SIGTERM and SIGKILL, each with a bounded wait.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sysconfig
import tempfile
import time
import xmlrpc.client
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace

import pytest

SRC_DIR = Path(__file__).resolve().parents[3] / "src"
MASTER_START_TIMEOUT = 30.0
STOP_TIMEOUT = 10.0


def free_port() -> int:
    """Return a TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def client_pythonpath() -> str:
    """PYTHONPATH for ``/usr/bin/python3`` children: the source tree, then this interpreter's packages.

    ``rosservice`` and ``roslaunch`` run under ``/usr/bin/python3``; the venv made from it with
    --system-site-packages holds numpy, scikit-learn and friends for the same Python version.
    """
    parts = [str(SRC_DIR), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    if os.environ.get("PYTHONPATH"):
        parts.append(os.environ["PYTHONPATH"])
    unique = list(dict.fromkeys(parts))
    return os.pathsep.join(unique)


def master_is_up(uri: str) -> bool:
    """True when the ROS master at *uri* answers ``getSystemState``."""
    try:
        proxy = xmlrpc.client.ServerProxy(uri)
        code, _, _ = proxy.getSystemState("/costmap_learning_tests")
        return bool(code == 1)
    except (OSError, xmlrpc.client.Error):
        return False


def _proc_stat(pid: int | str) -> list[str] | None:
    """Fields of /proc/PID/stat after the command name (state, ppid, ..., starttime at index 19)."""
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def descendants(pid: int) -> dict[int, str]:
    """The living descendants of *pid*, mapped to their start times (empty where there is no /proc)."""
    children: dict[int, list[tuple[int, str]]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        fields = _proc_stat(entry.name)
        if fields is not None:
            children.setdefault(int(fields[1]), []).append((int(entry.name), fields[19]))
    found: dict[int, str] = {}
    queue = [pid]
    while queue:
        for child, started in children.get(queue.pop(), []):
            found[child] = started
            queue.append(child)
    return found


def stop_process_group(process: subprocess.Popen[bytes], timeout: float = STOP_TIMEOUT) -> None:
    """Stop *process* and its group: SIGINT, SIGTERM, SIGKILL, waiting at most *timeout* for each.

    roslaunch (and so roscore) starts rosmaster and rosout in sessions of their own, so their PIDs are
    collected first, and any that outlive the leader are killed one by one (only if the PID still names
    the same process, judged by its start time).
    """
    children = descendants(process.pid)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        try:
            process.wait(timeout=timeout)
            break
        except subprocess.TimeoutExpired:
            continue
    deadline = time.monotonic() + timeout
    alive = set(children)
    while time.monotonic() < deadline:
        alive = {pid for pid, started in children.items() if (_proc_stat(pid) or [None] * 20)[19] == started}
        alive = {pid for pid in alive if (_proc_stat(pid) or ["Z"])[0] != "Z"}
        if not alive:
            return
        time.sleep(0.1)
    for pid in alive:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def wait_for_node(process: subprocess.Popen[bytes], log: Path, service: str, timeout: float) -> None:
    """Wait until the node ``process`` offers ``service``; fail the test with its ``log`` if it exits or times out."""
    import rospy

    deadline = time.monotonic() + timeout
    while True:
        if process.poll() is not None:
            pytest.fail(f"the node exited with {process.returncode}:\n{log.read_text(errors='replace')}")
        try:
            rospy.wait_for_service(service, timeout=0.5)
            return
        except rospy.ROSException:
            if time.monotonic() > deadline:
                pytest.fail(f"the node did not start:\n{log.read_text(errors='replace')}")


def ros_environment(port: int, home: Path) -> dict[str, str]:
    """Environment for a master on *port* of 127.0.0.1 with ROS_HOME under *home*."""
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(home / "ros_home"),
        ROS_LOG_DIR=str(home / "ros_log"),
        XDG_CACHE_HOME=str(home / "cache"),
        PYTHONPATH=client_pythonpath(),
        PYTHONUNBUFFERED="1",
    )
    env.pop("ROS_NAMESPACE", None)
    return env


@pytest.fixture(scope="session")
def roscore() -> Iterator[dict[str, str]]:
    """A roscore on a free port of 127.0.0.1; yields the environment that reaches it."""
    executable = shutil.which("roscore")
    if executable is None:
        pytest.skip("roscore not found; install Debian's ros-core package (SPEC 5.1)")
    home = Path(tempfile.mkdtemp(prefix="costmap_learning_roscore_"))
    process = None
    env: dict[str, str] = {}
    failures = []
    for _attempt in range(3):
        port = free_port()
        env = ros_environment(port, home)
        log = (home / f"roscore-{port}.log").open("wb")
        process = subprocess.Popen(
            [executable, "-p", str(port)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + MASTER_START_TIMEOUT
        while time.monotonic() < deadline and process.poll() is None:
            if master_is_up(env["ROS_MASTER_URI"]):
                break
            time.sleep(0.1)
        log.close()
        if process.poll() is None and master_is_up(env["ROS_MASTER_URI"]):
            break
        stop_process_group(process)
        failures.append((home / f"roscore-{port}.log").read_text(errors="replace")[-2000:])
        process = None
    if process is None:
        shutil.rmtree(home, ignore_errors=True)
        pytest.fail("roscore did not come up on 127.0.0.1:\n" + "\n----\n".join(failures))

    saved = {key: os.environ.get(key) for key in env if key.startswith("ROS_")}
    os.environ.update({key: value for key, value in env.items() if key.startswith("ROS_")})
    try:
        yield env
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        stop_process_group(process)
        shutil.rmtree(home, ignore_errors=True)


@pytest.fixture(scope="session")
def stop_process() -> Callable[[subprocess.Popen[bytes]], None]:
    """:func:`stop_process_group`, for tests that start nodes or roslaunch in a session of their own."""
    return stop_process_group


@pytest.fixture(scope="session")
def ros_tools() -> SimpleNamespace:
    """This module's helpers, for tests that run a master of their own (test modules cannot import conftest)."""
    return SimpleNamespace(
        descendants=descendants,
        proc_stat=_proc_stat,
        free_port=free_port,
        master_is_up=master_is_up,
        ros_environment=ros_environment,
        stop_process_group=stop_process_group,
        wait_for_node=wait_for_node,
    )
