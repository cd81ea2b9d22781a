"""The README's ROS blocks as written: ``<!-- runnable with a master -->`` and ``<!-- runnable with a node -->``.

Each block runs in a fresh shell in a temporary copy of the repository (see ``tests/test_readme.py``), with
a roscore of its own on a free port of 127.0.0.1; for "with a node", ``.venv/bin/costmap-learning ros`` on
the bundled data is started first and its services awaited, as a user would have it running in another
terminal. Whatever a block leaves running in the background (``rosrun … &``) is stopped with its process
group afterwards.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT = 120.0


def _readme_module() -> ModuleType:
    """``tests/test_readme.py``, loaded by path (test modules are not a package)."""
    spec = importlib.util.spec_from_file_location("readme_blocks", REPO / "tests" / "test_readme.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["readme_blocks"] = module
    spec.loader.exec_module(module)
    return module


readme = _readme_module()
ROS_BLOCKS = [b for b in readme.BLOCKS if b.mark in ("runnable with a master", "runnable with a node")]
repo_copy = readme.repo_copy  # the same fixture: a copy with ../shared beside it and the venv


def test_the_readme_has_ros_blocks_to_run() -> None:
    assert {b.mark for b in ROS_BLOCKS} == {"runnable with a master", "runnable with a node"}


@pytest.fixture
def master(ros_tools: SimpleNamespace, tmp_path: Path) -> Iterator[dict[str, str]]:
    """A roscore of this test's own; yields the ROS variables that reach it."""
    executable = shutil.which("roscore")
    if executable is None:
        pytest.skip("roscore not found; install Debian's ros-core package")
    port = ros_tools.free_port()
    env = ros_tools.ros_environment(port, tmp_path)
    process = subprocess.Popen(
        [executable, "-p", str(port)],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 30.0
        while not ros_tools.master_is_up(env["ROS_MASTER_URI"]):
            assert process.poll() is None and time.monotonic() < deadline, "roscore did not come up"
            time.sleep(0.1)
        yield {k: v for k, v in env.items() if k.startswith("ROS_")}
    finally:
        ros_tools.stop_process_group(process)


def _stop_group_members(pgid: int) -> None:
    """Stop the processes left in a process group whose leader has exited: SIGINT, then SIGKILL."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def _service_is_up(uri: str, name: str) -> bool:
    try:
        code, _, _ = xmlrpc.client.ServerProxy(uri).lookupService("/readme_test", name)
        return bool(code == 1)
    except (OSError, xmlrpc.client.Error):
        return False


@pytest.mark.parametrize("block", ROS_BLOCKS, ids=lambda b: f"line{b.line}")
def test_ros_block_runs_as_written(
    block: Any, repo_copy: Path, master: dict[str, str], ros_tools: SimpleNamespace, tmp_path: Path
) -> None:
    env = readme.fresh_shell_env(repo_copy, tmp_path / "home")
    env.update(master)
    node = None
    if block.mark == "runnable with a node":
        log = (tmp_path / "node.log").open("wb")
        node = subprocess.Popen(
            [str(repo_copy / ".venv" / "bin" / "costmap-learning"), "ros"],
            cwd=repo_copy,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + START_TIMEOUT
        while not _service_is_up(master["ROS_MASTER_URI"], "/get_costmap_grid"):
            assert node.poll() is None and time.monotonic() < deadline, (tmp_path / "node.log").read_text()
            time.sleep(0.2)
    # Files, not pipes: what the block starts with `&` keeps its output open after the shell exits.
    out_path, err_path = tmp_path / "block.out", tmp_path / "block.err"
    with out_path.open("wb") as out_file, err_path.open("wb") as err_file:
        shell = subprocess.Popen(
            ["bash", "-eo", "pipefail", "-c", block.text],
            cwd=repo_copy,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out_file,
            stderr=err_file,
            start_new_session=True,
        )
        try:
            shell.wait(timeout=600)
        finally:
            ros_tools.stop_process_group(shell)
            _stop_group_members(shell.pid)  # what the block started with `&` outlives the shell
            if node is not None:
                ros_tools.stop_process_group(node)
    out = out_path.read_text(errors="replace")
    err = err_path.read_text(errors="replace")
    assert shell.returncode == 0, (
        f"README line {block.line} failed with exit {shell.returncode}:\n{block.text}\n"
        f"--- stdout ---\n{out[-3000:]}\n--- stderr ---\n{err[-3000:]}"
    )
    if "rosservice call" in block.text:
        assert "location:" in out or "means:" in out, out
