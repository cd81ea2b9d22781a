"""The demonstration store on a real SQLite file and a real PostgreSQL server (``store_url``)."""

from __future__ import annotations

import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import LoaderConfig
from costmap_learning.demonstrations import DEFAULT_DATA, Demonstrations, load_demonstrations
from costmap_learning.errors import DataFileError, DataRowError, StoreError
from costmap_learning.store import DemonstrationStore, open_store, sqlalchemy_url
from costmap_learning.store.database import EMPTY_CONTENT_VERSION

HEADER = (
    "kitchen_name,human_name,context,object-type,from-location,from-x,from-y,from-orient,"
    "to-location,to-x,to-y,to-orient,arm,table_name"
)


def row(**fields: str) -> dict[str, str]:
    """One valid row as add_rows takes it, with ``fields`` replaced."""
    base = {
        "kitchen_name": "K",
        "human_name": "H",
        "context": "C",
        "table_name": "T",
        "object-type": "Cup",
        "from-location": "Drawer",
        "from-x": "1.0",
        "from-y": "2.0",
        "from-orient": "0.5",
        "to-location": "Table",
        "to-x": "-0.7",
        "to-y": "1.2",
        "to-orient": "3.0",
        "arm": "LEFT",
    }
    base.update(fields)
    return base


def assert_same(a: Demonstrations, b: Demonstrations, *, exact_dtype: bool = True) -> None:
    for field in dataclasses.fields(Demonstrations):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if x is None or y is None:
            assert x is None and y is None, field.name
        else:
            assert x.dtype == y.dtype or (not exact_dtype and x.dtype.kind == y.dtype.kind), field.name
            np.testing.assert_array_equal(x, y, err_msg=field.name)


@pytest.fixture
def store(store_url: str) -> Iterator[DemonstrationStore]:
    with open_store(store_url) as s:
        yield s


def test_import_is_idempotent_per_file_and_line(store: DemonstrationStore, real_data: Path) -> None:
    assert (store.revision(), store.count(), store.content_version()) == (0, 0, EMPTY_CONTENT_VERSION)
    first = store.import_csv(real_data)
    assert (first.added, first.skipped, first.revision) == (357, 0, 1)
    version = store.content_version()
    assert version != EMPTY_CONTENT_VERSION
    again = store.import_csv(real_data)
    assert (again.added, again.skipped, again.revision) == (0, 357, 1)
    assert (store.revision(), store.count(), store.content_version()) == (1, 357, version)


def test_a_file_that_grew_adds_only_its_new_lines(store: DemonstrationStore, tmp_path: Path, real_data: Path) -> None:
    lines = real_data.read_text().splitlines(keepends=True)
    part = tmp_path / "growing.csv"
    part.write_text("".join(lines[:101]))
    assert store.import_csv(part).added == 100
    part.write_text("".join(lines))
    result = store.import_csv(part)
    assert (result.added, result.skipped, result.revision) == (257, 100, 2)
    assert_same(store.load(), load_demonstrations(real_data)[0])


@pytest.mark.parametrize("which", ["real", "bundled"])
def test_import_export_import_round_trips_exactly(
    store_url: str, which: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    source = request.getfixturevalue("real_data") if which == "real" else DEFAULT_DATA
    with open_store(store_url) as store:
        store.import_csv(source)
        exported = tmp_path / "exported.csv"
        assert store.export_csv(exported) == sum(1 for _ in source.open()) - 1
        # The KnowRob header order and the values as in the file: the export is the file, byte for byte.
        assert exported.read_bytes() == source.read_bytes()
        assert_same(store.load(), load_demonstrations(exported)[0])
        assert_same(store.load(), load_demonstrations(source)[0])
        version = store.content_version()
    with open_store(tmp_path / "second.db") as second:
        second.import_csv(exported)
        again = tmp_path / "again.csv"
        second.export_csv(again)
        assert again.read_bytes() == exported.read_bytes()
        assert_same(second.load(), load_demonstrations(exported)[0])
        assert second.content_version() == version  # same content in the same order: same version


def test_a_store_of_mixed_episodes_round_trips_to_the_same_content_version(store_url: str, tmp_path: Path) -> None:
    # Rows without an episode (a file without the column) and rows added with one: the export writes "" for
    # the former, and a store made from the export must have the same content version (the model cache key).
    plain = tmp_path / "plain.csv"
    lines = [",".join(row(**{"to-x": f"-0.{i}"})[name] for name in HEADER.split(",")) for i in range(1, 9)]
    plain.write_text("\n".join([HEADER, *lines]) + "\n")
    with open_store(store_url) as first:
        first.import_csv(plain)
        first.add_rows([row(**{"to-y": f"1.{i}"}) for i in range(5)], source="test", episode="ep-42")
        x1 = tmp_path / "x1.csv"
        assert first.export_csv(x1) == 13
        version = first.content_version()
    with open_store(tmp_path / "second.db") as second:
        second.import_csv(x1)
        x2 = tmp_path / "x2.csv"
        second.export_csv(x2)
        assert x2.read_bytes() == x1.read_bytes()
        assert second.content_version() == version
        assert_same(second.load(), load_demonstrations(x1)[0])


def test_load_equals_loading_the_export_of_mixed_files(
    store: DemonstrationStore, tmp_path: Path, real_data: Path
) -> None:
    # The real data has no episode column, the bundled data has one: the export has it, "" for the real rows.
    store.import_csv(real_data)
    store.import_csv(DEFAULT_DATA)
    store.add_rows([row(), row(**{"to-orient": "4.0"})], source="test", episode="E1")
    exported = tmp_path / "all.csv"
    assert store.export_csv(exported) == 357 + 1008 + 2
    from_file, report = load_demonstrations(exported)
    snap = store.snapshot()
    assert_same(snap.demonstrations, from_file)
    assert snap.report == dataclasses.replace(report, source=snap.report.source)
    assert snap.report.yaws_wrapped == 1  # 4.0 rad wrapped at load, as the loader wraps it
    assert from_file.episode is not None and set(from_file.episode[:357]) == {""}
    assert list(from_file.episode[-2:]) == ["E1", "E1"]


def test_load_of_groups_is_the_same_rows_with_the_same_lines(store: DemonstrationStore) -> None:
    store.import_csv(DEFAULT_DATA)
    everything = store.load()
    wanted = everything.group_keys()[1:3]
    some = store.load(wanted)
    keys = list(zip(everything.kitchen, everything.human, everything.table, everything.context, strict=True))
    mask = np.array([k in wanted for k in keys])
    assert 0 < some.n_rows < everything.n_rows
    assert_same(some, everything.select(mask), exact_dtype=False)  # string widths may differ
    assert store.load([("NO", "SUCH", "GROUP", "HERE")]).n_rows == 0
    assert store.load([]).n_rows == 0


def test_rows_with_a_missing_value_are_kept_and_dropped_at_load(store: DemonstrationStore, tmp_path: Path) -> None:
    data = tmp_path / "nil.csv"
    good = "K,H,C,Cup,D,1,2,0.5,T,-0.7,1.2,3.0,LEFT,T"
    data.write_text(f"{HEADER}\n{good}\nK,H,C,Cup,D,1,2,0.5,T,NIL,1.2,3.0,LEFT,T\n{good}\n")
    assert store.import_csv(data).added == 3
    snap = store.snapshot()
    assert snap.demonstrations.n_rows == 2 and list(snap.demonstrations.line) == [2, 4]
    assert snap.report.dropped_missing == {"to-x": 1} and snap.report.dropped_lines == (3,)
    out = tmp_path / "out.csv"
    assert store.export_csv(out) == 3
    assert out.read_text() == data.read_text()
    assert store.groups_changed_since(0) == {("K", "H", "T", "C")}


def test_a_bad_row_imports_nothing_and_names_line_and_column(store: DemonstrationStore, tmp_path: Path) -> None:
    data = tmp_path / "bad.csv"
    good = "K,H,C,Cup,D,1,2,0.5,T,-0.7,1.2,3.0,LEFT,T"
    data.write_text(f"{HEADER}\n{good}\n{good}\nK,H,C,Cup,D,1,2,0.5,T,-0.7,abc,3.0,LEFT,T\n")
    with pytest.raises(DataRowError, match=r"bad\.csv, line 4, column 'to-y': expected a finite number, got 'abc'"):
        store.import_csv(data)
    assert (store.count(), store.revision()) == (0, 0)
    data.write_text(f"{HEADER}\n{good}\nK,H,C,Cup,D,1,2\n")
    with pytest.raises(DataRowError, match=r"line 3: expected 14 fields as in the header, got 7"):
        store.import_csv(data)
    data.write_text("kitchen_name,human_name\nK,H\n")
    with pytest.raises(DataFileError, match=r"lacks column\(s\)"):
        store.import_csv(data)
    data.write_text(f"{HEADER}\n")
    with pytest.raises(DataFileError, match="has a header but no rows"):
        store.import_csv(data)
    with pytest.raises(DataFileError, match="does not exist"):
        store.import_csv(tmp_path / "missing.csv")
    assert (store.count(), store.revision()) == (0, 0)


def test_add_rows_commits_all_and_reports_the_revision(store: DemonstrationStore) -> None:
    store.import_csv(DEFAULT_DATA)
    before = store.content_version()
    result = store.add_rows([row(), row(**{"human_name": "H2"})], source="test")
    assert (result.added, result.revision) == (2, 2)
    assert store.count() == 1010 and store.content_version() != before
    assert store.groups_changed_since(1) == {("K", "H", "T", "C"), ("K", "H2", "T", "C")}
    assert store.groups_changed_since(2) == set()
    assert len(store.groups_changed_since(0)) == 6
    # Every call adds its rows, also the same rows again (a new batch, not a re-import).
    assert store.add_rows([row()], source="test").revision == 3
    demos = store.load([("K", "H", "T", "C")])
    assert demos.n_rows == 2 and list(demos.line) == [1010, 1012]
    assert list(demos.episode) == ["", ""]  # the bundled data's episode column; these rows have none


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ([row(), row(**{"to-x": "nan"})], r"test, row 1, column 'to-x': expected a finite number, got 'nan'"),
        ([row(), row(**{"from-y": "1e9"})], r"test, row 1, column 'from-y': '1e9' is not a physical value"),
        ([{k: v for k, v in row().items() if k != "to-y"}], r"test, row 0: missing field\(s\) \['to-y'\]"),
        ([row(**{"to-x": None})], r"test, row 0, column 'to-x': expected a string \(or a number\), got None"),  # type: ignore[arg-type]
        ([row(**{"to-location": "a\nb"})], r"test, row 0, column 'to-location': a value may not hold a line break"),
        ([row(), "not a row"], r"test, row 1: expected a mapping of CSV field name to value"),
        ([dict.fromkeys(row(), "")], r"test, row 0: every field is empty"),
        ([row(episode="A")], r"test, row 0, column 'episode': the row's episode 'A' differs from the episode 'B'"),
    ],
)
def test_a_bad_row_adds_nothing_and_names_index_and_field(
    store: DemonstrationStore, rows: list[dict[str, str]], message: str
) -> None:
    with pytest.raises(DataRowError, match=message):
        store.add_rows(rows, source="test", episode="B" if "episode" in message else None)
    assert (store.count(), store.revision()) == (0, 0)


def test_add_rows_takes_numbers_and_keeps_other_columns(store: DemonstrationStore, tmp_path: Path) -> None:
    store.add_rows([row(**{"to-x": -0.7, "to-y": 1, "note": 'a, "quoted" note'})], source="test")  # type: ignore[arg-type]
    out = tmp_path / "out.csv"
    store.export_csv(out)
    text = out.read_text()
    assert text.splitlines()[0] == HEADER + ",note"
    assert '-0.7,1,3.0,LEFT,T,"a, ""quoted"" note"' in text
    demos = store.load()
    assert demos.to_xy.tolist() == [[-0.7, 1.0]]
    with open_store(tmp_path / "again.db") as again:
        again.import_csv(out)
        again.export_csv(tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == text


def test_bad_arguments_of_add_rows_are_package_errors(store: DemonstrationStore) -> None:
    with pytest.raises(DataFileError, match="needs a source"):
        store.add_rows([row()], source=" ")
    with pytest.raises(DataFileError, match="rows must be a sequence of mappings"):
        store.add_rows(row(), source="test")  # type: ignore[arg-type]
    assert store.add_rows([], source="test") == type(store.add_rows([], source="test"))(added=0, revision=0)


def test_content_version_changes_iff_the_content_changes(store_url: str, tmp_path: Path) -> None:
    with open_store(store_url) as one, open_store(tmp_path / "other.db") as other:
        one.add_rows([row(), row(**{"to-x": "0.1"})], source="a")
        other.add_rows([row()], source="b")
        assert one.content_version() != other.content_version()
        other.add_rows([row(**{"to-x": "0.1"})], source="c")  # the same rows, in two batches
        assert one.content_version() == other.content_version()
        other.add_rows([row()], source="c")
        assert one.content_version() != other.content_version()


def test_empty_store_loads_with_a_clear_error_and_exports_a_header(store: DemonstrationStore, tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="holds no demonstrations yet; import a CSV into it first"):
        store.load()
    assert store.export_csv(tmp_path / "empty.csv") == 0
    assert (tmp_path / "empty.csv").read_text().count("\n") == 1


def test_loader_settings_apply_to_import_and_load(store_url: str, tmp_path: Path) -> None:
    loader = LoaderConfig(missing_marker="-", max_abs_coordinate=5.0)
    with open_store(store_url, loader=loader) as store:
        with pytest.raises(DataRowError, match=r"row 0, column 'from-x': '6' is not a physical value"):
            store.add_rows([row(**{"from-x": "6"})], source="test")
        store.add_rows([row(), row(**{"to-location": "-"})], source="test")
        assert store.load().n_rows == 1


CONCURRENT_WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from costmap_learning.store import open_store
    url, name, go, batches = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4])
    store = open_store(url)
    while not go.exists():
        time.sleep(0.01)
    for b in range(batches):
        rows = [{"kitchen_name": "K", "human_name": name, "context": "C", "table_name": "T", "object-type": "Cup",
                 "from-location": "D", "from-x": "1", "from-y": "2", "from-orient": "0", "to-location": "T",
                 "to-x": str(b), "to-y": str(i), "to-orient": "0"} for i in range(3)]
        store.add_rows(rows, source=name)
    store.close()
    """
)


def test_two_writer_processes_lose_nothing(store_url: str, tmp_path: Path) -> None:
    open_store(store_url).close()  # created before the writers start
    go = tmp_path / "go"
    batches = 25
    writers = [
        subprocess.Popen([sys.executable, "-c", CONCURRENT_WRITER, store_url, name, str(go), str(batches)])
        for name in ("ONE", "TWO")
    ]
    go.touch()
    assert [w.wait(timeout=300) for w in writers] == [0, 0]
    with open_store(store_url) as store:
        demos = store.load()
        assert (store.revision(), store.count()) == (2 * batches, 2 * batches * 3)
        assert list(demos.line) == list(range(2, 2 * batches * 3 + 2))  # gapless positions
        for name in ("ONE", "TWO"):
            mine = demos.select(demos.human == name)
            assert sorted(map(tuple, mine.to_xy.tolist())) == [(b, i) for b in range(batches) for i in range(3)]
            # Each writer's rows keep its own order, and each batch is contiguous (all or nothing).
            assert mine.to_xy[:, 0].tolist() == sorted(mine.to_xy[:, 0].tolist())


def test_sqlite_store_is_in_wal_mode(tmp_path: Path) -> None:
    path = tmp_path / "wal.db"
    open_store(str(path)).close()
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_store_urls() -> None:
    assert sqlalchemy_url("some/file.db").drivername == "sqlite"
    assert sqlalchemy_url("some/file.db").database == str(Path("some/file.db").resolve())
    assert sqlalchemy_url("postgresql://u:secret@h:5/db").drivername == "postgresql+psycopg"
    assert sqlalchemy_url("postgres://u@h/db").drivername == "postgresql+psycopg"
    for bad, message in [
        ("", "the store URL is empty"),
        ("sqlite://", "names no file"),
        ("sqlite:///:memory:", "names no file"),
        ("mysql://u:secret@h/db", r"unsupported kind 'mysql'"),
        ("postgresql://u@h", "names no database"),
    ]:
        with pytest.raises(StoreError, match=message) as info:
            sqlalchemy_url(bad)
        assert "secret" not in str(info.value)


def test_what_is_not_a_store_is_refused(tmp_path: Path, real_data: Path) -> None:
    before = real_data.read_bytes()
    with pytest.raises(StoreError, match=r"file is not a database.*is it a CSV"):
        open_store(str(real_data))
    assert real_data.read_bytes() == before
    with pytest.raises(StoreError, match="does not exist; create it first"):
        open_store(str(tmp_path / "no" / "such" / "dir.db"))
    with pytest.raises(StoreError, match="is a directory"):
        open_store(str(tmp_path))
    other = tmp_path / "other.db"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE accounts (id INTEGER)")
    with pytest.raises(StoreError, match=r"a SQLite database of something else \(tables \['accounts'\]\)"):
        open_store(str(other))


def test_a_store_of_another_schema_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    open_store(str(path)).close()
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE store_meta SET schema_version = 99")
    with pytest.raises(StoreError, match="has schema version 99; this version of costmap_learning reads version 1"):
        open_store(str(path))


def test_an_unreachable_postgres_is_a_clear_error() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, never listening: connections are refused
        with pytest.raises(StoreError, match=r"cannot open: .*is the PostgreSQL server running") as info:
            open_store(f"postgresql://user:secret@127.0.0.1:{port}/db")
    assert "secret" not in str(info.value)


KILLED_WRITER = textwrap.dedent(
    """
    import sys
    from costmap_learning.store import open_store
    store = open_store(sys.argv[1])
    row = {"kitchen_name": "K", "human_name": "H", "context": "C", "table_name": "T", "object-type": "Cup",
           "from-location": "D", "from-x": "1", "from-y": "2", "from-orient": "0", "to-location": "T",
           "to-x": "0", "to-y": "0", "to-orient": "0"}
    batch = 0
    while True:
        batch += 1
        result = store.add_rows([dict(row, **{"to-x": str(batch), "to-y": str(i)}) for i in range(50)], source="w")
        print(result.revision, flush=True)  # acknowledged: committed
    """
)


def test_kill_9_during_adds_loses_no_acknowledged_row_and_leaves_no_half_batch(store_url: str) -> None:
    open_store(store_url).close()
    writer = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, store_url], stdout=subprocess.PIPE, text=True, bufsize=1
    )
    assert writer.stdout is not None
    acknowledged = [int(writer.stdout.readline()) for _ in range(5)]
    os.kill(writer.pid, signal.SIGKILL)  # at whatever moment the writer is in: most likely mid-transaction
    writer.wait(timeout=30)
    acknowledged += [int(line) for line in writer.stdout.read().split()]
    with open_store(store_url) as store:
        revision = store.revision()
        assert revision >= max(acknowledged)
        demos = store.load()
        assert store.count() == demos.n_rows == 50 * revision  # whole batches only
        assert sorted(set(demos.to_xy[:, 0].tolist())) == [float(b) for b in range(1, revision + 1)]
        assert store.add_rows([row()], source="after").revision == revision + 1  # the store still takes writes


def test_a_changed_line_is_kept_as_first_imported_with_a_warning(
    store: DemonstrationStore, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    data = tmp_path / "edited.csv"
    data.write_text(f"{HEADER}\nK,H,C,Cup,D,1,2,0.5,T,-0.7,1.2,3.0,LEFT,T\n")
    store.import_csv(data)
    data.write_text(f"{HEADER}\nK,H,C,Cup,D,1,2,0.5,T,-0.9,1.2,3.0,LEFT,T\nK,H,C,Cup,D,1,2,0.5,T,-0.8,1.2,3.0,LEFT,T\n")
    with caplog.at_level("WARNING", logger="costmap_learning.store"):
        result = store.import_csv(data)
    assert (result.added, result.skipped) == (1, 1)
    assert "1 already imported line(s) differ from the stored rows; the stored rows are kept" in caplog.text
    assert store.load().to_xy[:, 0].tolist() == [-0.7, -0.8]


def test_an_export_that_cannot_be_written_is_a_data_file_error(store: DemonstrationStore, tmp_path: Path) -> None:
    store.add_rows([row()], source="test")
    with pytest.raises(DataFileError, match="cannot write"):
        store.export_csv(tmp_path / "no" / "such" / "dir" / "out.csv")
