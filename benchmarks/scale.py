"""Model files and queries at scale: file size per group, index load, readiness, and query time per group count.

For each number N of groups, a model of N groups is built by giving copies of the bundled model's fitted
groups new names (fitting thousands of groups is ``fit.py``'s job; what a group costs to store, load and
query does not depend on how it was fitted), saved, and measured:

- file size and bytes per group (target: constant, i.e. linear growth);
- index load: ``load_model`` of the file (target at 1,000 groups: <= 0.2 s); groups are decoded on first use;
- ready: load + ``Placements`` + the first answer, in-process, and in a new Python process including its
  imports (the node's part of its start-up; target at 1,000 groups: <= 1 s);
- a group's first query (decoding and preparing it) and a repeated query, ``Placements.costmap`` p50 / p99;
- a query naming its group in a new spelling (case) each time, past the 4,096-entry name memo;
- with ``--ros``, the real node on a roscore of its own, 3 starts each (medians): ``costmap-learning ros --model
  FILE``, and ``costmap-learning ros --data CSV`` on a cache hit (the cache path, which checks every group's
  sha256 at load). The CSV is ``generate --groups N``'s and its cache entry is the N-group model saved under
  the CSV's hash (the cache checks hash and fit parameters, not which groups the entry holds). Both the node's
  own "start to ready" (its log line; target at 1,000 groups: <= 1 s) and spawn-to-services seen from outside
  (interpreter start-up, imports and the master's registration included) are printed.

Targets: p50 at the largest N within 1.2x of the p50 at 1 group, for the first query, the repeated query
and the spellings. The first query's CPU p50 is printed too: wall times on a shared machine vary more than
the ratio to measure. The groups copied are fitted by the default method unless ``--method`` says otherwise.
Run: ``.venv/bin/python benchmarks/scale.py [--sizes 1 100 1000 3000] [--ros] [--method M]``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import random
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

sys.path.append(sys.path.pop(0))  # benchmarks/ last: benchmarks/http.py must not shadow the standard library

from _common import node_ready, percentiles, roscore, time_calls

from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.records import GroupKey as Key
from costmap_learning.model.cache import cache_entry, fit_from_file, read_data_file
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


def ros_ready(path: Path, n: int, tmp: Path, env: dict[str, str]) -> dict[str, float]:
    """The real node's start to ready, ``--model FILE`` and ``--data CSV`` on a cache hit: medians of 3 starts."""
    csv = tmp / f"g{n}.csv"
    subprocess.run(
        [sys.executable, "-m", "costmap_learning", "generate", "-q", "-o", str(csv), "--groups", str(n)], check=True
    )
    cache = tmp / f"cache{n}"
    _, digest = read_data_file(csv)
    model = load_model(path, key=None)
    method = model.fit_config.method  # the node is started with it: the entry is of its fit parameters
    save_model(
        dataclasses.replace(model, data_sha256=digest),
        cache_entry(digest, Config(fit=FitConfig(method=method)), cache),
        key=None,
        load_summary=f"planted by benchmarks/scale.py: the {n}-group model",
    )
    del model
    node = [sys.executable, "-m", "costmap_learning", "ros", "--method", method]
    out: dict[str, float] = {}
    for name, args in (("model", ["--model", str(path)]), ("cached", ["--data", str(csv), "--cache-dir", str(cache)])):
        outside, logged = [], []
        for i in range(3):
            seen, said = node_ready(node + args, env, tmp / f"node-{name}-{n}-{i}.log")
            outside.append(seen)
            logged.append(float("nan") if said is None else said)
            time.sleep(0.5)  # let the master drop the old registrations
        out[f"ros_{name}"] = statistics.median(logged)
        out[f"ros_{name}_outside"] = statistics.median(outside)
    csv.unlink()
    return out


def first_query_times(path: Path, rng: random.Random) -> Iterator[tuple[float, float, Placements, list[Key]]]:
    """First queries, each of another group, without end: (wall s, CPU s, the Placements, its shuffled keys).

    Fresh (lazily loaded) models, one first query per group: all of one model's groups in turn (a 1-group
    model is loaded again for each), so a model of N groups holds up to N decoded ones while it is measured.
    """
    while True:
        placements = Placements(load_model(path, key=None))
        keys = list(placements.model.groups)
        rng.shuffle(keys)
        for key in keys:
            otype = sorted(item_counts(placements.model, key))[0][0]
            cpu, start = time.process_time(), time.perf_counter()
            placements.costmap(otype, **names_of(key))
            yield time.perf_counter() - start, time.process_time() - cpu, placements, keys


def interleaved(paths: dict[int, Path], rounds: int = 8, per_round: int = 50) -> dict[str, dict[int, float]]:
    """p50s (s) per group count, measured in alternating rounds, so that the other processes' load, which
    drifts over minutes, weighs on each count alike (the per-size figures are measured minutes apart).

    Per round and count: ``per_round`` first queries (CPU seconds), then 500 repeated queries and 500 with a
    new spelling of the names each (wall) on the group queried first. Each count's model is kept across its
    rounds: a large one ends with rounds x per_round decoded groups.
    """
    rng = random.Random(1)
    streams = {n: first_query_times(path, rng) for n, path in paths.items()}
    out: dict[str, dict[int, list[float]]] = {k: {n: [] for n in paths} for k in ("first", "repeated", "respelled")}
    for _ in range(rounds):
        for n, stream in streams.items():
            timed = [next(stream) for _ in range(per_round)]
            out["first"][n] += [t[1] for t in timed]
            placements, key = timed[-1][2], timed[-1][3][0]  # the first group of the current pass: decoded
            otype = sorted(item_counts(placements.model, key))[0][0]
            names = names_of(key)
            out["repeated"][n] += time_calls(lambda: placements.costmap(otype, **names), 500)  # noqa: B023
            spellings = iter([{level: respell(v, rng) for level, v in names.items()} for _ in range(550)])
            out["respelled"][n] += time_calls(
                lambda: placements.costmap(otype, **next(spellings)),  # noqa: B023
                500,
                warmup=50,
            )
    return {k: {n: statistics.median(v) for n, v in per_n.items()} for k, per_n in out.items()}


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

    stream = first_query_times(path, rng)
    timed = [next(stream) for _ in range(200)]
    firsts, firsts_cpu = [t[0] for t in timed], [t[1] for t in timed]
    placements, keys = timed[-1][2], timed[-1][3]
    del timed, stream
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
        "first_cpu": percentiles(firsts_cpu)[0],
        "repeated": percentiles(repeated)[0],
        "repeated99": percentiles(repeated)[1],
        "respelled": percentiles(respelled)[0],
        "respelled99": percentiles(respelled)[1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 3000], help="group counts")
    parser.add_argument("--method", default=FitConfig().method, help="fitting method of the groups copied")
    parser.add_argument("--ros", action="store_true", help="also the real node's start to ready (needs roscore)")
    args = parser.parse_args()
    model, _ = fit_from_file(None, Config(fit=FitConfig(method=args.method)))
    results = {}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        env = stack.enter_context(roscore(Path(tmp))) if args.ros else None
        for n in args.sizes:
            r = results[n] = measure(model, n, Path(tmp))
            if env is not None:
                r.update(ros_ready(Path(tmp) / f"m{n}.json", n, Path(tmp), env))
                print(
                    f"{n:>5} groups: the node's start to ready (its log; spawn to services in brackets), medians "
                    f"of 3: --model FILE {r['ros_model']:.2f} s ({r['ros_model_outside']:.2f} s), --data CSV on a "
                    f"cache hit {r['ros_cached']:.2f} s ({r['ros_cached_outside']:.2f} s)"
                )
            print(
                f"{n:>5} groups: file {r['size'] / 1e6:7.2f} MB ({r['size'] / n / 1e3:.1f} kB per group), "
                f"index load {r['load'] * 1e3:6.1f} ms, ready {r['ready'] * 1e3:6.1f} ms (a new process: "
                f"{r['fresh']:.2f} s from its first line, {r['fresh_whole']:.2f} s in all); costmap p50/p99 (us): "
                f"first {r['first'] * 1e3:.0f}/{r['first99'] * 1e3:.0f} (CPU p50 {r['first_cpu'] * 1e3:.0f}), repeated "
                f"{r['repeated'] * 1e3:.2f}/{r['repeated99'] * 1e3:.2f}, new spelling each "
                f"{r['respelled'] * 1e3:.2f}/{r['respelled99'] * 1e3:.2f}"
            )
        lo, hi = min(results), max(results)
        if lo != hi:
            a, b = results[lo], results[hi]
            alt = interleaved({lo: Path(tmp) / f"m{lo}.json", hi: Path(tmp) / f"m{hi}.json"})
            print(
                f"{hi} vs {lo} groups, p50 ratio (target <= 1.2), one size after the other: first query "
                f"{b['first'] / a['first']:.2f} (CPU {b['first_cpu'] / a['first_cpu']:.2f}), repeated "
                f"{b['repeated'] / a['repeated']:.2f}, new spelling each {b['respelled'] / a['respelled']:.2f}; "
                f"bytes per group {b['size'] / hi / (a['size'] / lo):.2f}x"
            )
            print(
                f"{hi} vs {lo} groups, p50 in 8 alternating rounds: first query CPU {alt['first'][hi] * 1e3:.2f} vs "
                f"{alt['first'][lo] * 1e3:.2f} ms ({alt['first'][hi] / alt['first'][lo]:.2f}), repeated "
                f"{alt['repeated'][hi] * 1e6:.2f} vs {alt['repeated'][lo] * 1e6:.2f} us "
                f"({alt['repeated'][hi] / alt['repeated'][lo]:.2f}), new spelling each "
                f"{alt['respelled'][hi] * 1e6:.2f} vs {alt['respelled'][lo] * 1e6:.2f} us "
                f"({alt['respelled'][hi] / alt['respelled'][lo]:.2f})"
            )


if __name__ == "__main__":
    main()
