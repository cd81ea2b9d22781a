"""The demonstration CSV loader: real data, every way a file can be wrong, drops, wraps and garbage."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.config import ColumnNames, LoaderConfig, load_config
from costmap_learning.demonstrations import DEFAULT_DATA, load_demonstrations, parse_demonstrations
from costmap_learning.errors import CostmapLearningError, DataFileError, DataRowError

REAL_COUNTS = {
    "SpoonSoup": 53,
    "Cup": 62,
    "GlassRound": 62,
    "BowlLarge": 40,
    "PlateClassic28": 30,
    "JaNougatBits": 29,
    "BaerenMarkeFrischeAlpenmilch38": 28,
    "KnifeTable": 23,
    "SpoonDessert": 18,
    "HohesCOrange": 12,
}

HEADER = (
    "kitchen_name",
    "human_name",
    "context",
    "object-type",
    "from-location",
    "from-x",
    "from-y",
    "from-orient",
    "to-location",
    "to-x",
    "to-y",
    "to-orient",
    "arm",
    "table_name",
)


def make_row(**overrides: str) -> dict[str, str]:
    """One valid demonstration row keyed by the default column names, with some cells replaced."""
    row = {
        "kitchen_name": "KITCHEN",
        "human_name": "THOMAS",
        "context": "TABLE-SETTING",
        "object-type": "SpoonSoup",
        "from-location": "SinkDrawerLeftTop_05qp",
        "from-x": "0.96921",
        "from-y": "0.83987",
        "from-orient": "3.10899",
        "to-location": "IslandArea",
        "to-x": "-0.70125",
        "to-y": "1.18529",
        "to-orient": "-0.02311",
        "arm": "RIGHT",
        "table_name": "rectangular_table",
    }
    assert set(overrides) <= set(row), f"unknown columns {set(overrides) - set(row)}"
    row.update(overrides)
    return row


def csv_text(rows: list[dict[str, str]], header: tuple[str, ...] = HEADER) -> str:
    lines = [",".join(header)]
    lines += [",".join(row[h] for h in header) for row in rows]
    return "\n".join(lines) + "\n"


def write_csv(tmp_path: Path, rows: list[dict[str, str]], header: tuple[str, ...] = HEADER) -> Path:
    path = tmp_path / "demos.csv"
    path.write_text(csv_text(rows, header), encoding="utf-8")
    return path


# -- the real data --------------------------------------------------------------------------------------


def test_real_data_loads_every_row(real_data: Path) -> None:
    demos, report = load_demonstrations(real_data)
    assert report.rows_read == 357
    assert report.rows_kept == 357
    assert report.rows_dropped == 0
    assert dict(report.dropped_missing) == {}
    assert report.dropped_lines == ()
    assert dict(report.rows_per_type) == REAL_COUNTS
    assert report.below_minimum == ()
    assert demos.n_rows == 357
    assert demos.episode is None
    assert demos.group_keys() == [("KITCHEN", "THOMAS", "rectangular_table", "TABLE-SETTING")]
    assert set(demos.to_location.tolist()) == {"IslandArea"}
    assert demos.from_xy.shape == (357, 2) and demos.to_xy.shape == (357, 2)
    for yaw in (demos.from_yaw, demos.to_yaw):
        assert np.all((yaw > -math.pi) & (yaw <= math.pi))
    # header is line 1, so the data rows are lines 2..358
    assert demos.line.tolist() == list(range(2, 359))


def test_real_data_report_lines_mention_counts(real_data: Path) -> None:
    _, report = load_demonstrations(real_data)
    text = "\n".join(report.lines())
    assert "read 357 rows" in text
    assert "kept 357" in text and "dropped 0" in text
    for otype, count in REAL_COUNTS.items():
        assert f"{otype} {count}" in text


def test_real_data_below_minimum(real_data: Path) -> None:
    _, report = load_demonstrations(real_data, minimum_sample_size=20)
    group = ("KITCHEN", "THOMAS", "rectangular_table", "TABLE-SETTING")
    assert report.below_minimum == ((group, "HohesCOrange", 12), (group, "SpoonDessert", 18))
    assert report.minimum_sample_size == 20
    text = "\n".join(report.lines())
    assert "left out HohesCOrange" in text and "left out SpoonDessert" in text
    assert "minimum_sample_size 20" in text


def test_bundled_data_loads_with_episodes() -> None:
    demos, report = load_demonstrations(None)
    assert report.source == str(DEFAULT_DATA)
    assert report.rows_kept == report.rows_read > 0
    assert demos.episode is not None and demos.episode.shape == (demos.n_rows,)
    assert len(demos.group_keys()) >= 2


def test_demonstration_arrays_are_read_only(tmp_path: Path) -> None:
    demos, _ = load_demonstrations(write_csv(tmp_path, [make_row()]))
    with pytest.raises(ValueError, match="read-only"):
        demos.to_xy[0, 0] = 1.0


# -- files that are not demonstration CSVs --------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match=r"nope\.csv does not exist"):
        load_demonstrations(tmp_path / "nope.csv")


def test_directory(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="is a directory"):
        load_demonstrations(tmp_path)


@pytest.mark.parametrize("content", [b"", b"   \n\n", b"\xef\xbb\xbf", b"\xef\xbb\xbf \r\n"])
def test_empty_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "empty.csv"
    path.write_bytes(content)
    with pytest.raises(DataFileError, match="is empty"):
        load_demonstrations(path)


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "model.bin"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    with pytest.raises(DataFileError, match="binary, not CSV"):
        load_demonstrations(path)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.csv"
    path.write_bytes(csv_text([make_row(human_name="J\xfcrgen")]).encode("latin-1"))
    with pytest.raises(DataFileError, match=r"not UTF-8 text \(byte \d+\)"):
        load_demonstrations(path)


def test_header_only(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="has a header but no rows"):
        load_demonstrations(write_csv(tmp_path, []))


def test_unterminated_quote_is_not_csv(tmp_path: Path) -> None:
    path = tmp_path / "quote.csv"
    path.write_text(csv_text([make_row()]) + '"KITCHEN,THOMAS\n', encoding="utf-8")
    with pytest.raises(DataFileError, match="not valid CSV at line 3: a quoted field opened there is never closed"):
        load_demonstrations(path)


def test_unterminated_quote_names_the_line_where_it_opens(tmp_path: Path) -> None:
    # Issue 9: a quote opened on line 90 was reported at the end of the file (line 358).
    rows = [make_row() for _ in range(356)]
    rows[88] = make_row(**{"to-location": '"IslandArea'})  # line 90: header is line 1, rows[0] line 2
    path = write_csv(tmp_path, rows)
    with pytest.raises(DataFileError, match=r"not valid CSV at line 90: a quoted field .* to line 357") as info:
        load_demonstrations(path)
    assert "line 357:" not in str(info.value).split("(")[0]


def test_quote_closed_on_a_later_line_names_the_opening_line(tmp_path: Path) -> None:
    rows = [make_row() for _ in range(10)]
    rows[3] = make_row(**{"to-location": '"IslandArea'})  # opens on line 5
    rows[7] = make_row(**{"arm": 'RIGHT"x'})  # a quote on line 9 closes it; strict CSV then fails there
    path = write_csv(tmp_path, rows)
    with pytest.raises(DataFileError, match=r"not valid CSV at the record starting at line 5: .*noticed at line 9"):
        load_demonstrations(path)


def test_multiline_record_with_wrong_field_count_names_its_first_line(tmp_path: Path) -> None:
    rows = [make_row() for _ in range(6)]
    rows[2] = make_row(**{"to-location": '"Island'})  # line 4 opens a quote ...
    rows[4] = make_row(**{"arm": 'RIGHT"'})  # ... that line 6 closes: one record of lines 4 to 6
    with pytest.raises(DataRowError, match=r"line 4: expected 14 fields .* runs on to line 6: is a quote unclosed"):
        load_demonstrations(write_csv(tmp_path, rows))


def test_quote_closed_lines_later_in_the_last_column_is_refused_not_merged(tmp_path: Path) -> None:
    # A quote opened in the last field of line 90 and closed in the last field of line 100 gives a record of
    # the right width whose last field holds ten lines: those rows must not silently become one.
    rows = [make_row() for _ in range(120)]
    rows[88] = make_row(table_name='"rectangular_table')  # line 90
    rows[98] = make_row(table_name='rectangular_table"')  # line 100
    with pytest.raises(DataRowError, match=r"line 90, column 'table_name': a quoted field runs on to line 100") as e:
        load_demonstrations(write_csv(tmp_path, rows))
    assert (e.value.line, e.value.column) == (90, "table_name")


@pytest.mark.parametrize("sep", ["\n", "\r\n", "\r"])
def test_unterminated_quote_line_with_any_line_ending(tmp_path: Path, sep: str) -> None:
    rows = [make_row() for _ in range(5)]
    rows[2] = make_row(**{"to-location": '"IslandArea'})
    path = tmp_path / "demos.csv"
    path.write_bytes(csv_text(rows).replace("\n", sep).encode())
    with pytest.raises(DataFileError, match=r"not valid CSV at line 4: a quoted field opened there"):
        load_demonstrations(path)


def test_duplicated_column_is_refused_naming_it(tmp_path: Path) -> None:
    header = (*HEADER, "to-x")
    path = tmp_path / "demos.csv"
    path.write_text(",".join(header) + "\n" + ",".join([*make_row().values(), "5.0"]) + "\n", encoding="utf-8")
    with pytest.raises(DataFileError, match=r"column\(s\) \['to-x'\] appear more than once in the header"):
        load_demonstrations(path)


def test_duplicated_column_is_refused_even_with_surrounding_spaces(tmp_path: Path) -> None:
    path = tmp_path / "demos.csv"
    path.write_text(",".join([*HEADER, " arm "]) + "\n" + ",".join([*make_row().values(), "L"]) + "\n", "utf-8")
    with pytest.raises(DataFileError, match=r"\['arm'\] appear more than once"):
        load_demonstrations(path)


def test_several_empty_column_names_are_not_duplicates(tmp_path: Path) -> None:
    path = tmp_path / "demos.csv"
    path.write_text(",".join([*HEADER, "", ""]) + "\n" + ",".join([*make_row().values(), "", ""]) + "\n", "utf-8")
    demos, _ = load_demonstrations(path)
    assert demos.n_rows == 1


def test_huge_coordinate_on_one_row_is_refused_naming_line_and_column(tmp_path: Path) -> None:
    rows = [make_row() for _ in range(5)]
    rows[2] = make_row(**{"to-x": "1e160"})
    with pytest.raises(DataRowError, match=r"line 4, column 'to-x': '1e160' is not a physical value") as info:
        load_demonstrations(write_csv(tmp_path, rows))
    assert (info.value.line, info.value.column) == (4, "to-x")
    assert "max_abs_coordinate" in str(info.value)


@pytest.mark.parametrize("column", ["from-x", "from-y", "to-y", "from-orient", "to-orient"])
def test_every_numeric_column_is_bounded(tmp_path: Path, column: str) -> None:
    path = write_csv(tmp_path, [make_row(**{column: "-20000.5"})])
    with pytest.raises(DataRowError, match=rf"line 2, column '{column}': '-20000\.5' is not a physical value"):
        load_demonstrations(path)


def test_coordinate_bound_is_configurable(tmp_path: Path) -> None:
    path = write_csv(tmp_path, [make_row(**{"to-x": "50.0"})])
    demos, _ = load_demonstrations(path)
    assert demos.to_xy[0, 0] == 50.0
    with pytest.raises(DataRowError, match="at most 10 metres"):
        load_demonstrations(path, LoaderConfig(max_abs_coordinate=10.0))
    config = load_config(_toml(tmp_path, "[loader]\nmax_abs_coordinate = 10\n"))
    with pytest.raises(DataRowError, match="column 'to-x'"):
        load_demonstrations(path, config.loader)


def test_coordinate_at_the_bound_is_kept(tmp_path: Path) -> None:
    demos, _ = load_demonstrations(write_csv(tmp_path, [make_row(**{"to-y": "-10000"})]))
    assert demos.to_xy[0, 1] == -10000.0


def test_summary_is_one_line_with_drops_per_column(tmp_path: Path) -> None:
    rows = [make_row(), make_row(**{"to-x": "NIL"}), make_row(**{"to-x": ""}), make_row(**{"context": "NIL"})]
    _, report = load_demonstrations(write_csv(tmp_path, rows))
    summary = report.summary()
    assert "\n" not in summary
    assert summary.endswith("kept 1 of 4 rows, dropped 3 (missing value in 'context' 1, 'to-x' 2)")
    assert summary.startswith(str(tmp_path))
    assert report.summary(with_source=False) == "kept 1 of 4 rows, dropped 3 (missing value in 'context' 1, 'to-x' 2)"


def test_summary_without_drops(tmp_path: Path) -> None:
    _, report = load_demonstrations(write_csv(tmp_path, [make_row()]))
    assert report.summary(with_source=False) == "kept 1 of 1 rows, dropped none"


def test_missing_columns_named_and_found_listed(tmp_path: Path) -> None:
    header = tuple(h for h in HEADER if h not in ("to-x", "from-orient"))
    path = write_csv(tmp_path, [make_row()], header)
    with pytest.raises(DataFileError, match=r"lacks column\(s\) \['from-orient', 'to-x'\]") as info:
        load_demonstrations(path)
    message = str(info.value)
    assert "found [" in message
    for column in header:
        assert repr(column) in message
    assert "[columns]" in message
    assert not isinstance(info.value, DataRowError)


def test_optional_columns_may_be_absent(tmp_path: Path) -> None:
    header = tuple(h for h in HEADER if h != "arm")
    demos, report = load_demonstrations(write_csv(tmp_path, [make_row()], header))
    assert report.rows_kept == 1 and demos.episode is None


# -- bad values ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("column", "value"),
    [
        ("from-x", "abc"),
        ("to-y", "1.2.3"),
        ("from-orient", "north"),
        ("to-orient", "nan"),
        ("to-x", "NaN"),
        ("from-y", "inf"),
        ("to-orient", "-Infinity"),
        ("from-x", "1e400"),
    ],
)
def test_bad_number_names_line_and_column(tmp_path: Path, column: str, value: str) -> None:
    rows = [make_row(), make_row(), make_row(**{column: value}), make_row()]
    with pytest.raises(DataRowError, match=rf"line 4, column '{column}': expected a finite number") as info:
        load_demonstrations(write_csv(tmp_path, rows))
    assert info.value.line == 4
    assert info.value.column == column
    assert repr(value) in str(info.value)
    assert isinstance(info.value, DataFileError)


@pytest.mark.parametrize("n_fields", [len(HEADER) - 1, len(HEADER) + 1])
def test_wrong_field_count(tmp_path: Path, n_fields: int) -> None:
    text = csv_text([make_row(), make_row()])
    lines = text.splitlines()
    cells = lines[2].split(",")
    cells = cells[:n_fields] if n_fields < len(cells) else [*cells, "extra"]
    lines[2] = ",".join(cells)
    path = tmp_path / "fields.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(DataRowError, match=rf"line 3: expected {len(HEADER)} fields .* got {n_fields}") as info:
        load_demonstrations(path)
    assert info.value.line == 3


def test_blank_lines_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "blank.csv"
    text = csv_text([make_row(), make_row()])
    path.write_text(text.replace("\n", "\n\n", 2), encoding="utf-8")
    _, report = load_demonstrations(path)
    assert report.rows_read == 2 and report.rows_kept == 2


# -- missing values ------------------------------------------------------------------------------------


def test_nil_rows_dropped_and_counted(tmp_path: Path) -> None:
    rows = [
        make_row(),
        make_row(**{"to-x": "NIL"}),
        make_row(**{"to-x": "NIL", "from-orient": "NIL"}),
        make_row(**{"from-location": "NIL"}),
        make_row(**{"object-type": ""}),
        make_row(arm="NIL"),  # arm is optional: a NIL there is kept
        make_row(),
    ]
    demos, report = load_demonstrations(write_csv(tmp_path, rows))
    assert report.rows_read == 7
    assert report.rows_kept == 3
    assert report.rows_dropped == 4
    # a row counts once, under its first missing required column
    assert dict(report.dropped_missing) == {"to-x": 1, "from-orient": 1, "from-location": 1, "object-type": 1}
    assert report.dropped_lines == (3, 4, 5, 6)
    assert demos.line.tolist() == [2, 7, 8]
    text = "\n".join(report.lines())
    assert "dropped 4" in text
    assert "dropped 1 row(s) with a missing value in 'to-x'" in text
    assert "dropped lines: 3, 4, 5, 6" in text
    assert dict(report.dropped_per_type) == {"SpoonSoup": 3, "(missing type)": 1}
    assert "dropped rows per object type: (missing type) 1, SpoonSoup 3" in text


def test_custom_missing_marker_argument(tmp_path: Path) -> None:
    rows = [make_row(), make_row(**{"to-y": "?"}), make_row(**{"to-y": "NIL"})]
    path = write_csv(tmp_path, rows)
    with pytest.raises(DataRowError, match="line 4, column 'to-y'"):
        load_demonstrations(path, missing_marker="?")
    _, report = load_demonstrations(write_csv(tmp_path, rows[:2]), missing_marker="?")
    assert report.rows_kept == 1 and dict(report.dropped_missing) == {"to-y": 1}


def test_custom_missing_marker_config(tmp_path: Path) -> None:
    rows = [make_row(), make_row(**{"from-x": "-"}), make_row(context="-")]
    _, report = load_demonstrations(write_csv(tmp_path, rows), LoaderConfig(missing_marker="-"))
    assert report.rows_kept == 1
    assert dict(report.dropped_missing) == {"context": 1, "from-x": 1}
    # the argument overrides the config
    with pytest.raises(DataRowError, match="line 3, column 'from-x'"):
        load_demonstrations(write_csv(tmp_path, rows), LoaderConfig(missing_marker="-"), missing_marker="NIL")


# -- custom column names --------------------------------------------------------------------------------

RENAMED = {
    "kitchen_name": "env",
    "human_name": "person",
    "object-type": "type",
    "from-x": "sx",
    "from-y": "sy",
    "from-orient": "syaw",
    "to-x": "dx",
    "to-y": "dy",
    "to-orient": "dyaw",
}
RENAMED_COLUMNS = ColumnNames(
    kitchen="env",
    human="person",
    object_type="type",
    from_x="sx",
    from_y="sy",
    from_yaw="syaw",
    to_x="dx",
    to_y="dy",
    to_yaw="dyaw",
)


def renamed_csv(tmp_path: Path) -> Path:
    header = tuple(RENAMED.get(h, h) for h in HEADER)
    rows = [{RENAMED.get(k, k): v for k, v in make_row(**{"to-x": f"-0.{70 + i}"}).items()} for i in range(3)]
    return write_csv(tmp_path, rows, header)


def test_default_columns_reject_renamed_file(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match=r"lacks column\(s\) \['kitchen_name', 'human_name'"):
        load_demonstrations(renamed_csv(tmp_path))


def test_custom_columns_argument(tmp_path: Path) -> None:
    demos, report = load_demonstrations(renamed_csv(tmp_path), columns=RENAMED_COLUMNS)
    assert report.rows_kept == 3
    assert demos.to_xy[:, 0].tolist() == [-0.70, -0.71, -0.72]
    assert demos.object_type.tolist() == ["SpoonSoup"] * 3
    _, report = load_demonstrations(renamed_csv(tmp_path), LoaderConfig(columns=RENAMED_COLUMNS))
    assert report.rows_kept == 3


def test_custom_columns_toml(tmp_path: Path) -> None:
    config_path = tmp_path / "columns.toml"
    config_path.write_text(
        "[columns]\n"
        + "".join(
            f'{field} = "{getattr(RENAMED_COLUMNS, field)}"\n'
            for field in (
                "kitchen",
                "human",
                "object_type",
                "from_x",
                "from_y",
                "from_yaw",
                "to_x",
                "to_y",
                "to_yaw",
            )
        )
        + '[loader]\nmissing_marker = "?"\n',
        encoding="utf-8",
    )
    config = load_config(config_path)
    assert config.loader.columns == RENAMED_COLUMNS
    assert config.loader.missing_marker == "?"
    demos, report = load_demonstrations(renamed_csv(tmp_path), config.loader)
    assert report.rows_kept == 3
    assert demos.kitchen.tolist() == ["KITCHEN"] * 3


def test_custom_columns_bad_value_names_custom_column(tmp_path: Path) -> None:
    path = renamed_csv(tmp_path)
    path.write_text(path.read_text(encoding="utf-8").replace("-0.71", "x"), encoding="utf-8")
    with pytest.raises(DataRowError, match="line 3, column 'dx'") as info:
        load_demonstrations(path, columns=RENAMED_COLUMNS)
    assert info.value.column == "dx"


# -- yaw wrapping ---------------------------------------------------------------------------------------


def test_yaws_wrapped_and_counted(tmp_path: Path) -> None:
    rows = [
        make_row(**{"to-orient": "3.5"}),
        make_row(**{"to-orient": "-3.141592653589793", "from-orient": "7.0"}),
        make_row(**{"to-orient": "3.141592653589793", "from-orient": "-0.5"}),
    ]
    demos, report = load_demonstrations(write_csv(tmp_path, rows))
    assert report.yaws_wrapped == 3
    assert demos.to_yaw[0] == pytest.approx(3.5 - 2 * math.pi)
    assert demos.to_yaw[1] == math.pi
    assert demos.from_yaw[1] == pytest.approx(7.0 - 2 * math.pi)
    assert demos.to_yaw[2] == math.pi  # pi itself is inside (-pi, pi]
    assert demos.from_yaw[2] == -0.5
    assert np.all((demos.to_yaw > -math.pi) & (demos.to_yaw <= math.pi))
    assert "wrapped 3 yaw value(s) into (-pi, pi]" in "\n".join(report.lines())


def test_no_wrap_line_when_nothing_wrapped(tmp_path: Path) -> None:
    _, report = load_demonstrations(write_csv(tmp_path, [make_row()]))
    assert report.yaws_wrapped == 0
    assert not any("wrapped" in line for line in report.lines())


# -- below minimum ---------------------------------------------------------------------------------------


def test_below_minimum_per_group(tmp_path: Path) -> None:
    rows = (
        [make_row(**{"object-type": "BowlLarge"}) for _ in range(3)]
        + [make_row(**{"object-type": "Cup"}) for _ in range(5)]
        + [make_row(**{"object-type": "Cup", "context": "BRUNCH"}) for _ in range(2)]
    )
    _, report = load_demonstrations(write_csv(tmp_path, rows), minimum_sample_size=4)
    assert dict(report.rows_per_type) == {"BowlLarge": 3, "Cup": 7}
    assert report.below_minimum == (
        (("KITCHEN", "THOMAS", "rectangular_table", "BRUNCH"), "Cup", 2),
        (("KITCHEN", "THOMAS", "rectangular_table", "TABLE-SETTING"), "BowlLarge", 3),
    )
    _, report = load_demonstrations(write_csv(tmp_path, rows), minimum_sample_size=1)
    assert report.below_minimum == ()


# -- garbage in, only our errors out ------------------------------------------------------------------

GARBAGE_SETTINGS = settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


def _check_outcome(raw: bytes) -> None:
    try:
        demos, report = parse_demonstrations(raw, "garbage.csv")
    except CostmapLearningError as exc:
        assert isinstance(exc, DataFileError)
        assert str(exc)
        if isinstance(exc, DataRowError):
            assert exc.line >= 2
        return
    assert report.rows_kept == demos.n_rows <= report.rows_read
    assert report.rows_kept + sum(report.dropped_missing.values()) == report.rows_read
    assert np.isfinite(demos.to_xy).all() and np.isfinite(demos.from_xy).all()
    for yaw in (demos.from_yaw, demos.to_yaw):
        assert np.all((yaw > -math.pi) & (yaw <= math.pi))


@GARBAGE_SETTINGS
@given(st.binary(max_size=2000))
def test_arbitrary_bytes(raw: bytes) -> None:
    _check_outcome(raw)


@GARBAGE_SETTINGS
@given(st.binary(max_size=500))
def test_arbitrary_bytes_after_header(tail: bytes) -> None:
    _check_outcome((",".join(HEADER) + "\n").encode() + tail)


NUMBERISH = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(min_value=-10, max_value=10).map(str),
    st.integers(min_value=-(10**400), max_value=10**400).map(str),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "-1e-999", "NIL", "", " ", "0x1p3", "1_0", "٣"]),
)
CELL = st.one_of(
    NUMBERISH,
    st.text(max_size=12),
    st.text(alphabet=',"\r\n\t ;NIL', max_size=6),
)


@GARBAGE_SETTINGS
@given(st.lists(st.lists(CELL, min_size=len(HEADER) - 1, max_size=len(HEADER) + 1), max_size=8))
def test_arbitrary_cells(rows: list[list[str]]) -> None:
    text = ",".join(HEADER) + "\n" + "\n".join(",".join(row) for row in rows)
    _check_outcome(text.encode("utf-8", errors="surrogatepass"))


@GARBAGE_SETTINGS
@given(
    st.lists(
        st.fixed_dictionaries({h: NUMBERISH if h in ColumnNames().numeric else st.text(max_size=8) for h in HEADER}),
        max_size=8,
    )
)
def test_arbitrary_values_in_well_formed_rows(rows: list[dict[str, str]]) -> None:
    lines = [",".join(HEADER)]
    for row in rows:
        lines.append(",".join('"' + row[h].replace('"', '""') + '"' for h in HEADER))
    _check_outcome(("\n".join(lines) + "\n").encode("utf-8", errors="surrogatepass"))


def _toml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "config.toml"
    path.write_text(text, encoding="utf-8")
    return path


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.floats(allow_nan=True, allow_infinity=True), column=st.sampled_from(["from-x", "to-y", "to-orient"]))
def test_any_number_loads_within_the_bound_or_names_line_and_column(tmp_path: Path, value: float, column: str) -> None:
    path = write_csv(tmp_path, [make_row(), make_row(**{column: repr(value)})])
    try:
        demos, _ = load_demonstrations(path)
    except DataRowError as exc:
        assert (exc.line, exc.column) == (3, column)
        assert not (math.isfinite(value) and abs(value) <= 1e4)
    else:
        assert math.isfinite(value) and abs(value) <= 1e4
        assert demos.n_rows == 2
