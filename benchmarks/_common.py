"""Helpers shared by the benchmark scripts: where the real data is, how figures are printed, a roscore and nodes."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import sysconfig
import time
from collections.abc import Callable, Iterator
from pathlib import Path

REAL_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "vr_table_setting_thomas.csv"


def percentiles(samples_s: list[float]) -> tuple[float, float]:
    """p50 and p99 of a list of durations, in milliseconds."""
    ordered = sorted(samples_s)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return statistics.median(ordered) * 1e3, p99 * 1e3


def time_calls(fn: Callable[[], object], n: int, warmup: int = 20) -> list[float]:
    """Durations of ``n`` calls of ``fn``, in seconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def report(name: str, samples_s: list[float]) -> None:
    """Print one line: name, p50 and p99 in ms, and the call count."""
    p50, p99 = percentiles(samples_s)
    print(f"{name:<52} p50 {p50:9.4f} ms   p99 {p99:9.4f} ms   ({len(samples_s)} calls)")


# -- a roscore of the benchmark's own, and nodes on it (live.py, ros_roundtrip.py, scale.py) ---------------------

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port of 127.0.0.1 that was free a moment ago."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def master_up(uri: str) -> bool:
    """True when the ROS master at ``uri`` answers ``getSystemState``."""
    import xmlrpc.client

    try:
        return bool(xmlrpc.client.ServerProxy(uri).getSystemState("/bench")[0] == 1)
    except (OSError, xmlrpc.client.Error):
        return False


def spawn(command: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    """``command`` in a session of its own, its output into ``log``."""
    with log.open("wb") as out:
        return subprocess.Popen(
            command, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )


def stop(process: subprocess.Popen[bytes]) -> None:
    """Stop a process started by :func:`spawn` and its group: SIGINT, SIGTERM, SIGKILL, 10 s each."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            return
        try:
            os.killpg(process.pid, sig)
            process.wait(timeout=10)
        except ProcessLookupError:
            return
        except subprocess.TimeoutExpired:
            continue


def wait_services(names: list[str], process: subprocess.Popen[bytes], log: Path, timeout: float = 120.0) -> None:
    """Wait until every service of ``names`` is registered; exit with the log if ``process`` ends first."""
    import rospy

    deadline = time.monotonic() + timeout
    pending = list(names)
    while pending:
        if process.poll() is not None:
            sys.exit(f"process exited with {process.returncode}:\n{log.read_text(errors='replace')}")
        if time.monotonic() > deadline:
            sys.exit(f"services {pending} did not appear:\n{log.read_text(errors='replace')}")
        try:
            rospy.wait_for_service(pending[0], timeout=0.05)
            pending.pop(0)
        except rospy.ROSException:
            pass


@contextlib.contextmanager
def roscore(home: Path) -> Iterator[dict[str, str]]:
    """A roscore on a free port of 127.0.0.1, ROS_HOME and caches under ``home``; yields the nodes' environment.

    The ROS_ variables are also set in ``os.environ``, for the rospy clients of the benchmark itself.
    Exits when roscore is not installed or does not come up within 30 s.
    """
    if shutil.which("roscore") is None:
        sys.exit("roscore not found; install Debian's ros-core")
    port = free_port()
    paths = [str(REPO / "src"), sysconfig.get_paths()["purelib"], os.environ.get("PYTHONPATH", "")]
    env = dict(
        os.environ,
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(home / "ros"),
        ROS_LOG_DIR=str(home / "ros" / "log"),
        XDG_CACHE_HOME=str(home / "cache"),
        PYTHONPATH=os.pathsep.join(p for p in paths if p),
    )
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    master = spawn(["roscore", "-p", str(port)], env, home / "roscore.log")
    try:
        deadline = time.monotonic() + 30
        while not master_up(env["ROS_MASTER_URI"]):
            if time.monotonic() > deadline or master.poll() is not None:
                sys.exit((home / "roscore.log").read_text(errors="replace"))
            time.sleep(0.05)
        yield env
    finally:
        stop(master)


NODE_SERVICES = ["/get_costmap", "/get_symbolic_location", "/get_costmap_grid"]


def node_ready(
    command: list[str], env: dict[str, str], log: Path, timeout: float = 600.0
) -> tuple[float, float | None]:
    """Start a node and stop it once its services are up: (spawn to services, the node's "start to ready"), s.

    The first figure is seen from outside (the interpreter's start and rospy's registration included); the
    second is what the node's "ready" log line says (None if it says nothing).
    """
    start = time.perf_counter()
    node = spawn(command, env, log)
    try:
        wait_services(NODE_SERVICES, node, log, timeout=timeout)
        elapsed = time.perf_counter() - start
        found = None
        deadline = time.monotonic() + 5.0
        while found is None and time.monotonic() < deadline:  # the line comes right after the services
            found = re.search(r"start to ready (\d+\.\d+) s", log.read_text(errors="replace"))
            time.sleep(0.05)
    finally:
        stop(node)
    return elapsed, float(found.group(1)) if found else None
