"""Small hand-made demonstrations for the evaluation tests."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from costmap_learning.demonstrations.records import Demonstrations

Row = tuple[str, float, float, float, str]
"""(object type, x, y, yaw, episode)."""


def _make_demos(rows: Sequence[Row], *, human: str = "ANNA", episodes: bool = True) -> Demonstrations:
    """Demonstrations of one kitchen, table and context from (type, x, y, yaw, episode) rows."""
    n = len(rows)

    def strings(value: str) -> np.ndarray:
        return np.array([value] * n, dtype=str)

    return Demonstrations(
        kitchen=strings("KITCHEN"),
        human=strings(human),
        table=strings("table"),
        context=strings("BREAKFAST"),
        object_type=np.array([r[0] for r in rows], dtype=str),
        from_location=strings("Drawer_1"),
        from_xy=np.zeros((n, 2)),
        from_yaw=np.zeros(n),
        to_location=strings("IslandArea"),
        to_xy=np.array([[r[1], r[2]] for r in rows], dtype=np.float64).reshape(n, 2),
        to_yaw=np.array([r[3] for r in rows], dtype=np.float64),
        line=np.arange(2, n + 2, dtype=np.int64),
        episode=np.array([r[4] for r in rows], dtype=str) if episodes else None,
    )


def _two_seats(n_episodes: int = 10, seed: int = 7) -> list[Row]:
    """Two seats 1 m apart, each with a plate at the seat and a cup 25 cm beyond it, in every episode."""
    rng = np.random.default_rng(seed)
    rows: list[Row] = []
    for e in range(n_episodes):
        for sx in (0.0, 1.0):
            jitter = rng.normal(0.0, 0.01, size=4)
            rows.append(("PlateClassic28", sx + jitter[0], jitter[1], 0.0, f"E{e:02d}"))
            rows.append(("Cup", sx + jitter[2], 0.25 + jitter[3], float(rng.normal(1.0, 0.1)), f"E{e:02d}"))
    return rows


MakeDemos = Callable[..., Demonstrations]


@pytest.fixture
def make_demos() -> MakeDemos:
    """Builds demonstrations of one group from (type, x, y, yaw, episode) rows."""
    return _make_demos


@pytest.fixture
def two_seats() -> list[Row]:
    """Two seats 1 m apart with a plate and a cup each, in 10 episodes (40 rows)."""
    return _two_seats()
