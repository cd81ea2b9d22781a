"""Fitting at scale: wall time, peak memory, first progress line, and how they grow with the groups.

Prints, one line per figure:

- the time to fit the real data in-process, wall and CPU seconds (median and spread over 5 runs; target < 1 s;
  on a loaded machine the CPU seconds are the wall time it would take alone);
- for each size N of generated groups (``generate --groups N``), the CPU time to parse the CSV, and
  ``costmap-learning fit CSV --no-cache``
  run as a user runs it: its wall time, the delay of its first stderr line (the progress, target <= 1 s),
  its CPU seconds (command and workers; the wall time on 2 idle cores is about half), and the peak memory
  of the command and its worker processes together, as RSS (shared pages counted in every process; sampled
  every 100 ms) and PSS (shared pages split: the memory really held; sampled every second, as reading it
  costs CPU); targets at 1,000 groups: <= 60 s and <= 500 MB;
- the log-log slopes of wall time and peak memory against N between the smallest and largest size
  (1.0 is linear).

The method is the config's default (``place_settings``) unless ``--method`` says otherwise.

With ``--dask`` the fits run on a local Dask cluster (2 worker processes of one thread each, started by this
script) through ``fit --scheduler``, by default at 1,000 and 10,000 groups; the workers' memory is printed
apart. A fit that has not finished within its time budget (``--budget``; with ``--dask`` 1,200 s above 1,000
groups) is interrupted, and the line says how many groups it had fitted by then.

Run: ``.venv/bin/python benchmarks/fit.py [--sizes 100 300 1000 3000] [--method regularised] [--dask]
[--budget SECONDS] [--keep-csv DIR]``.
Timings on a shared machine are pessimistic: the script prints the load average next to them.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple

# The script's directory goes last on the path, not first: benchmarks/http.py would otherwise shadow the
# standard library's http here and in every worker process (which inherit the path), and workers that die
# on import leave a process pool waiting for ever.
sys.path.append(sys.path.pop(0))

from _common import REAL_DATA

from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.model.cache import fit_from_file

CLI = Path(sys.executable).with_name("costmap-learning")

ROW_BY_ROW_MAX_BYTES = 60e6
"""Files larger than this (about 1,300 generated groups) are parsed column-wise only in :func:`parse_line`."""

DASK_BUDGET_S = 1200.0
"""Seconds a ``--dask`` fit above 1,000 groups may take before it is stopped and the groups it reached printed."""


def tree_memory(pid: int, cpu: dict[int, float], *, pss: bool = True) -> tuple[int, int]:
    """(RSS, PSS) bytes of a process and all its descendants; records each one's CPU seconds in ``cpu``.

    RSS counts pages shared by the forked workers once per process; PSS splits them among the processes
    that share them, so its sum is the memory the fit really holds. PSS needs each process's smaps, about
    3 ms of CPU a process; with ``pss=False`` it is not read (0 is returned for it).
    """
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0, 0
    rss = shared = 0
    for p in procs:
        try:
            info = p.memory_full_info() if pss else p.memory_info()
            times = p.cpu_times()
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        rss += info.rss
        shared += getattr(info, "pss", info.rss) if pss else 0
        cpu[p.pid] = times.user + times.system
    return rss, shared


class PeakSampler:
    """Samples the memory of some process trees every ``interval`` seconds in a thread; keeps the peaks.

    RSS is read at every sample (cheap); PSS only every ``pss_every`` samples, since reading it costs the
    2-core machine CPU that the fit being measured would otherwise have (about 15 ms a sample of 5
    processes). Also keeps the last CPU seconds seen of every process of the trees (workers that are gone
    keep theirs).
    """

    def __init__(self, pids: list[int], interval: float = 0.1, pss_every: int = 10) -> None:
        self.pids = pids
        self.interval = interval
        self.pss_every = pss_every
        self.peak = 0
        self.peak_pss = 0
        self.cpu: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        count = 0
        while not self._stop.is_set():
            pss = count % self.pss_every == 0
            sizes = [tree_memory(p, self.cpu, pss=pss) for p in self.pids]
            self.peak = max(self.peak, sum(r for r, _ in sizes))
            if pss:
                self.peak_pss = max(self.peak_pss, sum(q for _, q in sizes))
            count += 1
            self._stop.wait(self.interval)

    @property
    def cpu_seconds(self) -> float:
        return sum(self.cpu.values())

    def __enter__(self) -> PeakSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


class FitRun(NamedTuple):
    """What one ``fit`` command took: seconds, its first stderr line and when, peak bytes, CPU seconds.

    ``reached`` is ``(groups done, seconds)`` of the last progress line when the run was stopped at its time
    budget, else ``None``.
    """

    wall: float
    first: float
    line: str
    rss: int
    pss: int
    cpu: float
    reached: tuple[int, float] | None = None


_PROGRESS = re.compile(r"fitting: (\d+) of (\d+) groups")


def run_fit_cli(
    csv: Path, method: str, cache: Path, scheduler: str | None = None, budget: float | None = None
) -> FitRun:
    """Run ``costmap-learning fit CSV --no-cache`` as a user would, and what it took.

    With a ``budget`` (seconds), a fit still running then is interrupted (SIGINT, as a Ctrl-C: it stops its
    workers) and the run reports the groups its last progress line had reached.
    """
    argv = [str(CLI), "fit", str(csv), "--no-cache", "--method", method]
    if scheduler:
        argv += ["--scheduler", scheduler]
    env = {**os.environ, "COSTMAP_LEARNING_CACHE": str(cache)}
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)
    first_at = math.nan
    first_line = ""
    stopped = threading.Event()

    def stop() -> None:
        if proc.poll() is None:
            stopped.set()
            proc.send_signal(signal.SIGINT)

    timer = threading.Timer(budget, stop) if budget else None
    last: tuple[int, float] = (0, 0.0)
    tail: list[str] = []  # the last stderr lines, printed if the fit fails
    with PeakSampler([proc.pid]) as sampler:
        if timer is not None:
            timer.start()
        assert proc.stderr is not None
        for line in proc.stderr:
            now = time.perf_counter() - start
            if not first_line:
                first_at = now
                first_line = line.strip()
            if match := _PROGRESS.search(line):
                last = (int(match.group(1)), now)
            tail = [*tail[-4:], line.rstrip()]
        code = proc.wait()
    if timer is not None:
        timer.cancel()
    wall = time.perf_counter() - start
    if stopped.is_set():
        return FitRun(wall, first_at, first_line, sampler.peak, sampler.peak_pss, sampler.cpu_seconds, last)
    if code != 0:
        raise SystemExit(f"fit of {csv} failed with exit code {code} after {wall:.0f} s:\n" + "\n".join(tail))
    return FitRun(wall, first_at, first_line, sampler.peak, sampler.peak_pss, sampler.cpu_seconds)


def parse_line(csv: Path) -> str:
    """CPU seconds to parse the CSV in-process: the column-wise fast path, and the row-by-row loader."""
    from costmap_learning.config import LoaderConfig
    from costmap_learning.demonstrations import csv_loader
    from costmap_learning.demonstrations.fast_csv import parse_fast

    raw, config = csv.read_bytes(), LoaderConfig()
    start = time.process_time()
    assert parse_fast(raw, csv.name, config) is not None
    fast = time.process_time() - start
    line = f"parse {csv.stat().st_size / 1e6:.0f} MB CSV: {fast:.2f} s CPU (column-wise)"
    if len(raw) > ROW_BY_ROW_MAX_BYTES:  # minutes and gigabytes of row dicts, and not what a fit runs
        return line + f", row by row not timed above {ROW_BY_ROW_MAX_BYTES / 1e6:.0f} MB"
    start = time.process_time()
    header, cells = csv_loader.read_csv_cells(raw, csv.name, config)
    csv_loader.demonstrations_from_cells(cells, csv.name, config, episode=config.columns.episode in header)
    slow = time.process_time() - start
    return line + f", {slow:.2f} s (row by row)"


def slope(xs: list[float], ys: list[float]) -> float:
    """The log-log slope between the first and the last point."""
    return (math.log(ys[-1]) - math.log(ys[0])) / (math.log(xs[-1]) - math.log(xs[0]))


def load_average() -> str:
    try:
        one, five, _ = os.getloadavg()
    except OSError:
        return "load average unknown"
    return f"load average {one:.1f} / {five:.1f} (1 / 5 min) on {os.cpu_count()} cores"


def fit_real_data() -> None:
    fit_from_file(None)  # warm imports and caches once, untimed
    if not REAL_DATA.is_file():
        print(f"fit real data: skipped, {REAL_DATA} not found")
        return
    for method in dict.fromkeys((FitConfig().method, "regularised", "thesis")):
        runs, cpus = [], []
        for _ in range(5):
            start, cpu = time.perf_counter(), time.process_time()
            fit_from_file(REAL_DATA, Config(fit=FitConfig(method=method)))  # one group: fitted in this process
            runs.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
        print(
            f"fit real data ({REAL_DATA.name}, {method}, in-process): wall median {statistics.median(runs):.3f} s, "
            f"min {min(runs):.3f} s, max {max(runs):.3f} s; CPU median {statistics.median(cpus):.3f} s, "
            f"min {min(cpus):.3f} s over 5 runs"
        )


def generated_csv(n: int, directory: Path) -> tuple[Path, int, int]:
    """(CSV, groups, rows) of ``generate --groups n`` (seed 0) in ``directory``; an earlier run's file is reused.

    The counts are kept beside the CSV (``groupsN.counts``), written after it, so a file cut short by a stopped
    run has no counts and is generated again.
    """
    csv, counts = directory / f"groups{n}.csv", directory / f"groups{n}.counts"
    if csv.is_file() and counts.is_file():
        groups, rows = (int(v) for v in counts.read_text().split())
        return csv, groups, rows
    generated = generate_demonstrations(large_generator_config(n, seed=0))
    generated.write_csv(csv)
    groups, rows = len(generated.seats), len(generated.rows)
    counts.write_text(f"{groups} {rows}\n")
    return csv, groups, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes", type=int, nargs="+", help="group counts (default 100 300 1000 3000; --dask: 1000 10000)"
    )
    parser.add_argument(
        "--method", default=FitConfig().method, help=f"fitting method (default {FitConfig().method}, the config's)"
    )
    parser.add_argument("--dask", action="store_true", help="fit on a local Dask cluster through fit --scheduler")
    parser.add_argument(
        "--budget",
        type=float,
        help="seconds a fit may take; one still running then is interrupted and the groups it reached are "
        "printed (default: none; with --dask, 1200 s for sizes above 1,000)",
    )
    parser.add_argument("--skip-real", action="store_true", help="do not time the real data")
    parser.add_argument(
        "--keep-csv",
        metavar="DIR",
        help="write the generated CSVs to DIR and keep them; a later run reuses them instead of generating again",
    )
    args = parser.parse_args()
    sizes = args.sizes or ([1000, 10000] if args.dask else [100, 300, 1000, 3000])
    print(load_average())
    if not args.skip_real:
        fit_real_data()

    cluster = None
    if args.dask:
        from distributed import LocalCluster

        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        print(f"local Dask cluster at {cluster.scheduler_address}: 2 worker processes x 1 thread")
    walls: list[float] = []
    peaks: list[float] = []
    rss_peaks: list[float] = []
    cpus: list[float] = []
    counts: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            csv, groups, rows = generated_csv(n, Path(args.keep_csv) if args.keep_csv else Path(tmp))
            print(parse_line(csv))
            address = cluster.scheduler_address if cluster is not None else None
            worker_pids = [w.process.pid for w in cluster.workers.values()] if cluster is not None else []
            budget = args.budget if args.budget or not args.dask or n <= 1000 else DASK_BUDGET_S
            with PeakSampler(worker_pids) as workers:
                r = run_fit_cli(csv, args.method, Path(tmp) / "cache", address, budget)
            wall, cpu = r.wall, r.cpu + workers.cpu_seconds
            if r.reached is not None:
                done, at = r.reached
                print(
                    f"fit {groups} groups ({rows} rows, {args.method}{', on Dask' if cluster else ''}): NOT FINISHED "
                    f"within the {budget:.0f} s budget: {done} of {groups} groups fitted after {at:.0f} s "
                    f"({at / max(done, 1) * 1e3:.0f} ms per group; all {groups} would take about "
                    f"{at / max(done, 1) * groups:.0f} s); CPU {cpu:.1f} s; peak memory RSS {r.rss / 2**20:.0f} MiB, "
                    f"PSS {r.pss / 2**20:.0f} MiB"
                    + (f"; Dask workers RSS {workers.peak / 2**20:.0f} MiB" if cluster is not None else "")
                )
                if not args.keep_csv:
                    csv.unlink()
                continue
            walls.append(wall)
            peaks.append(float(r.pss))
            rss_peaks.append(float(r.rss))
            cpus.append(cpu)
            counts.append(float(groups))
            extra = (
                f"; Dask workers: peak RSS {workers.peak / 2**20:.0f} MiB, PSS {workers.peak_pss / 2**20:.0f} MiB"
                if cluster is not None
                else ""
            )
            print(
                f"fit {groups} groups ({rows} rows, {csv.stat().st_size / 1e6:.0f} MB CSV, {args.method}"
                f"{', on Dask' if cluster else ', 2 local workers'}): wall {wall:.1f} s "
                f"({wall / groups * 1e3:.0f} ms per group), CPU {cpu:.1f} s ({cpu / groups * 1e3:.0f} ms per group, "
                f"{cpu / 2:.1f} s on 2 idle cores); first stderr line after {r.first:.2f} s "
                f"({r.line[:50]!r}); peak memory of the command and its workers: "
                f"RSS {r.rss / 2**20:.0f} MiB, PSS {r.pss / 2**20:.0f} MiB{extra}"
            )
            if not args.keep_csv:
                csv.unlink()
    if len(counts) >= 2:
        print(
            f"growth from {counts[0]:.0f} to {counts[-1]:.0f} groups (log-log slope, 1.0 = linear): "
            f"wall {slope(counts, walls):.2f}, CPU {slope(counts, cpus):.2f}, peak PSS {slope(counts, peaks):.2f}, "
            f"peak RSS {slope(counts, rss_peaks):.2f}"
        )
    print(load_average())
    if cluster is not None:
        cluster.close()


if __name__ == "__main__":
    main()
