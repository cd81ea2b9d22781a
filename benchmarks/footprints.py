"""Figures of footprints in answers (issue 11 §3): the demo's overlaps and objects off the table, and latency.

Run: ``.venv/bin/python benchmarks/footprints.py`` (the real data is skipped, saying so, when absent).

- The demo (``set_table``, seed 0) on every group of the bundled and the real data, for each fit method:
  objects placed, pairs of placed objects whose footprints overlap (where neither may rest on the other,
  :func:`costmap_learning.query.footprints.may_stack`), objects hanging off the table
  (:meth:`Placements.table_of`), and the time ``set_table`` took. Then the same with ``footprints=False``
  (the seed behaviour) for comparison.
- In-process ``costmap("SPOON", placed=[("BOWL", x, y)])`` p50 over 2,000 new positions, with and without
  footprints.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from costmap_learning.config import Config, FitConfig
from costmap_learning.geometry import footprints_overlap, hangs_off
from costmap_learning.model.cache import fit_from_file
from costmap_learning.query import Placements
from costmap_learning.query.footprints import may_stack
from costmap_learning.query.table_setting import TableSetting, set_table

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "vr_table_setting_thomas.csv"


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
    sources: list[tuple[str, Path | None]] = [("bundled", None)]
    if REAL.is_file():
        sources.append(("real", REAL))
    else:
        print(f"real data not found at {REAL}: skipped")
    for label, path in sources:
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
        if label == "real" or len(sources) == 1:
            model, _ = fit_from_file(path, Config())
            rng = np.random.default_rng(0)
            positions = [(-0.75 + rng.normal(0, 0.05), 1.06 + rng.normal(0, 0.05)) for _ in range(2000)]
            for footprints in (True, False):
                placements = Placements(model, footprints=footprints)
                kw = {} if label == "real" else {"human": "ALICE", "context": "BREAKFAST"}
                times = []
                for x, y in positions:
                    t0 = time.perf_counter()
                    placements.costmap("SPOON", placed=[("BOWL", x, y)], **kw)
                    times.append(time.perf_counter() - t0)
                print(
                    f"{label}: costmap, new placed BOWL, footprints={footprints}: p50 {np.median(times) * 1e6:.0f} us"
                )


if __name__ == "__main__":
    sys.exit(main())
