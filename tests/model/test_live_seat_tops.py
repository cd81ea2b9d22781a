"""The live model's first fit and its refits put the seats on the configured top, as the cache's fits do.

``LiveModel(tables=..., table=...)`` hands the tops whose edges hold the seats to every fit: the first one, a
refit in the refit thread and a refit in the worker process (issue 11 fix-ups).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable

import numpy as np
import pytest

from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.csv_loader import parse_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.model.live import LiveModel
from costmap_learning.query import Placements

TOP = TableRect("kitchen_table", 1.0, 1.805, -2.0, 0.455)  # IslandArea's size, elsewhere in the map
CONFIG = FitConfig(method="place_settings", k_max=4, n_jobs=1)


class _Store:
    """A store's read side in memory: the rows arrive in two commits."""

    def __init__(self, first: Demonstrations) -> None:
        self.parts = [first]
        self.lock = threading.Lock()

    def add(self, demos: Demonstrations) -> None:
        with self.lock:
            self.parts.append(demos)

    def revision(self) -> int:
        return len(self.parts)

    def content_version(self) -> str:
        return f"memory-{self.revision()}"

    def groups_changed_since(self, revision: int) -> set[GroupKey]:
        return {key for part in self.parts[revision:] for key in part.group_keys()}

    def load(self, groups: Iterable[GroupKey] | None = None) -> Demonstrations:
        parts = list(self.parts)
        columns = {
            name: np.concatenate([getattr(p, name) for p in parts])
            for name, value in vars(parts[0]).items()
            if isinstance(value, np.ndarray)
        }
        return Demonstrations(**{**vars(parts[0]), **columns})


@pytest.fixture(scope="module")
def rows() -> tuple[Demonstrations, Demonstrations]:
    """(the first 80% of one generated group's rows at TOP, the rest)."""
    generated = generate_demonstrations(
        GeneratorConfig(table=TOP, humans=("ALICE",), contexts=("BREAKFAST",), seats_per_group=4)
    )
    demos, _ = parse_demonstrations(generated.to_csv_text().encode(), "generated")
    first = np.arange(demos.n_rows) < int(0.8 * demos.n_rows)
    return demos.select(first), demos.select(~first)


@pytest.mark.parametrize("processes", [False, True])
def test_the_first_fit_and_a_refit_use_the_configured_top(
    rows: tuple[Demonstrations, Demonstrations], processes: bool
) -> None:
    first, later = rows
    store = _Store(first)
    live = LiveModel(
        store,  # type: ignore[arg-type]
        Placements,
        config=CONFIG,
        store_id="memory://",
        processes=processes,
        poll_period=0.0,
        table=TOP,
    )
    try:
        snapshot = live.start(background=False)
        (group,) = snapshot.model.groups.values()
        assert group.seats is not None and group.seats.table == TOP
        store.add(later)
        refitted = live.refit_once()
        assert refitted is not None and refitted.fitted_groups
        (group,) = refitted.model.groups.values()
        assert group.seats is not None and group.seats.table == TOP
    finally:
        live.close()


def test_without_a_top_the_placements_rectangle_holds_the_seats(rows: tuple[Demonstrations, Demonstrations]) -> None:
    live = LiveModel(_Store(rows[0]), Placements, config=CONFIG, store_id="memory://", processes=False)  # type: ignore[arg-type]
    try:
        (group,) = live.start(background=False).model.groups.values()
        assert group.seats is not None and group.seats.table.name == "placements"
    finally:
        live.close()
