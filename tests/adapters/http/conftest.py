"""Fixtures for the HTTP adapter's tests: a live ``costmap-learning serve`` on a free loopback port.

``live_server`` (session scope) starts ``python -m costmap_learning serve`` on the bundled data, with a
temporary model cache, in its own process session, waits until ``/api/health`` answers, yields a
:class:`LiveServer`, and stops the process by its PID (SIGINT, then SIGTERM, then SIGKILL, each with a
bounded wait). :func:`start_live_server` (fixture ``live_server_factory``) does the same for other flags, as a
context manager.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

START_TIMEOUT = 240.0
"""Seconds to wait for the server's first health answer (it fits the bundled data first, on a busy machine)."""

STOP_TIMEOUT = 10.0


@dataclass(frozen=True)
class LiveServer:
    """A running ``costmap-learning serve``: its base URL (``http://127.0.0.1:PORT``), port and PID."""

    url: str
    port: int
    pid: int
    log: Path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _stop(process: subprocess.Popen[bytes]) -> None:
    """Stop the server by its PID: SIGINT (uvicorn's clean shutdown), then SIGTERM, then SIGKILL."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(process.pid, sig)
        try:
            process.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            continue


@contextlib.contextmanager
def start_live_server(
    *args: str, env: Mapping[str, str] | None = None, cache_dir: Path | None = None
) -> Iterator[LiveServer]:
    """Run ``costmap-learning serve ARGS --port P`` until the block ends.

    Parameters
    ----------
    *args : str
        Extra flags (``--model M``, ``--token T``, ...).
    env : mapping, optional
        Extra environment variables.
    cache_dir : path, optional
        The model cache (``COSTMAP_LEARNING_CACHE``); a temporary directory by default.
    """
    with contextlib.ExitStack() as stack:
        if cache_dir is None:
            cache_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="costmap-http-cache-")))
        log_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="costmap-http-log-")))
        port = free_port()
        log = log_dir / "serve.log"
        environment = {**os.environ, "COSTMAP_LEARNING_CACHE": str(cache_dir), **(env or {})}
        command = [sys.executable, "-m", "costmap_learning", "serve", "--host", "127.0.0.1", "--port", str(port), *args]
        with log.open("wb") as out:
            process = subprocess.Popen(
                command, stdout=out, stderr=subprocess.STDOUT, env=environment, start_new_session=True
            )
        stack.callback(_stop, process)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            if process.poll() is not None:
                pytest.fail(f"`{' '.join(command)}` exited with {process.returncode}:\n{log.read_text()}")
            try:
                if httpx.get(url + "/api/health", timeout=5.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the server did not answer within {START_TIMEOUT} s:\n{log.read_text()}")
            time.sleep(0.2)
        yield LiveServer(url=url, port=port, pid=process.pid, log=log)


@pytest.fixture(scope="session")
def live_server_factory() -> Any:
    """:func:`start_live_server`, for tests that need a server with other flags."""
    return start_live_server


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """``costmap-learning serve`` on the bundled data, on a free port of 127.0.0.1, for the whole session."""
    with start_live_server(cache_dir=tmp_path_factory.mktemp("http-cache")) as server:
        yield server
