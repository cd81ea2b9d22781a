"""Figures of the place_settings method (issue 11): seat recovery, next object with one vs all neighbours,
the demo on the real data, fit time and in-process get_costmap latency.

Run: ``.venv/bin/python benchmarks/place_settings.py`` (the real data is skipped, saying so, when absent).

- Seat recovery: generated groups (4 seats, seeds 0-4, with and without the episode column): the share of
  groups whose seat count is the true one with every true seat matched within 5 cm, and the largest error.
- Next object, "placing more never hurts": 5-fold KFold(shuffle, seed 0) over the real rows, fitted on the
  other folds; each held-out row is asked for with the stand-in neighbours (the nearest demonstrated object
  of every other type within 0.35 m) placed, either all of them or only the nearest one. The error is the
  distance to the highest-weight component's mean. (`costmap-learning evaluate` gives the full metric.)
- The demo on the real data: objects per type, and whether every seat got one of each setting type.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REAL_DATA, report, time_calls
from sklearn.model_selection import KFold

from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import NoFreePlacementError
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.seats import SeatEstimator
from costmap_learning.query import Placements
from costmap_learning.query.table_setting import set_table

METHOD = FitConfig(method="place_settings", n_jobs=1)


def seat_recovery() -> None:
    """Generated groups with known seats: recovered share and the largest centre error."""
    hits = tries = 0
    worst = 0.0
    for seed in range(5):
        demos = generate_demonstrations(
            GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), seats_per_group=4, seed=seed)
        )
        ((_key, truth),) = demos.seats.items()
        xy = np.array([(r.to_x, r.to_y) for r in demos.rows])
        yaw = np.array([r.to_yaw for r in demos.rows])
        types = [r.object_type for r in demos.rows]
        for episodes in ([r.episode for r in demos.rows], None):
            seats = SeatEstimator().fit(xy, yaw, types, table=TableRect(), episodes=episodes).seats_
            tries += 1
            errors = [min(math.hypot(s.x - t.x, s.y - t.y) for s in seats) for t in truth]
            worst = max(worst, *errors)
            hits += int(len(seats) == len(truth) and max(errors) <= 0.05)
    print(
        f"seat recovery on generated data: {hits} of {tries} groups ({100 * hits / tries:.0f}%), "
        f"largest centre error {100 * worst:.1f} cm"
    )


def _neighbours(demos: Demonstrations, i: int, radius: float = 0.35) -> list[tuple[str, float, float, float]]:
    o = str(demos.object_type[i])
    out = []
    for t in sorted(set(map(str, demos.object_type))):
        if t == o:
            continue
        rows = np.flatnonzero(demos.object_type == t)
        d = np.hypot(*(demos.to_xy[rows] - demos.to_xy[i]).T)
        if len(d) and d.min() <= radius:
            j = rows[int(d.argmin())]
            out.append((t, float(demos.to_xy[j, 0]), float(demos.to_xy[j, 1]), float(d.min())))
    return out


def next_object(demos: Demonstrations) -> None:
    """Held-out next-object error with every stand-in neighbour placed, and with the nearest one only."""
    errors: dict[str, list[float]] = {"all neighbours": [], "one neighbour": []}
    for train, test in KFold(5, shuffle=True, random_state=0).split(np.arange(demos.n_rows)):
        mask = np.zeros(demos.n_rows, dtype=bool)
        mask[train] = True
        placements = Placements(fit_model(demos.select(mask), METHOD))
        (group,) = placements.model.groups.values()
        for i in test:
            o = str(demos.object_type[i])
            if o not in group.items:
                continue
            near = _neighbours(demos, i)
            for name, placed in (("all neighbours", near), ("one neighbour", sorted(near, key=lambda p: p[3])[:1])):
                try:
                    answer = placements.costmap(o, placed=[p[:3] for p in placed])
                except NoFreePlacementError:
                    errors[name].append(math.inf)
                    continue
                top = max(answer.components, key=lambda c: c.weight)
                errors[name].append(math.hypot(top.mean[0] - demos.to_xy[i, 0], top.mean[1] - demos.to_xy[i, 1]))
    for name, values in errors.items():
        e = np.array(values)
        print(
            f"next object, real data, {name:<15} n={len(e)}: median {100 * np.median(e):.1f} cm, "
            f"p90 {100 * np.percentile(e, 90):.1f} cm, <=5 cm {100 * np.mean(e <= 0.05):.1f}%, "
            f"<=10 cm {100 * np.mean(e <= 0.1):.1f}%, <=20 cm {100 * np.mean(e <= 0.2):.1f}%"
        )


def main() -> None:
    """Print every figure."""
    seat_recovery()
    if not REAL_DATA.is_file():
        print(f"real data not found at {REAL_DATA}: skipping the real-data figures")
        return
    demos, _ = load_demonstrations(REAL_DATA)
    start, cpu = time.perf_counter(), time.process_time()
    model = fit_model(demos, METHOD)
    print(
        f"fit of the real data (place_settings, one process): {time.perf_counter() - start:.2f} s wall, "
        f"{time.process_time() - cpu:.2f} s CPU"
    )
    placements = Placements(model)
    (group,) = model.groups.values()
    assert group.seats is not None
    print(
        f"seats of the real data: {group.seats.n_seats} "
        + ", ".join(f"{s.side} ({s.x:+.2f}, {s.y:+.2f}) x{s.n_settings}" for s in group.seats.seats)
    )
    start = time.perf_counter()
    setting = set_table(placements, seed=0)
    elapsed = time.perf_counter() - start
    counts = Counter(s.object_type for s in setting.steps)
    complete = all(counts[t] == group.seats.n_seats for t in group.seats.offsets if t in group.items)
    print(
        f"demo on the real data: {len(setting.steps)} objects in {elapsed:.2f} s, every seat one of each setting "
        f"type: {complete}; per type: {dict(sorted(counts.items()))}"
    )
    placed = [("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21), ("CUP", -0.9, 1.0), ("MILK", -0.88, 1.5)]
    report(
        "get_costmap(CUP), 4 placed (repeated: memoised)",
        time_calls(lambda: placements.costmap("CUP", placed=placed), 2000),
    )
    fresh = iter(range(10**9))

    def new_positions() -> object:
        d = next(fresh) * 1e-9
        return placements.costmap("CUP", placed=[(t, x + d, y) for t, x, y in placed])

    report("get_costmap(CUP), 4 placed, new positions each call", time_calls(new_positions, 2000))
    report(
        "get_costmap(MILK), 4 placed, new positions each call",
        time_calls(
            lambda: placements.costmap("MILK", placed=[(t, x + next(fresh) * 1e-9, y) for t, x, y in placed[:3]]), 2000
        ),
    )
    next_object(demos)


if __name__ == "__main__":
    main()
