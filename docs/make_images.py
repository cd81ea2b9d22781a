"""Regenerate the README's pictures in docs/images/ from the bundled demonstrations.

Run from the repository root::

    .venv/bin/python docs/make_images.py

It fits the bundled data and writes small PNGs at 80 dpi. The pictures show one
group of the bundled data, ALICE at BREAKFAST.
"""

from __future__ import annotations

import sys
from pathlib import Path

from costmap_learning.adapters.plot_cli import save_figure
from costmap_learning.config import Config
from costmap_learning.model.cache import fit_from_file
from costmap_learning.plots import plot_costmap, plot_orientations, plot_table
from costmap_learning.query import Placements

IMAGES = Path(__file__).resolve().parent / "images"
HUMAN, CONTEXT = "ALICE", "BREAKFAST"
DPI = 80
MAX_BYTES = 150_000


def main() -> int:
    model, _ = fit_from_file(None, Config())
    placements = Placements(model)
    bowl = model.groups[placements.resolve_group(human=HUMAN, context=CONTEXT)].items["BowlLarge"].destination.means[2]
    placed = [("BOWL", round(float(bowl[0]), 2), round(float(bowl[1]), 2))]
    figures = {
        "costmap_spoon.png": plot_costmap(
            placements, "SPOON", placed=placed, samples=40, seed=0, human=HUMAN, context=CONTEXT
        ),
        "orientations_spoonsoup.png": plot_orientations(placements, "SpoonSoup", human=HUMAN, context=CONTEXT),
        "table.png": plot_table(placements, human=HUMAN, context=CONTEXT),
    }
    IMAGES.mkdir(exist_ok=True)
    too_large = []
    for name, fig in figures.items():
        path = IMAGES / name
        save_figure(fig, path, dpi=DPI)
        size = path.stat().st_size
        print(f"wrote {path} ({size / 1000:.0f} kB)")
        if size > MAX_BYTES:
            too_large.append(name)
    if too_large:
        print(f"larger than {MAX_BYTES // 1000} kB: {', '.join(too_large)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
