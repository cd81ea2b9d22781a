"""Demonstration store figures: import, re-import, load, export and add latency on SQLite (and PostgreSQL).

Usage::

    .venv/bin/python benchmarks/store.py                      # 100 generated groups, SQLite
    .venv/bin/python benchmarks/store.py --groups 1000 --start-postgres   # also a throw-away PostgreSQL server
    .venv/bin/python benchmarks/store.py --postgres postgresql://user@host/db   # an existing (empty) database

Prints one line per figure (wall and CPU time of this process; the database server's CPU is not in it). The
export of every store is checked against the generated file, byte for byte.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from _common import report, time_calls

from costmap_learning.demonstrations import load_demonstrations
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.store import open_store

ROW = {
    "kitchen_name": "KITCHEN",
    "human_name": "BENCH",
    "context": "BREAKFAST",
    "table_name": "rectangular_table",
    "object-type": "Cup",
    "from-location": "Drawer",
    "from-x": "1.0",
    "from-y": "2.0",
    "from-orient": "0.0",
    "to-location": "IslandArea",
    "to-x": "-0.7",
    "to-y": "1.3",
    "to-orient": "1.5",
    "arm": "LEFT",
}


@contextlib.contextmanager
def throwaway_postgres() -> Iterator[str]:
    """A PostgreSQL server started as the tests start it (tests/store/conftest.py); yields a database URL."""
    path = Path(__file__).resolve().parents[1] / "tests" / "store" / "conftest.py"
    spec = importlib.util.spec_from_file_location("store_test_fixtures", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    with module.start_postgres() as server:
        yield server.new_database("bench")


def seconds(label: str, fn: object) -> object:
    """Run ``fn`` once; print its wall time and this process's CPU time (steadier on a shared machine)."""
    start, cpu = time.perf_counter(), time.process_time()
    result = fn()  # type: ignore[operator]
    print(f"{label:<52} {time.perf_counter() - start:9.3f} s wall {time.process_time() - cpu:9.3f} s CPU")
    return result


def bench(url: str, csv_path: Path, rows: int, tmp: Path, calls: int) -> None:
    print(f"-- {url.split('@')[-1]}")
    with open_store(url) as store:
        result = seconds(f"import {rows} rows", lambda: store.import_csv(csv_path))
        print(f"{'':<52} {result}")
        seconds(f"re-import {rows} rows (all skipped)", lambda: store.import_csv(csv_path))
        demos = seconds("load (all rows)", store.load)
        seconds("CSV loader on the same file, for comparison", lambda: load_demonstrations(csv_path))
        group = demos.group_keys()[0]  # type: ignore[attr-defined]
        seconds("load one group", lambda: store.load([group]))
        exported = tmp / "exported.csv"
        seconds("export", lambda: store.export_csv(exported))
        assert exported.read_bytes() == csv_path.read_bytes(), "export differs from the imported file"
        report(
            "add_rows, 10 rows, until committed",
            time_calls(lambda: store.add_rows([ROW] * 10, source="bench"), calls, warmup=3),
        )
        report("content_version()", time_calls(store.content_version, calls))
        revision = store.revision()
        report(
            "groups_changed_since(revision - 1)", time_calls(lambda: store.groups_changed_since(revision - 1), calls)
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--groups", type=int, default=100, help="generated groups (default 100)")
    parser.add_argument("--calls", type=int, default=100, help="timed calls per latency figure (default 100)")
    parser.add_argument("--postgres", metavar="URL", help="also an existing, empty PostgreSQL database")
    parser.add_argument("--start-postgres", action="store_true", help="also a throw-away PostgreSQL server")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        csv_path = tmp / "generated.csv"
        generated = generate_demonstrations(large_generator_config(args.groups, seed=0))
        generated.write_csv(csv_path)
        rows = len(generated.rows)
        print(f"{rows} generated rows in {len(generated.seats)} groups; load average {os.getloadavg()[0]:.1f}")
        bench(str(tmp / "bench.db"), csv_path, rows, tmp, args.calls)
        if args.postgres:
            bench(args.postgres, csv_path, rows, tmp, args.calls)
        if args.start_postgres:
            with throwaway_postgres() as url:
                bench(url, csv_path, rows, tmp, args.calls)
    return 0


if __name__ == "__main__":
    sys.exit(main())
