"""Seats on the configured table's edges, and sparse setting types borrowing from their class (issue 11 fix-ups).

1. The seats of a table configured in ``[tables.NAME]`` lie on the edges of its configured top (in its frame),
   and those of a table learned in the map on the ``[table]`` rectangle, when it holds the placements; not on
   the rectangle of the placements, which lies 4-8 cm inside the real edges.
2. With ``place_settings``, a setting type below ``minimum_sample_size`` (but with at least 2 rows) is kept
   and borrows its offset and spread from its class in the seat model, instead of being left out.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import Config, FitConfig, TableConfig, TableRect
from costmap_learning.demonstrations.csv_loader import parse_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, Seat, generate_demonstrations
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.geometry import TablePose
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.fitting import MIN_BORROWING_ROWS, fit_model
from costmap_learning.model.records import Group

ISLAND = TableRect()
CENTRE = ((ISLAND.x_min + ISLAND.x_max) / 2.0, (ISLAND.y_min + ISLAND.y_max) / 2.0)
LENGTH, WIDTH = ISLAND.x_max - ISLAND.x_min, ISLAND.y_max - ISLAND.y_min
MOVE = TablePose(2.0, -1.0, 0.7)
TOLERANCE = 0.05  # issue 11: seat centres within 5 cm


def _errors(group: Group, truth: tuple[Seat, ...], offset: tuple[float, float] = (0.0, 0.0)) -> list[float]:
    """Per true seat (moved by ``offset`` into the model's frame), the distance to the nearest learned seat."""
    assert group.seats is not None
    seats = group.seats.seats
    assert len(seats) == len(truth)
    return [min(math.hypot(s.x - (t.x + offset[0]), s.y - (t.y + offset[1])) for s in seats) for t in truth]


@pytest.mark.parametrize("seed", [0, 2])
def test_seats_of_a_moved_configured_table_lie_on_its_edges(seed: int, tmp_path: Path) -> None:
    generated = generate_demonstrations(
        GeneratorConfig(
            humans=("ALICE",),
            contexts=("BREAKFAST",),
            seats_per_group=4,
            seed=seed,
            table_pose=(MOVE.x, MOVE.y, MOVE.yaw),
        )
    )
    path = tmp_path / "moved.csv"
    generated.write_csv(path)
    x, y = MOVE.table2map_xy(np.array(CENTRE))
    table = TableConfig("rectangular_table", float(x), float(y), LENGTH, WIDTH, MOVE.yaw)
    model, _ = fit_from_file(path, Config(fit=FitConfig(n_jobs=1), tables=(table,)))
    (group,) = model.groups.values()
    assert group.seats is not None
    assert group.seats.table == TableRect("rectangular_table", -LENGTH / 2, LENGTH / 2, -WIDTH / 2, WIDTH / 2)
    ((_key, truth),) = generated.seats.items()
    # The generator's seats are in the table's own frame (IslandArea there): the model's frame is centred.
    errors = _errors(group, truth, (-CENTRE[0], -CENTRE[1]))
    assert max(errors) <= TOLERANCE, errors


def test_seats_of_a_map_table_lie_on_the_configured_table_rectangle(tmp_path: Path) -> None:
    top = TableRect("kitchen_table", 1.0, 1.0 + LENGTH, -2.0, -2.0 + WIDTH)  # not IslandArea
    generated = generate_demonstrations(
        GeneratorConfig(table=top, humans=("ALICE",), contexts=("BREAKFAST",), seats_per_group=4, seed=0)
    )
    path = tmp_path / "elsewhere.csv"
    generated.write_csv(path)
    model, _ = fit_from_file(path, Config(fit=FitConfig(n_jobs=1), table=top))
    (group,) = model.groups.values()
    assert group.seats is not None and group.seats.table == top
    ((_key, truth),) = generated.seats.items()
    errors = _errors(group, truth)
    assert max(errors) <= TOLERANCE, errors


def test_without_a_configured_top_the_placements_rectangle_holds_the_seats(tmp_path: Path) -> None:
    top = TableRect("kitchen_table", 1.0, 1.0 + LENGTH, -2.0, -2.0 + WIDTH)
    generated = generate_demonstrations(GeneratorConfig(table=top, humans=("ALICE",), contexts=("BREAKFAST",)))
    path = tmp_path / "elsewhere.csv"
    generated.write_csv(path)
    model, _ = fit_from_file(path, Config(fit=FitConfig(n_jobs=1)))  # [table] is IslandArea: it holds none
    (group,) = model.groups.values()
    assert group.seats is not None and group.seats.table.name == "placements"


# -- sparse setting types borrow from their class ---------------------------------------------------------


def _sparse(otype: str, keep: int) -> Demonstrations:
    """One generated group with only ``keep`` rows of ``otype`` (its first ones)."""
    generated = generate_demonstrations(GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), seats_per_group=4))
    demos, _ = parse_demonstrations(generated.to_csv_text().encode(), "generated")
    rows = demos.object_type == otype
    return demos.select(np.asarray(~rows | (np.cumsum(rows) <= keep)))


@pytest.mark.parametrize("keep", [3, 6])
def test_a_sparse_setting_type_borrows_from_its_class_instead_of_being_left_out(keep: int) -> None:
    demos = _sparse("GlassRound", keep)
    config = FitConfig(method="place_settings", n_jobs=1)
    assert keep < config.minimum_sample_size
    model = fit_model(demos, config)
    (group,) = model.groups.values()
    assert "GlassRound" in group.items and "GlassRound" not in group.left_out
    assert group.seats is not None and "GlassRound" in group.seats.offsets
    assert group.seats.offsets["GlassRound"].object_class == "drinkware"
    # One component per seat, as the well-demonstrated types.
    assert len(group.items["GlassRound"].destination.means) == group.seats.n_seats
    # The regularised method still leaves it out: it has no seat model to borrow from.
    regularised = fit_model(demos, FitConfig(method="regularised", n_jobs=1))
    (plain,) = regularised.groups.values()
    assert plain.left_out == {"GlassRound": keep} and "GlassRound" not in plain.items


def test_a_setting_type_below_the_borrowing_floor_is_left_out() -> None:
    demos = _sparse("GlassRound", MIN_BORROWING_ROWS - 1)
    model = fit_model(demos, FitConfig(method="place_settings", n_jobs=1))
    (group,) = model.groups.values()
    assert group.left_out == {"GlassRound": MIN_BORROWING_ROWS - 1} and "GlassRound" not in group.items
