"""Query latencies: p50 and p99 over 2000 calls each, on the real data (or the bundled data without it).

Run: ``.venv/bin/python benchmarks/query.py``

A repeated question is answered from the query's memos; "new positions each call" shows the cost of an
answer computed from scratch. The CUP and MILK lines (issue 11: get_costmap p50 at most 0.1 ms) are the ones
of ``benchmarks/footprints.py --latency``, with the footprints on (the default) and off.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REAL_DATA, report, time_calls
from footprints import PLACED, new_positions_call

from costmap_learning.model.cache import fit_from_file
from costmap_learning.query import Placements

N = 2000


def main() -> None:
    """Time each kind of query and print its percentiles."""
    source = REAL_DATA if REAL_DATA.is_file() else None
    model, _ = fit_from_file(source)
    placements = Placements(model)
    group = {} if source else {"human": "ALICE", "context": "BREAKFAST"}
    print(f"data: {source or 'bundled generated data'}")
    placed = [("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21), ("CUP", -0.9, 1.0), ("MILK", -0.88, 1.5)]
    full = placements.costmap("SPOON", **group)
    report(
        "symbolic_location(SPOON, storage=True)",
        time_calls(lambda: placements.symbolic_location("SPOON", storage=True, **group), N),
    )
    report("costmap(SPOON), nothing placed", time_calls(lambda: placements.costmap("SPOON", **group), N))
    report(
        "costmap(SPOON), 4 placed of mixed types",
        time_calls(lambda: placements.costmap("SPOON", placed=placed, **group), N),
    )
    fresh = iter(range(10**9))

    def new_positions() -> object:
        # Every call a position never seen before: no memo of this Placements helps.
        d = next(fresh) * 1e-9
        moved = [(t, x + d, y) for t, x, y in placed]
        return placements.costmap("SPOON", placed=moved, **group)

    report("costmap(SPOON), 4 placed, new positions each call", time_calls(new_positions, N))
    data = "real" if source else "bundled"
    for footprints in (True, False):
        switch = Placements(model, footprints=footprints)
        for otype, objects in (("CUP", PLACED[data]), ("MILK", PLACED[data][:3])):
            report(
                f"costmap({otype}), {len(objects)} placed, new positions, footprints {'on' if footprints else 'off'}",
                time_calls(new_positions_call(switch, otype, objects, group), N),
            )
    report(
        f"raster(0.01) of a full answer ({len(full.components)} components)",
        time_calls(lambda: full.raster(0.01), N),
    )
    report("sample(100)", time_calls(lambda: full.sample(100, seed=1), N))


if __name__ == "__main__":
    main()
