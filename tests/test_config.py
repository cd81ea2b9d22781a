"""Config records and the TOML file that sets them."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from costmap_learning.config import ColumnNames, Config, FitConfig, LoaderConfig, TableConfig, TableRect, load_config
from costmap_learning.errors import ConfigError, CostmapLearningError

FULL_TOML = """
vocabulary = "vocab.toml"

[columns]
kitchen = "env"
human = "person"
context = "occasion"
table = "table"
object_type = "type"
from_location = "source"
from_x = "sx"
from_y = "sy"
from_yaw = "syaw"
to_location = "target"
to_x = "tx"
to_y = "ty"
to_yaw = "tyaw"
arm = "hand"
episode = "run"

[loader]
missing_marker = "?"

[fit]
minimum_sample_size = 5
k_min = 3
k_max = 6
storage_components = 2
random_state = 42
n_jobs = 1

[table]
name = "Desk"
x_min = 0
x_max = 1.5
y_min = -1.0
y_max = 0.5
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "config.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults() -> None:
    config = load_config(None)
    assert config == Config()
    assert config.loader == LoaderConfig()
    assert config.loader.missing_marker == "NIL"
    assert config.loader.columns.object_type == "object-type"
    assert config.loader.columns.to_yaw == "to-orient"
    assert config.fit == FitConfig(minimum_sample_size=10, k_min=2, k_max=9, storage_components=1)
    assert config.table == TableRect("IslandArea", -1.32, -0.515, 0.565, 3.02)
    assert config.vocabulary is None


def test_empty_file_gives_defaults(tmp_path: Path) -> None:
    assert load_config(write(tmp_path, "")) == Config()


def test_column_names_required_and_numeric() -> None:
    names = ColumnNames()
    assert "arm" not in names.required and "episode" not in names.required
    assert len(names.required) == 13
    assert names.numeric == ("from-x", "from-y", "from-orient", "to-x", "to-y", "to-orient")


def test_full_file(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, FULL_TOML))
    assert config.loader.columns == ColumnNames(
        kitchen="env",
        human="person",
        context="occasion",
        table="table",
        object_type="type",
        from_location="source",
        from_x="sx",
        from_y="sy",
        from_yaw="syaw",
        to_location="target",
        to_x="tx",
        to_y="ty",
        to_yaw="tyaw",
        arm="hand",
        episode="run",
    )
    assert config.loader.missing_marker == "?"
    assert config.fit == FitConfig(
        minimum_sample_size=5, k_min=3, k_max=6, storage_components=2, random_state=42, n_jobs=1
    )
    assert config.table == TableRect(name="Desk", x_min=0.0, x_max=1.5, y_min=-1.0, y_max=0.5)
    # the vocabulary path is relative to the config file
    assert config.vocabulary == (tmp_path / "vocab.toml").resolve()


def test_partial_file_keeps_other_defaults(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, "[fit]\nrandom_state = 7\n"))
    assert config.fit == FitConfig(random_state=7)
    assert config.loader == LoaderConfig()
    assert config.table == TableRect()


def test_unknown_section(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown section\(s\) \['colums'\]; known are columns"):
        load_config(write(tmp_path, '[colums]\nkitchen = "env"\n'))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[fit]\nseed = 1\n", r"\[fit\]: unknown key\(s\) \['seed'\]; known keys are \[.*'random_state'"),
        ('[columns]\nobject = "x"\n', r"\[columns\]: unknown key\(s\) \['object'\]"),
        ("[table]\nwidth = 1.0\n", r"\[table\]: unknown key\(s\) \['width'\]"),
        ('[loader]\nmarker = "?"\n', r"\[loader\]: unknown key\(s\) \['marker'\]"),
    ],
)
def test_unknown_key(tmp_path: Path, text: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ('[fit]\nk_max = "9"\n', r"\[fit\]\.k_max: expected int, got '9'"),
        ("[fit]\nrandom_state = 1.5\n", r"\[fit\]\.random_state: expected int, got 1\.5"),
        ("[fit]\nn_jobs = true\n", r"\[fit\]\.n_jobs: expected int, got True"),
        ("[columns]\nkitchen = 3\n", r"\[columns\]\.kitchen: expected str, got 3"),
        ('[table]\nx_min = "left"\n', r"\[table\]\.x_min: expected float, got 'left'"),
        ("[table]\ny_max = false\n", r"\[table\]\.y_max: expected float, got False"),
        ("[loader]\nmissing_marker = 0\n", r"missing_marker: expected a string, got 0"),
        ("vocabulary = 3\n", r"vocabulary must be a file path string, got 3"),
        ("fit = 3\n", r"\[fit\]: expected a table, got int"),
    ],
)
def test_wrong_value_type(tmp_path: Path, text: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[fit]\nk_min = 5\nk_max = 3\n", r"need 1 <= k_min <= k_max, got k_min=5, k_max=3"),
        ("[fit]\nminimum_sample_size = 0\n", r"\[fit\]: minimum_sample_size must be >= 2 .*, got 0"),
        ("[fit]\nminimum_sample_size = 1\n", r"\[fit\]: minimum_sample_size must be >= 2 .*single row.*, got 1"),
        ("[loader]\nmax_abs_coordinate = 0\n", r"\[loader\]: max_abs_coordinate must be a positive finite"),
        ("[loader]\nmax_abs_coordinate = -5.0\n", r"max_abs_coordinate must be a positive finite.*got -5\.0"),
        ("[loader]\nmax_abs_coordinate = inf\n", r"max_abs_coordinate must be a positive finite.*got inf"),
        ("[loader]\nmax_abs_coordinate = nan\n", r"max_abs_coordinate must be a positive finite.*got nan"),
        ("[table]\nx_min = 1.0\nx_max = 0.0\n", r"needs x_min < x_max and y_min < y_max"),
    ],
)
def test_invalid_values_in_file(tmp_path: Path, text: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize("text", ["[fit\n", "k = \n", "[fit]\nk_min = 2\nk_min = 3\n", "a = 'unterminated\n"])
def test_bad_toml(tmp_path: Path, text: str) -> None:
    with pytest.raises(ConfigError, match=r"config\.toml is not valid TOML"):
        load_config(write(tmp_path, text))


def test_deeply_nested_toml_is_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(write(tmp_path, "a = " + "[" * 100_000))


def test_non_utf8_is_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "config.toml"
    path.write_bytes(b'[loader]\nmissing_marker = "\xff"\n')
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read config file .*nope\.toml"):
        load_config(tmp_path / "nope.toml")


def test_directory_is_not_a_config(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path)


def test_config_error_is_ours() -> None:
    assert issubclass(ConfigError, CostmapLearningError)
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"minimum_sample_size": 0}, r"minimum_sample_size must be >= 2 .*, got 0"),
        ({"minimum_sample_size": 1}, r"minimum_sample_size must be >= 2 .*, got 1"),
        ({"minimum_sample_size": 2.5}, r"minimum_sample_size must be an integer, got 2\.5"),
        ({"n_jobs": True}, r"n_jobs must be an integer, got True"),
        ({"k_min": 0}, r"need 1 <= k_min <= k_max, got k_min=0, k_max=9"),
        ({"k_min": 4, "k_max": 3}, r"got k_min=4, k_max=3"),
        ({"storage_components": 0}, r"storage_components must be >= 1, got 0"),
        ({"n_jobs": 0}, r"n_jobs must be >= 1, got 0"),
    ],
)
def test_fit_config_validation(kwargs: dict[str, int], pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        FitConfig(**kwargs)


def test_fit_config_edge_values_are_valid() -> None:
    config = FitConfig(minimum_sample_size=2, k_min=3, k_max=3, storage_components=1, n_jobs=1)
    assert config.k_min == config.k_max == 3


def test_minimum_sample_size_below_two_is_refused_by_replace_too() -> None:
    # The CLI flag and the node parameter apply their value with dataclasses.replace, which validates.
    with pytest.raises(ConfigError, match=r"minimum_sample_size must be >= 2"):
        dataclasses.replace(FitConfig(), minimum_sample_size=1)


def test_loader_max_abs_coordinate_default_and_file(tmp_path: Path) -> None:
    assert LoaderConfig().max_abs_coordinate == 1e4
    assert load_config(None).loader.max_abs_coordinate == 1e4
    config = load_config(write(tmp_path, "[loader]\nmax_abs_coordinate = 50\n"))
    assert config.loader.max_abs_coordinate == 50.0
    assert isinstance(config.loader.max_abs_coordinate, float)


@pytest.mark.parametrize("bound", [0.0, -1.0, math.inf, math.nan, "big", True, 1e200, 1.000001e9])
def test_loader_max_abs_coordinate_validation(bound: object) -> None:
    with pytest.raises(ConfigError, match="max_abs_coordinate must be a positive finite number"):
        LoaderConfig(max_abs_coordinate=bound)  # type: ignore[arg-type]


def test_loader_max_abs_coordinate_wrong_type_in_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\[loader\]\.max_abs_coordinate: expected a number of metres, got 'x'"):
        load_config(write(tmp_path, '[loader]\nmax_abs_coordinate = "x"\n'))


def test_fit_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        FitConfig().k_max = 4  # type: ignore[misc]


def test_fingerprint_ignores_n_jobs() -> None:
    assert FitConfig(n_jobs=1).fingerprint() == FitConfig(n_jobs=8).fingerprint()


@pytest.mark.parametrize(
    "change",
    [{"random_state": 1}, {"minimum_sample_size": 11}, {"k_min": 3}, {"k_max": 8}, {"storage_components": 2}],
)
def test_fingerprint_changes_with_model_parameters(change: dict[str, int]) -> None:
    assert FitConfig(**change).fingerprint() != FitConfig().fingerprint()


def test_fingerprint_is_stable() -> None:
    first = FitConfig(random_state=3).fingerprint()
    assert first == FitConfig(random_state=3).fingerprint()
    assert len(first) == 64 and int(first, 16) >= 0


def test_table_rect_contains() -> None:
    table = TableRect()
    assert table.contains(-0.9, 1.5)
    assert table.contains(-1.32, 0.565)
    assert not table.contains(-0.5, 1.5)
    assert table.contains(-0.5, 1.5, margin=0.02)


@pytest.mark.parametrize("text", ['loader = "x"', "loader = 5", "fit = 3", 'columns = "a"'])
def test_scalar_sections_are_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match="expected a table"):
        load_config(path)


@pytest.mark.parametrize("value", [-1, 2**32, 99999999999])
def test_random_state_range(value: int) -> None:
    with pytest.raises(ConfigError, match=r"random_state must be an integer in 0\.\.2\*\*32 - 1"):
        FitConfig(random_state=value)


def test_one_name_for_two_columns_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\['from-x'\] is given for several columns"):
        ColumnNames(to_x="from-x")
    path = tmp_path / "c.toml"
    path.write_text('[columns]\nto_x = "from-x"\n')
    with pytest.raises(ConfigError, match="several columns"):
        load_config(path)
    with pytest.raises(ConfigError, match="non-empty strings"):
        ColumnNames(to_x="")


# -- [tables.NAME]: a table's pose in the map and its size (issue 11 §2) -------------------------------------


TABLES_TOML = """
[table]
name = "IslandArea"
x_min = -1.32
x_max = -0.515
y_min = 0.565
y_max = 3.02

[tables.rectangular_table]
x = -0.9175
y = 1.7925
yaw = 0.5
length = 0.805
width = 2.455

[tables.round_table]
x = 3
y = -1
length = 1.2
width = 1.2
"""


def test_tables_load_with_their_pose_and_size(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(TABLES_TOML)
    config = load_config(path)
    assert config.table == TableRect()  # the old [table] rectangle still loads, and stays what it was
    assert [t.name for t in config.tables] == ["rectangular_table", "round_table"]
    poses = config.table_poses()
    assert (poses["rectangular_table"].x, poses["rectangular_table"].yaw) == (-0.9175, 0.5)
    assert (poses["round_table"].x, poses["round_table"].y, poses["round_table"].yaw) == (3.0, -1.0, 0.0)
    frame = config.table_frames()["rectangular_table"]
    # The table in its own frame: at the origin, with the configured size.
    assert (frame.pose.is_identity, frame.length, frame.width) == (True, 0.805, 2.455)
    assert config.frames_fingerprint() and Config().frames_fingerprint() == ""
    assert Config().tables == () and Config().table_poses() == {}


def test_the_frames_fingerprint_follows_the_poses_and_sizes() -> None:
    a = Config(tables=(TableConfig("t", 1.0, 2.0, 1.0, 1.0, yaw=0.1),))
    b = Config(tables=(TableConfig("t", 1.0, 2.0, 1.0, 1.0, yaw=0.2),))
    c = Config(tables=(TableConfig("t", 1.0, 2.0, 3.0, 1.0, yaw=0.1),))  # a longer top: other seats
    assert len({a.frames_fingerprint(), b.frames_fingerprint(), c.frames_fingerprint()}) == 3
    assert (
        a.frames_fingerprint() == Config(tables=(TableConfig("t", 1.0, 2.0, 1.0, 1.0, yaw=0.1),)).frames_fingerprint()
    )


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[tables.t]\nx = 0\ny = 0\nlength = 1\n", r"\[tables.t\]: missing key\(s\) \['width'\]"),
        (
            "[tables.t]\nx = 0\ny = 0\nlength = 1\nwidth = 1\nheight = 2\n",
            r"\[tables.t\]: unknown key\(s\) \['height'\]",
        ),
        ("[tables.t]\nx = 'a'\ny = 0\nlength = 1\nwidth = 1\n", r"\[tables.t\]: table 't': x must be a finite number"),
        ("[tables.t]\nx = nan\ny = 0\nlength = 1\nwidth = 1\n", r"x must be a finite number, got nan"),
        ("[tables.t]\nx = true\ny = 0\nlength = 1\nwidth = 1\n", r"x must be a finite number, got True"),
        ("[tables.t]\nx = 0\ny = 0\nlength = 0\nwidth = 1\n", r"length must be a number of metres in \(0, 100\]"),
        ("[tables.t]\nx = 0\ny = 0\nlength = 1\nwidth = -1\n", r"width must be a number of metres in \(0, 100\]"),
        ("[tables.t]\nx = 1e5\ny = 0\nlength = 1\nwidth = 1\n", r"x = 100000 m is not a physical position"),
        ("[tables.t]\nx = 0\ny = 0\nyaw = 7\nlength = 1\nwidth = 1\n", r"yaw must be radians in \[-2 pi, 2 pi\]"),
        ("[tables]\nt = 3\n", r"\[tables.t\]: expected a table with keys"),
        ("tables = 3\n", r"\[tables\]: expected tables \[tables.NAME\]"),
    ],
)
def test_bad_tables_name_the_table_and_the_key(tmp_path: Path, text: str, pattern: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_config(path)


def test_a_table_is_configured_once() -> None:
    table = TableConfig("t", 0.0, 0.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match=r"each table is configured once; \['t'\]"):
        Config(tables=(table, table))
    with pytest.raises(ConfigError, match="a table needs a non-empty name"):
        TableConfig(" ", 0.0, 0.0, 1.0, 1.0)
