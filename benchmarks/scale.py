"""Model files and queries at scale: file size per group, index load, readiness, and query time per group count.

For each number N of groups, a model of N groups is built by giving copies of the bundled model's fitted
groups new names (fitting thousands of groups is ``fit.py``'s job; what a group costs to store, load and
query does not depend on how it was fitted), saved, and measured:

- file size and bytes per group (target: constant, i.e. linear growth);
- index load: ``load_model`` of the file (target at 1,000 groups: <= 0.2 s); groups are decoded on first use;
- ready: load + ``Placements`` + the first answer, in-process, and in a new Python process including its
  imports (the node's part of its start-up; target at 1,000 groups: <= 1 s);
- a group's first query (decoding and preparing it) and a repeated query, ``Placements.costmap`` p50 / p99;
- a query naming its group in a new spelling (case) each time, past the 4,096-entry name memo.

Targets: p50 at the largest N within 1.2x of the p50 at 1 group, for the first query, the repeated query
and the spellings. Run: ``.venv/bin/python benchmarks/scale.py [--sizes 1 100 1000 3000]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.append(sys.path.pop(0))  # benchmarks/ last: benchmarks/http.py must not shadow the standard library

from _common import percentiles, time_calls

from costmap_learning.config import Config, FitConfig
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.persistence import item_counts, load_model, save_model
from costmap_learning.model.records import Group, PlacementModel
from costmap_learning.query import Placements


def replicated(model: PlacementModel, n: int) -> PlacementModel:
    """A model of ``n`` groups: the model's groups in turn, renamed (kitchen, human, table, context)."""
    originals = list(model.groups.values())
    groups: dict[tuple[str, str, str, str], Group] = {}
    for i in range(n):
        g = originals[i % len(originals)]
        key = (f"KITCHEN{i % 2 + 1}", f"HUMAN{i // 2 % 40:02d}", g.key[2], f"CONTEXT{i // 80:03d}")
        groups[key] = dataclasses.replace(g, key=key)
    return dataclasses.replace(model, groups=dict(sorted(groups.items())))


def names_of(key: tuple[str, str, str, str]) -> dict[str, str]:
    return {"kitchen": key[0], "human": key[1], "table": key[2], "context": key[3]}


def respell(name: str, rng: random.Random) -> str:
    return "".join(c.upper() if rng.random() < 0.5 else c.lower() for c in name)


_READY = """
import time
start = time.perf_counter()
from costmap_learning.model.persistence import item_counts, load_model
from costmap_learning.query import Placements
placements = Placements(load_model({path!r}, key=None))
key = list(placements.model.groups)[len(placements.model.groups) // 2]
otype = sorted(item_counts(placements.model, key))[0][0]
placements.costmap(otype, kitchen=key[0], human=key[1], table=key[2], context=key[3])
print(time.perf_counter() - start)
"""


def fresh_process_ready(path: Path) -> tuple[float, float]:
    """A new Python process: (imports + load + Placements + first answer, the whole process), seconds.

    Medians of 3. The node's part of its start-up; rospy and the master add their own (ros_roundtrip.py).
    """
    inner, whole = [], []
    for _ in range(3):
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _READY.format(path=str(path))], capture_output=True, text=True, check=True
        )
        whole.append(time.perf_counter() - start)
        inner.append(float(out.stdout.strip()))
    return statistics.median(inner), statistics.median(whole)


def measure(model: PlacementModel, n: int, tmp: Path) -> dict[str, float]:
    big = replicated(model, n)
    path = save_model(big, tmp / f"m{n}.json", key=None)
    size = path.stat().st_size
    del big
    gc.collect()  # the copies made above would otherwise be scanned by a collection during the timings
    fresh = fresh_process_ready(path)
    loads = []
    for _ in range(5):
        start = time.perf_counter()
        load_model(path, key=None)
        loads.append(time.perf_counter() - start)
    readies = []
    rng = random.Random(0)
    for _ in range(5):
        start = time.perf_counter()
        placements = Placements(load_model(path, key=None))
        key = rng.choice(list(placements.model.groups))
        otype = next(iter(placements.model.groups[key].items))
        placements.costmap(otype, **names_of(key))
        readies.append(time.perf_counter() - start)

    # First queries: fresh (lazily loaded) models, one first query per group, 200 groups or all of them.
    firsts: list[float] = []
    while len(firsts) < 200:
        placements = Placements(load_model(path, key=None))
        keys = list(placements.model.groups)
        rng.shuffle(keys)
        for key in keys[: 200 - len(firsts)]:
            otype = sorted(item_counts(placements.model, key))[0][0]
            start = time.perf_counter()
            placements.costmap(otype, **names_of(key))
            firsts.append(time.perf_counter() - start)

    key = keys[0]
    otype = sorted(item_counts(placements.model, key))[0][0]
    names = names_of(key)
    repeated = time_calls(lambda: placements.costmap(otype, **names), 3000)
    spellings = [{level: respell(v, rng) for level, v in names.items()} for _ in range(6000)]
    it = iter(spellings)
    respelled = time_calls(lambda: placements.costmap(otype, **next(it)), 5000, warmup=500)
    return {
        "size": size,
        "fresh": fresh[0],
        "fresh_whole": fresh[1],
        "load": statistics.median(loads),
        "ready": statistics.median(readies),
        # percentiles() gives milliseconds
        "first": percentiles(firsts)[0],
        "first99": percentiles(firsts)[1],
        "repeated": percentiles(repeated)[0],
        "repeated99": percentiles(repeated)[1],
        "respelled": percentiles(respelled)[0],
        "respelled99": percentiles(respelled)[1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 3000], help="group counts")
    parser.add_argument("--method", default="regularised", help="fitting method of the groups copied")
    args = parser.parse_args()
    model, _ = fit_from_file(None, Config(fit=FitConfig(method=args.method)))
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            r = results[n] = measure(model, n, Path(tmp))
            print(
                f"{n:>5} groups: file {r['size'] / 1e6:7.2f} MB ({r['size'] / n / 1e3:.1f} kB per group), "
                f"index load {r['load'] * 1e3:6.1f} ms, ready {r['ready'] * 1e3:6.1f} ms (a new process: "
                f"{r['fresh']:.2f} s from its first line, {r['fresh_whole']:.2f} s in all); costmap p50/p99 (us): "
                f"first {r['first'] * 1e3:.0f}/{r['first99'] * 1e3:.0f}, repeated "
                f"{r['repeated'] * 1e3:.2f}/{r['repeated99'] * 1e3:.2f}, new spelling each "
                f"{r['respelled'] * 1e3:.2f}/{r['respelled99'] * 1e3:.2f}"
            )
    lo, hi = min(results), max(results)
    if lo != hi:
        a, b = results[lo], results[hi]
        print(
            f"{hi} vs {lo} groups, p50 ratio (target <= 1.2): first query {b['first'] / a['first']:.2f}, repeated "
            f"{b['repeated'] / a['repeated']:.2f}, new spelling each {b['respelled'] / a['respelled']:.2f}; "
            f"bytes per group {b['size'] / hi / (a['size'] / lo):.2f}x"
        )


if __name__ == "__main__":
    main()
