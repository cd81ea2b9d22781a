"""Configured tables are checked against the rows where the fit turns them into table frames (issue 11 fix-ups).

A ``[tables.NAME]`` that no row names (a typo) and a configured pose that does not hold its rows (most of
them off its top) are warnings naming the table (the rows' tables with did-you-mean; how many rows lie off),
from :func:`costmap_learning.model.cache.in_table_frames`; ``fit`` then says the table learned nothing
instead of printing it as learned in its frame.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.config import Config, TableConfig, TableRect
from costmap_learning.demonstrations import load_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.geometry import TablePose
from costmap_learning.model.cache import in_table_frames, seat_tables

LOGGER = "costmap_learning.model.cache"
TABLE = "rectangular_table"
ISLAND = TableRect()
CENTRE = ((ISLAND.x_min + ISLAND.x_max) / 2.0, (ISLAND.y_min + ISLAND.y_max) / 2.0)
LENGTH, WIDTH = ISLAND.x_max - ISLAND.x_min, ISLAND.y_max - ISLAND.y_min
MOVE = TablePose(2.0, -1.0, 0.7)


def _table_at(move: TablePose, name: str = TABLE) -> TableConfig:
    """The generated table's top (IslandArea in its own frame) after ``move``, as a config's [tables.NAME]."""
    x, y = move.table2map_xy(np.array(CENTRE))
    return TableConfig(name=name, x=float(x), y=float(y), yaw=move.yaw, length=LENGTH, width=WIDTH)


@pytest.fixture(scope="module")
def moved_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("checks") / "moved.csv"
    config = GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), table_pose=(MOVE.x, MOVE.y, MOVE.yaw))
    generate_demonstrations(config).write_csv(path)
    return path


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER and r.levelname == "WARNING"]


def test_a_table_the_rows_hold_gives_no_warning(moved_csv: Path, caplog: pytest.LogCaptureFixture) -> None:
    demos, _ = load_demonstrations(moved_csv)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        moved = in_table_frames(demos, Config(tables=(_table_at(MOVE),)))
    assert _warnings(caplog) == []
    # In its frame every destination lies on the centred top.
    assert np.all(np.abs(moved.to_xy) <= np.array([LENGTH / 2, WIDTH / 2]) + 0.02)


def test_a_typod_table_warns_naming_it_and_the_rows_tables(moved_csv: Path, caplog: pytest.LogCaptureFixture) -> None:
    demos, _ = load_demonstrations(moved_csv)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        moved = in_table_frames(demos, Config(tables=(_table_at(MOVE, "rectangular_tabel"),)))
    (message,) = _warnings(caplog)
    assert "[tables.rectangular_tabel]: no row names table 'rectangular_tabel'" in message
    assert "(the rows' tables: 'rectangular_table'); did you mean 'rectangular_table'?" in message
    np.testing.assert_array_equal(moved.to_xy, demos.to_xy)  # nothing moved: the pose is unused


def test_a_pose_that_does_not_hold_its_rows_warns_with_the_count(
    moved_csv: Path, caplog: pytest.LogCaptureFixture
) -> None:
    demos, _ = load_demonstrations(moved_csv)
    wrong = _table_at(TablePose(0.0, 0.0, 0.0))  # where the table stood before it was moved: 2.2 m away
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        in_table_frames(demos, Config(tables=(wrong,)))
    (message,) = _warnings(caplog)
    n = demos.n_rows
    assert f"[tables.{TABLE}]: {n} of the {n} rows of table '{TABLE}' lie off its " in message
    assert "is its pose or size right?" in message


def test_a_few_rows_off_the_top_are_no_warning(moved_csv: Path, caplog: pytest.LogCaptureFixture) -> None:
    demos, _ = load_demonstrations(moved_csv)
    # A top 10 cm shorter than the real one: the items at its short ends lie off it, but not most rows.
    table = _table_at(MOVE)
    short = TableConfig(table.name, table.x, table.y, table.length, table.width - 0.1, table.yaw)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        in_table_frames(demos, Config(tables=(short,)))
    assert _warnings(caplog) == []


def test_fit_says_a_typod_table_learned_nothing(
    moved_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "cache"))
    config = tmp_path / "typo.toml"
    config.write_text(
        '[fit]\nn_jobs = 1\nmethod = "regularised"\n[tables.no_such_table]\nx = 1.0\ny = 2.0\nlength = 0.8\n'
        "width = 1.6\n",
        encoding="utf-8",
    )
    out = io.StringIO()
    assert main(["fit", str(moved_csv), "--config", str(config), "--no-cache"], out=out) == 0
    err = capsys.readouterr().err
    assert "[tables.no_such_table]: no row names table 'no_such_table' (the rows' tables: 'rectangular_table')" in err
    text = out.getvalue()
    assert "table no_such_table: configured, but no group of the model is at it" in text
    assert "table no_such_table: destinations learned in its frame" not in text


def test_seat_tables_are_the_centred_tops() -> None:
    assert seat_tables(Config(tables=(_table_at(MOVE),))) == {
        TABLE: TableRect(TABLE, -LENGTH / 2, LENGTH / 2, -WIDTH / 2, WIDTH / 2)
    }
    assert seat_tables(Config()) == {}
