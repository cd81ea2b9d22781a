"""Ctrl-C stops the node at once: while it fits (exit 130) and while it serves (exit 0), quietly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[3]
COMMAND = [sys.executable, "-m", "costmap_learning", "ros"]


@pytest.fixture(scope="module")
def many_groups(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config

    path = tmp_path_factory.mktemp("interrupt") / "many.csv"
    generate_demonstrations(large_generator_config(60)).write_csv(path)
    return path


def _start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen(
            [*COMMAND, *args],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )


def _interrupt(process: subprocess.Popen[bytes]) -> int:
    os.killpg(process.pid, signal.SIGINT)  # as Ctrl-C in the node's terminal: the whole group
    try:
        return process.wait(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)


def test_ctrl_c_while_fitting_exits_130_at_once(roscore: dict[str, str], many_groups: Path, tmp_path: Path) -> None:
    log = tmp_path / "node.log"
    node = _start(["--data", str(many_groups), "--no-cache", "__ns:=/interrupted"], roscore, log)
    deadline = time.monotonic() + 60
    while "parameters:" not in log.read_text(errors="replace"):  # started, now fitting 60 groups (~6 s)
        assert node.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
        time.sleep(0.05)
    time.sleep(1.0)
    started = time.monotonic()
    code = _interrupt(node)
    text = log.read_text(errors="replace")
    assert code == 130, text
    assert time.monotonic() - started < 15, text
    assert "interrupted while loading the model" in text
    assert "Traceback" not in text
    assert "ready" not in text


def test_ctrl_c_while_serving_is_a_clean_shutdown(roscore: dict[str, str], tmp_path: Path) -> None:
    log = tmp_path / "node.log"
    node = _start(["__ns:=/serving"], roscore, log)
    deadline = time.monotonic() + 120
    while "ready" not in log.read_text(errors="replace"):
        assert node.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
        time.sleep(0.1)
    code = _interrupt(node)
    text = log.read_text(errors="replace")
    assert code == 0, text
    assert "Traceback" not in text
