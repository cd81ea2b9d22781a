"""Tests of the synthetic demonstration generator."""

from __future__ import annotations

import csv
import io
import math
from collections import Counter, defaultdict
from pathlib import Path

import pytest

from costmap_learning.config import TableRect
from costmap_learning.demonstrations.generator import (
    COLUMNS,
    DRAWERS,
    SETTING_TYPES,
    SHARED_TYPES,
    GeneratedDemonstrations,
    GeneratorConfig,
    Seat,
    expected_setting,
    expected_shared,
    generate_demonstrations,
    large_generator_config,
)
from costmap_learning.errors import ConfigError, UnknownObjectTypeError

HEADER = (
    "kitchen_name,human_name,context,object-type,from-location,from-x,from-y,from-orient,"
    "to-location,to-x,to-y,to-orient,arm,table_name,episode"
)


def _circular_distance(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2.0 * math.pi))


def _parsed(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.fixture(scope="module")
def default_demos() -> GeneratedDemonstrations:
    return generate_demonstrations(GeneratorConfig())


@pytest.fixture(scope="module")
def default_rows(default_demos: GeneratedDemonstrations) -> list[dict[str, str]]:
    return _parsed(default_demos.to_csv_text())


def test_same_seed_gives_same_text_and_other_seed_differs() -> None:
    first = generate_demonstrations(GeneratorConfig(seed=3)).to_csv_text()
    second = generate_demonstrations(GeneratorConfig(seed=3)).to_csv_text()
    other = generate_demonstrations(GeneratorConfig(seed=4)).to_csv_text()
    assert first == second
    assert first != other


def test_header_is_exact(default_demos: GeneratedDemonstrations) -> None:
    assert default_demos.to_csv_text().splitlines()[0] == HEADER
    assert ",".join(COLUMNS) == HEADER


def test_write_csv_matches_text(default_demos: GeneratedDemonstrations, tmp_path: Path) -> None:
    path = default_demos.write_csv(tmp_path / "demos.csv")
    assert path.read_bytes() == default_demos.to_csv_text().encode("utf-8")


def test_write_csv_to_missing_folder_raises(default_demos: GeneratedDemonstrations, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot write demonstrations"):
        default_demos.write_csv(tmp_path / "no" / "such" / "demos.csv")


def test_numbers_have_five_decimals(default_rows: list[dict[str, str]]) -> None:
    for row in default_rows[:50]:
        for column in ("from-x", "from-y", "from-orient", "to-x", "to-y", "to-orient"):
            assert len(row[column].split(".")[1]) == 5
            assert row[column] != "-0.00000"


def test_every_destination_lies_on_the_table(default_rows: list[dict[str, str]]) -> None:
    table = TableRect()
    for row in default_rows:
        assert row["to-location"] == "IslandArea"
        assert row["table_name"] == "rectangular_table"
        assert table.contains(float(row["to-x"]), float(row["to-y"]))


def test_yaws_are_wrapped(default_rows: list[dict[str, str]]) -> None:
    for row in default_rows:
        for column in ("from-orient", "to-orient"):
            assert -math.pi < float(row[column]) <= math.pi


def test_each_type_has_one_storage_location_per_kitchen() -> None:
    rows = _parsed(generate_demonstrations(large_generator_config(8)).to_csv_text())
    locations: dict[tuple[str, str], set[str]] = defaultdict(set)
    for row in rows:
        locations[(row["kitchen_name"], row["object-type"])].add(row["from-location"])
    assert {k for k, _ in locations} == {"KITCHEN1", "KITCHEN2"}
    assert all(len(names) == 1 for names in locations.values())
    assert all("_" in name for names in locations.values() for name in names)


def test_default_config_shape(default_demos: GeneratedDemonstrations, default_rows: list[dict[str, str]]) -> None:
    config = default_demos.config
    assert len(config.humans) >= 2
    assert len(config.contexts) >= 2
    assert len(default_demos.seats) == len(config.kitchens) * len(config.humans) * len(config.contexts)
    assert all(len(seats) == 3 for seats in default_demos.seats.values())
    assert {row["arm"] for row in default_rows} == {"LEFT", "RIGHT"}


def test_rows_per_type_and_group(default_demos: GeneratedDemonstrations, default_rows: list[dict[str, str]]) -> None:
    config = default_demos.config
    counts = Counter(
        (r["kitchen_name"], r["human_name"], r["table_name"], r["context"], r["object-type"]) for r in default_rows
    )
    for key, seats in default_demos.seats.items():
        for object_type in SETTING_TYPES:
            assert counts[(*key, object_type)] == config.episodes_per_group * len(seats)
        for object_type in SHARED_TYPES:
            assert counts[(*key, object_type)] == config.episodes_per_group
    episodes = {r["episode"] for r in default_rows}
    assert "ALICE-BREAKFAST-007" in episodes
    assert len(episodes) == len(default_demos.seats) * config.episodes_per_group


def test_default_seats_cover_near_far_and_bottom(default_demos: GeneratedDemonstrations) -> None:
    table = TableRect()
    for seats in default_demos.seats.values():
        assert sorted(seat.side for seat in seats) == ["bottom", "far", "near"]
        for seat in seats:
            if seat.side == "near":
                assert seat.x == table.x_max and seat.facing == pytest.approx(math.pi)
            elif seat.side == "far":
                assert seat.x == table.x_min and seat.facing == pytest.approx(0.0)
            else:
                assert seat.y == table.y_min and seat.facing == pytest.approx(math.pi / 2)


def test_groups_get_different_seats(default_demos: GeneratedDemonstrations) -> None:
    arrangements = {seats for seats in default_demos.seats.values()}
    assert len(arrangements) == len(default_demos.seats)


def test_spoon_yaws_follow_the_seat_side(default_demos: GeneratedDemonstrations) -> None:
    table = TableRect()
    side_of: dict[tuple[str, str, str, str], tuple[Seat, ...]] = dict(default_demos.seats)
    checked = Counter[str]()
    for row in default_demos.rows:
        if row.object_type != "SpoonSoup":
            continue
        seats = side_of[(row.kitchen, row.human, row.table_name, row.context)]
        seat = min(seats, key=lambda s: math.dist(expected_setting(s, "SpoonSoup")[:2], (row.to_x, row.to_y)))
        target = {"near": 0.0, "far": math.pi, "bottom": -math.pi / 2}[seat.side]
        assert _circular_distance(row.to_yaw, target) < 0.4
        if seat.side == "near":
            assert abs(row.to_x - (-0.65)) < 0.15
        if seat.side == "far":
            assert abs(row.to_x - (-1.2)) < 0.15
        if seat.side == "bottom":
            assert abs(row.to_y - (table.y_min + 0.1)) < 0.15
        checked[seat.side] += 1
    assert set(checked) == {"near", "far", "bottom"}
    far_yaws = [row.to_yaw for row in default_demos.rows if row.object_type == "SpoonSoup" and row.to_yaw > 2.5]
    assert far_yaws and any(row.to_yaw < -2.5 for row in default_demos.rows if row.object_type == "SpoonSoup")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("n_seats", [1, 2, 3, 5, 8])
def test_settings_are_apart_and_inside(seed: int, n_seats: int) -> None:
    config = GeneratorConfig(seats_per_group=n_seats, episodes_per_group=1, seed=seed)
    table = config.table
    for seats in generate_demonstrations(config).seats.values():
        assert len(seats) == n_seats
        for object_type in SETTING_TYPES:
            points = [expected_setting(seat, object_type) for seat in seats]
            for x, y, yaw in points:
                assert table.contains(x, y, margin=-0.05)
                assert -math.pi < yaw <= math.pi
            for i, p in enumerate(points):
                for q in points[i + 1 :]:
                    assert math.dist(p[:2], q[:2]) >= 0.45
        for seat in seats:
            same_side = [s for s in seats if s.side == seat.side and s != seat]
            assert all(math.dist((seat.x, seat.y), (s.x, s.y)) >= 0.6 - 1e-9 for s in same_side)
            corners = [(table.x_min, table.y_min), (table.x_min, table.y_max)]
            corners += [(table.x_max, table.y_min), (table.x_max, table.y_max)]
            assert all(math.dist((seat.x, seat.y), c) >= 0.35 for c in corners)


def test_setting_items_are_distinct_within_a_seat(default_demos: GeneratedDemonstrations) -> None:
    for seats in default_demos.seats.values():
        for seat in seats:
            points = [expected_setting(seat, t)[:2] for t in SETTING_TYPES]
            for i, p in enumerate(points):
                for q in points[i + 1 :]:
                    assert math.dist(p, q) > 0.04


def test_shared_items_are_near_the_centre() -> None:
    table = TableRect()
    centre = ((table.x_min + table.x_max) / 2, (table.y_min + table.y_max) / 2)
    for object_type in SHARED_TYPES:
        x, y, _ = expected_shared(table, object_type)
        assert math.dist((x, y), centre) < 0.3
        assert object_type in DRAWERS


def test_expected_setting_rejects_unknown_type() -> None:
    seat = Seat(x=-0.515, y=1.5, facing=math.pi, side="near")
    with pytest.raises(UnknownObjectTypeError, match="not a place-setting type"):
        expected_setting(seat, "Teapot")
    with pytest.raises(UnknownObjectTypeError, match="not a shared type"):
        expected_shared(TableRect(), "SpoonSoup")


def test_large_config_has_about_n_groups() -> None:
    config = large_generator_config(100, seed=5)
    assert (len(config.kitchens), len(config.humans), len(config.contexts)) == (2, 5, 10)
    assert config.seed == 5
    for n in (1, 3, 10, 37):
        assert n <= len(large_generator_config(n).groups) <= 2 * n
    with pytest.raises(ConfigError, match="n_groups must be an integer >= 1"):
        large_generator_config(0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seats_per_group": 0}, "seats_per_group must be an integer >= 1"),
        ({"seats_per_group": 9}, "too many seats for table 'IslandArea'"),
        ({"seats_per_group": 8, "allow_top": False}, "too many seats"),
        ({"episodes_per_group": 0}, "episodes_per_group must be an integer >= 1"),
        ({"humans": ()}, "humans must be a non-empty tuple"),
        ({"contexts": ("A", "A")}, "contexts must not repeat a name"),
        ({"kitchens": ("",)}, "kitchens must hold non-empty strings"),
        ({"table_name": ""}, "table_name must be a non-empty string"),
        ({"position_sigma": -0.1}, "position_sigma must be a finite number >= 0"),
        ({"yaw_sigma": math.nan}, "yaw_sigma must be a finite number >= 0"),
        ({"human_shift": 0.5}, "human_shift must be at most 0.1"),
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"table": TableRect(x_min=-1.0, x_max=-0.5)}, r"no room for a seat on side\(s\) \['bottom'\]"),
    ],
)
def test_config_validation(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        GeneratorConfig(**kwargs)  # type: ignore[arg-type]


def test_narrow_table_without_room_for_apart_settings_raises() -> None:
    config = GeneratorConfig(table=TableRect(x_min=-1.2, x_max=-0.5, y_min=0.0, y_max=1.0))
    with pytest.raises(ConfigError, match="found no arrangement of 3 seats"):
        generate_demonstrations(config)


# -- options for harder data: tables at other poses, people who skip items, seats used unevenly --------------


def _small(**options: object) -> GeneratorConfig:
    return GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), **options)  # type: ignore[arg-type]


def test_a_table_at_another_pose_moves_every_destination_rigidly() -> None:
    from costmap_learning.demonstrations.generator import table_to_map

    pose = (2.0, -1.0, 0.7)
    plain = generate_demonstrations(_small())
    moved = generate_demonstrations(_small(table_pose=pose))
    assert len(plain.rows) == len(moved.rows)
    for a, b in zip(plain.rows, moved.rows, strict=True):
        x, y, yaw = table_to_map(pose, a.to_x, a.to_y, a.to_yaw)
        assert (b.to_x, b.to_y) == pytest.approx((x, y), abs=1e-12)
        assert _circular_distance(b.to_yaw, yaw) < 1e-12
        # Storage is in the kitchen, which did not move.
        assert (b.from_x, b.from_y, b.from_yaw) == (a.from_x, a.from_y, a.from_yaw)
    # Distances between destinations are kept.
    first, second = moved.rows[0], moved.rows[1]
    base_first, base_second = plain.rows[0], plain.rows[1]
    assert math.hypot(first.to_x - second.to_x, first.to_y - second.to_y) == pytest.approx(
        math.hypot(base_first.to_x - base_second.to_x, base_first.to_y - base_second.to_y)
    )


def test_people_who_skip_items() -> None:
    full = generate_demonstrations(_small())
    skipping = generate_demonstrations(_small(skip_probability=0.3, skipped_types=("GlassRound",)))
    types = Counter(r.object_type for r in skipping.rows)
    assert "GlassRound" not in types
    n_settings = 3 * 12
    for otype in SETTING_TYPES:
        if otype != "GlassRound":
            assert 0.5 * n_settings < types[otype] < n_settings
    for otype in SHARED_TYPES:
        assert types[otype] == 12
    assert len(skipping.rows) < len(full.rows)
    assert len(skipping.row_seats) == len(skipping.rows)


def test_seats_used_unevenly() -> None:
    demos = generate_demonstrations(_small(seat_use=(1.0, 0.25)))
    per_seat = Counter(s for s in demos.row_seats if s >= 0)
    per_setting = len(SETTING_TYPES)
    assert per_seat[0] == 12 * per_setting
    assert per_seat[2] == 12 * per_setting  # not listed: always set
    assert 0 < per_seat[1] < 6 * per_setting
    assert per_seat[1] % per_setting == 0
    # Each row's seat is the one whose setting it is.
    ((key, seats),) = demos.seats.items()
    for row, s in zip(demos.rows, demos.row_seats, strict=True):
        if s >= 0:
            x, y, _ = expected_setting(seats[s], row.object_type)
            assert math.hypot(row.to_x - x, row.to_y - y) < 0.15
    assert all(k == 3 for (_, otype), k in demos.true_components().items() if otype in SETTING_TYPES)
    assert key[1] == "ALICE"


def test_true_components_count_only_seats_a_type_was_laid_at() -> None:
    demos = generate_demonstrations(_small(seat_use=(1.0, 1.0, 0.05), seed=1))
    used = {s for s in demos.row_seats if s >= 0}
    truth = demos.true_components()
    assert {k for (_, otype), k in truth.items() if otype in SETTING_TYPES} == {len(used)}
    assert {k for (_, otype), k in truth.items() if otype in SHARED_TYPES} == {1}


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"table_pose": (0.0, 1.0)}, "table_pose must be a tuple"),
        ({"table_pose": (0.0, 1.0, math.nan)}, "table_pose must be a tuple"),
        ({"skip_probability": 1.0}, r"skip_probability must be a number in \[0, 1\)"),
        ({"skipped_types": ("Teapot",)}, "skipped_types must be a tuple of setting types"),
        ({"skipped_types": SETTING_TYPES}, "at least one setting type"),
        ({"seat_use": (0.0,)}, r"seat_use must be a tuple of chances in \(0, 1\]"),
        ({"seat_use": (1.0, 1.0, 1.0, 1.0)}, "seat_use has 4 entries for seats_per_group=3"),
    ],
)
def test_bad_options_are_refused(options: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        _small(**options)


def test_the_options_off_leave_the_default_output_unchanged() -> None:
    default = generate_demonstrations(GeneratorConfig()).to_csv_text()
    off = GeneratorConfig(table_pose=(0.0, 0.0, 0.0), skip_probability=0.0, skipped_types=(), seat_use=())
    assert generate_demonstrations(off).to_csv_text() == default
