"""Figures of footprints in answers (issue 11 §3): the demo's overlaps and objects off the table, and latency.

Run: ``.venv/bin/python benchmarks/footprints.py [--latency]`` (the real data is skipped, saying so, when absent;
``--latency`` prints only the latency figures).

- The demo (``set_table``, seed 0) on every group of the bundled and the real data, for each fit method:
  objects placed, pairs of placed objects whose footprints overlap (where neither may rest on the other,
  :func:`costmap_learning.query.footprints.may_stack`), objects hanging off the table
  (:meth:`Placements.table_of`), and the time ``set_table`` took. Then the same with ``footprints=False``
  (the seed behaviour) for comparison.
- In-process ``get_costmap`` latency (:func:`latency`), with and without footprints, on the bundled and the
  real data: p50 and p99 over 2,000 calls of ``costmap("CUP")`` with BOWL, SPOON, CUP and MILK placed and of
  ``costmap("MILK")`` with BOWL, SPOON and CUP placed, each call with new placed positions (moved by
  1e-9 m per call, so no memo helps), after 20 untimed calls; also the p50 in CPU time (``process_time``),
  which other processes on the machine disturb less. On the real data also MILK with a second cup on the
  mean of milk's only weighted component (:data:`ON_THE_MEAN`), so that mean is blocked and its 3-sigma core
  is tested. Then a raster (1 cm) and 100 samples of the CUP
  answer, which test every cell and every draw against the placed objects' footprints.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REAL_DATA, report, time_calls

from costmap_learning.config import Config, FitConfig
from costmap_learning.geometry import footprints_overlap, hangs_off
from costmap_learning.model.cache import fit_from_file
from costmap_learning.query import Placements
from costmap_learning.query.footprints import may_stack
from costmap_learning.query.table_setting import TableSetting, set_table

REAL = REAL_DATA
N = 2000

PLACED = {
    # The figures (benchmarks/place_settings.py): a setting started at the real data's table.
    "real": [("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21), ("CUP", -0.9, 1.0), ("MILK", -0.88, 1.5)],
    # The bundled ALICE/BREAKFAST group: the means of its near-side seat's components, and the milk's.
    "bundled": [("BOWL", -0.94, 0.71), ("SPOON", -0.70, 0.68), ("CUP", -0.63, 0.72), ("MILK", -0.86, 1.79)],
}
"""Placed objects of the latency figures: CUP is asked with all four placed, MILK with the first three."""

ON_THE_MEAN = {"real": ("CUP", -0.8616, 1.1187)}
"""A cup on the mean of MILK's answer given the first three of :data:`PLACED` (its one weighted component)."""


def count(placements: Placements, setting: TableSetting) -> tuple[int, int]:
    """(overlapping pairs, objects off the table) of a finished table."""
    table = placements.table_of(setting.group)
    cat = placements.catalogue
    overlaps = off = 0
    for i, a in enumerate(setting.steps):
        ia = cat.get(a.object_type)
        off += int(hangs_off(ia.footprint, [[a.x, a.y, a.yaw]], table)[0])
        for b in setting.steps[:i]:
            ib = cat.get(b.object_type)
            if not may_stack(ia, ib):
                overlaps += int(
                    footprints_overlap(ia.footprint, [[a.x, a.y, a.yaw]], ib.footprint, (b.x, b.y, b.yaw))[0]
                )
    return overlaps, off


def main() -> None:
    """The demo figures (skipped with ``--latency``), then the latency figures."""
    sources: list[tuple[str, Path | None]] = [("bundled", None)]
    if REAL.is_file():
        sources.append(("real", REAL))
    else:
        print(f"real data not found at {REAL}: skipped")
    for label, path in sources if "--latency" not in sys.argv[1:] else ():
        for method in ("thesis", "regularised", "place_settings"):
            config = Config(fit=dataclasses.replace(FitConfig(), method=method))
            model, _ = fit_from_file(path, config)
            for footprints in (True, False):
                placements = Placements(model, footprints=footprints)
                measure = Placements(model)  # the same table and geometry for counting
                for key in model.groups:
                    t0 = time.perf_counter()
                    setting = set_table(placements, kitchen=key[0], human=key[1], table=key[2], context=key[3])
                    took = time.perf_counter() - t0
                    overlaps, off = count(measure, setting)
                    print(
                        f"{label:8s} {method:15s} footprints={footprints!s:5s} {'/'.join(key)}: "
                        f"{len(setting.steps)} objects, {overlaps} overlapping pairs, {off} off the table, "
                        f"{took:.2f} s"
                    )
    for label, path in sources:
        latency(label, path)


def _cpu_p50(fn: Callable[[], object], n: int) -> float:
    """Median CPU time of ``n`` calls of ``fn``, in microseconds."""
    out = []
    for _ in range(n):
        start = time.process_time()
        fn()
        out.append(time.process_time() - start)
    return statistics.median(out) * 1e6


def new_positions_call(
    placements: Placements, otype: str, objects: list[tuple[str, float, float]], group: dict[str, str]
) -> Callable[[], object]:
    """A call of ``costmap(otype)`` whose placed objects move by 1e-9 m each time: never answered from a memo."""
    fresh = iter(range(1, 10**9))

    def call() -> object:
        d = next(fresh) * 1e-9
        return placements.costmap(otype, placed=[(name, x + d, y) for name, x, y in objects], **group)

    return call


def latency(label: str, path: Path | None) -> None:
    """Print the in-process get_costmap figures of the module docstring for one data set."""
    model, _ = fit_from_file(path, Config())
    group = {"human": "ALICE", "context": "BREAKFAST"} if label == "bundled" else {}
    placed = PLACED[label]
    for footprints in (True, False):
        placements = Placements(model, footprints=footprints)
        cases = [("CUP", placed, ""), ("MILK", placed[:3], "")]
        if label in ON_THE_MEAN:
            cases.append(("MILK", [*placed[:3], ON_THE_MEAN[label]], ", a cup on its mean"))
        for otype, objects, note in cases:
            call = new_positions_call(placements, otype, objects, group)
            state = "on" if footprints else "off"
            name = f"{label}: {otype} ({len(objects)} placed{note}, new positions), footprints {state}"
            report(name, time_calls(call, N))
            print(f"{'':52s} CPU p50 {_cpu_p50(call, N):9.1f} us")
    answer = Placements(model).costmap("CUP", placed=placed, **group)
    report(f"{label}: raster(0.01) of that CUP answer", time_calls(lambda: answer.raster(0.01), 200))
    report(f"{label}: sample(100) of that CUP answer", time_calls(lambda: answer.sample(100, seed=1), 200))


if __name__ == "__main__":
    sys.exit(main())
