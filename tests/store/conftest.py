"""Fixtures of the store tests: ``store_url``, one fresh store per test on SQLite and on PostgreSQL.

The PostgreSQL server is Debian's (``/usr/lib/postgresql/<version>/bin``), started once per session: ``initdb``
makes a cluster in a temporary directory, ``postgres`` serves it on a free loopback port with its unix socket
in that directory, and it is stopped by PID at the end. PostgreSQL refuses to run as root, so as root both run
as the ``postgres`` system user (``nobody`` when there is none), which owns the directory. The tests skip,
saying why, only when the binaries are absent.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

PG_ROOT = Path("/usr/lib/postgresql")


def postgres_bindir() -> Path | None:
    """The newest ``/usr/lib/postgresql/<version>/bin`` that has ``initdb`` and ``postgres``, if any."""
    found = [
        d / "bin"
        for d in (PG_ROOT.iterdir() if PG_ROOT.is_dir() else [])
        if (d / "bin" / "initdb").is_file() and (d / "bin" / "postgres").is_file()
    ]
    return max(found, key=lambda b: [int(p) if p.isdigit() else 0 for p in b.parent.name.split(".")], default=None)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _unprivileged() -> dict[str, Any]:
    """Popen arguments that run a child as an unprivileged user when we are root (else none)."""
    if os.geteuid() != 0:
        return {}
    for name in ("postgres", "nobody"):
        with contextlib.suppress(KeyError):
            entry = pwd.getpwnam(name)
            return {"user": entry.pw_uid, "group": entry.pw_gid, "extra_groups": []}
    raise RuntimeError("running as root, and neither a 'postgres' nor a 'nobody' user exists to run PostgreSQL as")


@dataclass
class PostgresServer:
    """A running PostgreSQL server of the test session."""

    host: str
    port: int
    pid: int
    directory: Path
    user: str = "postgres"
    _names: Iterator[int] = field(default_factory=itertools.count)

    def url(self, database: str = "postgres") -> str:
        """A ``postgresql://`` URL of ``database`` on this server."""
        return f"postgresql://{self.user}@{self.host}:{self.port}/{database}"

    def new_database(self, prefix: str = "store") -> str:
        """Create an empty database and return its URL."""
        import psycopg

        name = f"{prefix}_{os.getpid()}_{next(self._names)}"
        with psycopg.connect(host=self.host, port=self.port, user=self.user, dbname="postgres", autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


def _wait_ready(server: PostgresServer, proc: subprocess.Popen[bytes], log: Path) -> None:
    import psycopg

    deadline = time.monotonic() + 60
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"postgres exited with {proc.returncode}:\n{log.read_text(errors='replace')[-3000:]}")
        try:
            with psycopg.connect(host=server.host, port=server.port, user=server.user, dbname="postgres"):
                return
        except psycopg.OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@contextlib.contextmanager
def start_postgres() -> Iterator[PostgresServer]:
    """Start a throw-away PostgreSQL cluster (see the module docstring); stop it by PID and delete it after."""
    bindir = postgres_bindir()
    if bindir is None:
        pytest.skip(
            f"PostgreSQL binaries not found under {PG_ROOT}/*/bin (Debian's postgresql package; "
            "scripts/install.sh installs it)"
        )
    as_user = _unprivileged()
    # Not under pytest's tmp dir: that is private to root (0700), and the postgres user must reach its files.
    directory = Path(tempfile.mkdtemp(prefix="costmap-learning-pg-"))
    proc: subprocess.Popen[bytes] | None = None
    try:
        if as_user:
            os.chown(directory, as_user["user"], as_user["group"])
        data, sockets, log = directory / "data", directory / "sockets", directory / "postgres.log"
        run = {"env": {**os.environ, "LC_ALL": "C"}, "cwd": directory, **as_user}
        subprocess.run(
            [bindir / "initdb", "-D", data, "-U", "postgres", "--auth=trust", "-E", "UTF8", "--no-locale", "-N"],
            check=True,
            capture_output=True,
            timeout=120,
            **run,
        )
        subprocess.run(["mkdir", "-m", "700", sockets], check=True, **run)
        port = free_port()
        with log.open("wb") as log_file:
            settings = ["fsync=off", "full_page_writes=off", "shared_buffers=16MB", "max_connections=60"]
            proc = subprocess.Popen(
                [bindir / "postgres", "-D", data, "-k", sockets, "-h", "127.0.0.1", "-p", str(port)]
                + [arg for setting in settings for arg in ("-c", setting)],
                stdout=log_file,
                stderr=subprocess.STDOUT,
                **run,
            )
        server = PostgresServer("127.0.0.1", port, proc.pid, directory)
        _wait_ready(server, proc, log)
        yield server
    finally:
        if proc is not None and proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)  # "fast" shutdown: ends the sessions, then stops
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)
        shutil.rmtree(directory, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """One PostgreSQL server for the whole session (skips when Debian's binaries are absent)."""
    with start_postgres() as server:
        yield server


@pytest.fixture(params=["sqlite", "postgresql"])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """The URL of a fresh, empty store: a SQLite file in ``tmp_path``, or a new database on the session's server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'store.db'}"
    server: PostgresServer = request.getfixturevalue("postgres_server")
    return server.new_database()


__all__ = ["PostgresServer", "free_port", "postgres_bindir", "start_postgres"]
