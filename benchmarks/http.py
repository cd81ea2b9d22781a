"""HTTP API latency against the floor of a trivial route on the same server (issue 13 §1).

Run: ``.venv/bin/python benchmarks/http.py [--n 1000]``

Starts ``costmap-learning serve`` (uvicorn, one worker) on a free loopback port on the real data (the
bundled data without it), then times, over one keep-alive connection (one ``httpx.Client``) and interleaved
so that both see the same machine load:

- the floor: ``GET /api/_ping``, a route that returns ``{"ok": true}``;
- ``POST /api/costmap`` for SPOON with nothing placed and with four objects placed.

It prints p50 and p99 of each, and the costmap p50 over the floor p50 (target: at most 3).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# This file is named http.py, so its directory must not be on sys.path when the standard library's `http`
# package is imported (by httpx); _common is loaded after it.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

import httpx  # noqa: E402

sys.path.append(str(_HERE))

from _common import REAL_DATA, percentiles, report  # noqa: E402

TARGET = 3.0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def main() -> None:
    """Start the server, time the floor and the costmap requests, print the figures, stop the server."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="timed requests of each kind (default: 1000)")
    args = parser.parse_args()

    data = REAL_DATA if REAL_DATA.is_file() else None
    group = {} if data else {"human": "ALICE", "context": "BREAKFAST"}
    placed = (
        [("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21), ("CUP", -0.9, 1.0), ("MILK", -0.88, 1.5)]
        if data
        else [("BOWL", -0.65, 2.22), ("CUP", -0.75, 2.4), ("PLATE", -0.66, 2.27), ("MILK", -0.9, 1.8)]
    )
    port = _free_port()
    command = [sys.executable, "-m", "costmap_learning", "serve", "-q", "--port", str(port)]
    if data:
        command += ["--data", str(data)]
    with tempfile.TemporaryFile() as log:
        server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            url = f"http://127.0.0.1:{port}"
            start = time.monotonic()
            while True:
                if server.poll() is not None:
                    log.seek(0)
                    sys.exit(f"the server exited with {server.returncode}:\n{log.read().decode(errors='replace')}")
                try:
                    if httpx.get(url + "/api/health", timeout=5).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() - start > 300:
                    sys.exit("the server did not answer within 300 s")
                time.sleep(0.2)
            print(f"data: {data or 'bundled generated data'}; server: {' '.join(command[1:])}")
            print(f"server ready after {time.monotonic() - start:.1f} s (fit or cache load included)")
            _measure(url, args.n, group, placed)
        finally:
            os.kill(server.pid, signal.SIGINT)
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()


def _measure(url: str, n: int, group: dict[str, str], placed: list[tuple[str, float, float]]) -> None:
    nothing = {"object_type": "SPOON", **group}
    four = {**nothing, "placed": [{"object_type": t, "x": x, "y": y} for t, x, y in placed]}
    kinds = {
        "GET /api/_ping (floor)": lambda c: c.get("/api/_ping"),
        "POST /api/costmap SPOON, nothing placed": lambda c: c.post("/api/costmap", json=nothing),
        "POST /api/costmap SPOON, 4 placed": lambda c: c.post("/api/costmap", json=four),
    }
    times: dict[str, list[float]] = {name: [] for name in kinds}
    with httpx.Client(base_url=url, timeout=30) as client:  # one keep-alive connection
        for call in kinds.values():
            for _ in range(50):
                response = call(client)
                response.raise_for_status()
        for _ in range(n):
            for name, call in kinds.items():
                t0 = time.perf_counter()
                response = call(client)
                times[name].append(time.perf_counter() - t0)
                if response.status_code != 200:
                    sys.exit(f"{name}: {response.status_code} {response.text}")
    for name, samples in times.items():
        report(name, samples)
    floor = percentiles(times["GET /api/_ping (floor)"])[0]
    for name in list(kinds)[1:]:
        ratio = percentiles(times[name])[0] / floor
        verdict = "PASS" if ratio <= TARGET else "FAIL"
        print(f"{name}: p50 / floor p50 = {ratio:.2f} (target <= {TARGET:g}: {verdict})")


if __name__ == "__main__":
    main()
