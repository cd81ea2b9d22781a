"""Query latency while the served model is refitted continuously, against the same queries on an idle model.

Issue 12 section 2's target: get_costmap p99 during a continuous refit no more than 2x the idle p99.

A SQLite store is filled from a CSV (default the bundled data: 4 groups, 1,008 rows). Then, in rounds that
alternate so that changes of the machine's load hit both alike:

- **idle**: ``--seconds`` of back-to-back get_costmap calls (SPOON, a bowl placed at a new position every
  call, so that no answer comes from the memo) while nothing is refitted;
- **refitting**: the same while a writer keeps the model refitting: it adds 8 rows of one group (cycling
  through the groups), waits until the served model covers them, and adds again at once.

Both are measured twice: through the ROS node (``python -m costmap_learning.adapters.ros.node _store:=...``
on its own roscore, a persistent ServiceProxy, ``~add_demonstrations`` and ``~model_info``), and in process
(a :class:`~costmap_learning.model.live.LiveModel` over the store, ``Placements.costmap`` called directly,
rows added with ``store.add_rows``). The refit runs in the live model's worker process in both.

Run::

    PYTHONPATH=src .venv/bin/python benchmarks/live.py [--csv CSV] [--seconds 4] [--rounds 8] [--runs 3]
        [--no-ros | --no-in-process]

The figures depend on the machine's other load: on a shared machine run it twice and compare.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import itertools
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# This directory holds http.py, which would shadow the standard library's http in the fit's worker processes
# (they inherit sys.path): keep the directory, but last.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.append(str(Path(__file__).resolve().parent))

from _common import percentiles, roscore, spawn, stop, wait_services  # noqa: E402

from costmap_learning.config import FitConfig  # noqa: E402
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA  # noqa: E402
from costmap_learning.model.live import LiveModel  # noqa: E402
from costmap_learning.query import Placements  # noqa: E402
from costmap_learning.store import open_store  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BATCH = 8


def batches(csv_path: Path) -> tuple[list[str], list[list[dict[str, str]]]]:
    """The CSV's header and batches of BATCH rows, each of one group, cycling through the groups."""
    with csv_path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = list(reader.fieldnames or [])
    by_group: dict[tuple[str, ...], list[dict[str, str]]] = {}
    for row in rows:
        key = (row.get("kitchen_name", ""), row.get("human_name", ""), row.get("table_name", ""), row["context"])
        by_group.setdefault(key, []).append(row)
    per_group = [[group[i : i + BATCH] for i in range(0, len(group) - BATCH + 1, BATCH)] for group in by_group.values()]
    out = [batch for round_ in itertools.zip_longest(*per_group) for batch in round_ if batch]
    return header, out


class Writer:
    """Keeps the model refitting: add a batch, wait until the served model covers it, repeat."""

    def __init__(self, add: Callable[[list[dict[str, str]]], int], covered: Callable[[], int], work: list[Any]) -> None:
        self.add, self.covered, self.work = add, covered, itertools.cycle(work)
        self.refits = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        while not self._stop.is_set():
            revision = self.add(next(self.work))
            while self.covered() < revision and not self._stop.is_set():
                time.sleep(0.02)
            self.refits += 1

    def __enter__(self) -> Writer:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        assert self._thread is not None
        self._thread.join()


def measure(
    query: Callable[[int], object], writer: Writer, wait_idle: Callable[[], None], seconds: float, rounds: int
) -> tuple[list[float], list[float]]:
    """Latencies (s) of ``query(i)`` in alternating idle and refitting rounds of ``seconds`` each."""
    calls = itertools.count()
    for _ in range(200):
        query(next(calls))
    idle: list[float] = []
    busy: list[float] = []

    def timed(out: list[float]) -> None:
        end = time.perf_counter() + seconds
        while (start := time.perf_counter()) < end:
            query(next(calls))
            out.append(time.perf_counter() - start)

    for _ in range(rounds):
        wait_idle()
        timed(idle)
        with writer:
            timed(busy)
    return idle, busy


def print_figures(label: str, idle: list[float], busy: list[float], refits: int) -> float:
    """Print the idle and refitting figures; returns p99 refitting / idle."""
    print(label)
    figures = {}
    for name, samples in (("idle", idle), ("during refits", busy)):
        p50, p99 = percentiles(samples)
        ordered = sorted(samples)
        p999 = ordered[min(len(ordered) - 1, round(0.999 * (len(ordered) - 1)))] * 1e3
        figures[name] = (p50, p99)
        extra = f", {refits} refits" if name != "idle" else ""
        print(
            f"  {name:<16} p50 {p50:8.3f} ms   p99 {p99:8.3f} ms   p99.9 {p999:8.3f} ms   "
            f"max {ordered[-1] * 1e3:8.1f} ms   ({len(samples)} calls{extra})"
        )
    (p50_idle, p99_idle), (p50_busy, p99_busy) = figures["idle"], figures["during refits"]
    print(f"  p99 refitting / idle: {p99_busy / p99_idle:.2f}x (target <= 2x); p50: {p50_busy / p50_idle:.2f}x")
    return p99_busy / p99_idle


def measure_runs(
    label: str,
    query: Callable[[int], object],
    writer: Writer,
    wait_idle: Callable[[], None],
    seconds: float,
    rounds: int,
    runs: int,
) -> None:
    """``runs`` measurements of :func:`measure`, each printed, then the spread of their p99 ratios."""
    ratios = []
    for run in range(runs):
        writer.refits = 0
        idle, busy = measure(query, writer, wait_idle, seconds, rounds)
        load = " ".join(f"{v:.2f}" for v in os.getloadavg())
        ratios.append(
            print_figures(f"{label}, run {run + 1} of {runs} (load average {load})", idle, busy, writer.refits)
        )
    if runs > 1:
        ordered = sorted(ratios)
        print(
            f"{label}: p99 refitting / idle over {runs} runs: min {ordered[0]:.2f}x, median "
            f"{statistics.median(ordered):.2f}x, max {ordered[-1]:.2f}x; {sum(r <= 2.0 for r in ratios)} of {runs} "
            "within 2x"
        )


def in_process(
    store_path: Path, header: list[str], work: list[Any], seconds: float, rounds: int, runs: int, home: Path
) -> None:
    store = open_store(store_path)
    live: LiveModel[Placements] = LiveModel(
        store,
        Placements,
        config=FitConfig(),
        store_id=str(store_path),
        state_dir=home / "state-in-process",
        poll_period=0,
    )
    start = time.perf_counter()
    live.start()
    print(f"in process: first model fitted in {time.perf_counter() - start:.1f} s")

    def add(rows: list[dict[str, str]]) -> int:
        revision = int(store.add_rows(rows, source="benchmark").revision)
        live.notify()
        return revision

    writer = Writer(add, lambda: live.current().revision, work)

    def query(i: int) -> object:  # a new position every call: no answer comes from the memo
        placed = [("BOWL", -0.66 + 1e-6 * i, 2.23)]
        return live.current().served.costmap("SPOON", human="ALICE", context="BREAKFAST", placed=placed)

    def wait_idle() -> None:
        live.wait_for_revision(store.revision(), timeout=600)

    try:
        measure_runs("in process: Placements.costmap", query, writer, wait_idle, seconds, rounds, runs)
    finally:
        live.close()
        store.close()


def through_ros(
    store_path: Path, header: list[str], work: list[Any], seconds: float, rounds: int, runs: int, home: Path
) -> None:
    if shutil.which("roscore") is None:
        print("through ROS: skipped, roscore not found (install Debian's ros-core)")
        return
    stack = contextlib.ExitStack()
    processes = []
    try:
        env = stack.enter_context(roscore(home))
        import rospy

        from costmap_learning.srv import (
            AddDemonstrations,
            AddDemonstrationsRequest,
            GetCostmap,
            GetCostmapRequest,
            ModelInfo,
            ModelInfoRequest,
        )

        command = [
            sys.executable,
            "-m",
            "costmap_learning.adapters.ros.node",
            f"_store:={store_path}",
            "_publish_grid:=false",
            "_refit_period:=0",
        ]
        start = time.perf_counter()
        node = spawn(command, env, home / "node.log")
        processes.append(node)
        wait_services(["/get_costmap", "/costmap_learning_node/model_info"], node, home / "node.log", timeout=600)
        print(f"through ROS: node ready in {time.perf_counter() - start:.1f} s (fits its first model)")
        costmap = rospy.ServiceProxy("/get_costmap", GetCostmap, persistent=True)
        add_proxy = rospy.ServiceProxy("/costmap_learning_node/add_demonstrations", AddDemonstrations)
        info = rospy.ServiceProxy("/costmap_learning_node/model_info", ModelInfo)
        request = GetCostmapRequest(
            object_type="SPOON",
            name="ALICE",
            context="BREAKFAST",
            placed_object_types=["BOWL"],
            placed_x_object_positions=[-0.66],
            placed_y_object_positions=[2.23],
        )

        def add(rows: list[dict[str, str]]) -> int:
            values = [r.get(c, "") for r in rows for c in header]
            return int(add_proxy(AddDemonstrationsRequest(columns=header, values=values)).revision)

        def covered() -> int:
            return int(info(ModelInfoRequest()).revision)

        def wait_idle() -> None:
            while True:
                state = info(ModelInfoRequest())
                if state.revision >= state.store_revision and not state.refitting:
                    return
                time.sleep(0.05)

        writer = Writer(add, covered, work)

        def query(i: int) -> object:  # a new position every call: no answer comes from the memo
            request.placed_x_object_positions = [-0.66 + 1e-6 * i]
            return costmap(request)

        measure_runs(
            "through ROS: get_costmap (persistent ServiceProxy)", query, writer, wait_idle, seconds, rounds, runs
        )
        costmap.close()
    finally:
        for process in reversed(processes):
            stop(process)
        stack.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--csv", type=Path, default=DEFAULT_DATA, help="demonstrations (default: the bundled data)")
    parser.add_argument("--seconds", type=float, default=4.0, help="seconds of calls per round and condition")
    parser.add_argument("--rounds", type=int, default=8, help="alternating idle/refitting rounds")
    parser.add_argument("--runs", type=int, default=1, help="measurements (of --rounds each) on the same node")
    parser.add_argument("--no-ros", action="store_true", help="only the in-process measurement")
    parser.add_argument("--no-in-process", action="store_true", help="only the measurement through ROS")
    args = parser.parse_args()
    header, work = batches(args.csv)
    print(f"data: {args.csv}; {len(work)} batches of {BATCH} rows, each added again and again; cores: {os.cpu_count()}")
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (a shared machine shows it)")
    home = Path(tempfile.mkdtemp(prefix="costmap_learning_live_bench_"))
    try:
        for run in ([] if args.no_ros else [through_ros]) + ([] if args.no_in_process else [in_process]):
            store_path = home / f"{run.__name__}.sqlite"
            with open_store(store_path) as store:
                store.import_csv(args.csv)
            run(store_path, header, work, args.seconds, args.rounds, args.runs, home)
    finally:
        shutil.rmtree(home, ignore_errors=True)
    print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
