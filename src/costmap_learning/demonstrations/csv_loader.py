"""Read demonstration CSVs in the KnowRob export format (SPEC 2.1).

The loader turns every way a file can be wrong into a :class:`~costmap_learning.errors.DataFileError`
naming the file, and every bad value into a :class:`~costmap_learning.errors.DataRowError` naming the line
and the column. Rows with missing values are dropped and counted; yaws outside (-pi, pi] are wrapped and
counted. The returned :class:`LoadReport` accounts for every row read.
"""

from __future__ import annotations

import csv
import hashlib
import io
import logging
import math
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from costmap_learning.circular import wrap_angle
from costmap_learning.config import ColumnNames, LoaderConfig
from costmap_learning.demonstrations.fast_csv import parse_fast
from costmap_learning.demonstrations.records import Demonstrations, GroupKey, LoadReport
from costmap_learning.errors import DataFileError, DataRowError, clip

__all__ = [
    "DEFAULT_DATA",
    "check_row",
    "demonstrations_from_cells",
    "load_demonstrations",
    "parse_demonstrations",
    "read_csv_cells",
    "read_data_file",
]

logger = logging.getLogger(__name__)

DEFAULT_DATA = Path(__file__).resolve().parent.parent / "resources" / "default_demonstrations.csv"
"""The generated demonstrations the package ships and uses when no data file is given."""


def read_data_file(path: str | Path) -> tuple[bytes, str]:
    """Read a file's bytes and their sha256, turning OS errors into :class:`DataFileError`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError as exc:
        raise DataFileError(f"demonstration file {path} does not exist; give the path of a CSV file") from exc
    except IsADirectoryError as exc:
        raise DataFileError(f"demonstration file {path} is a directory; give the path of a CSV file") from exc
    except OSError as exc:
        raise DataFileError(f"cannot read demonstration file {path}: {exc.strerror or exc}") from exc
    return raw, hashlib.sha256(raw).hexdigest()


def load_demonstrations(
    path: str | Path | None = None,
    config: LoaderConfig | None = None,
    *,
    columns: ColumnNames | None = None,
    missing_marker: str | None = None,
    minimum_sample_size: int = 10,
) -> tuple[Demonstrations, LoadReport]:
    """Load a demonstration CSV.

    Parameters
    ----------
    path : path, optional
        The CSV file. ``None`` loads the bundled default data.
    config : LoaderConfig, optional
        Column names and missing-value marker; ``columns`` and ``missing_marker`` override it.
    minimum_sample_size : int
        Only used to list, in the report, the object types that the fit will leave out.

    Returns
    -------
    demonstrations : Demonstrations
    report : LoadReport

    Raises
    ------
    DataFileError
        Missing, empty or non-CSV file, or missing columns.
    DataRowError
        A coordinate or yaw that is not a finite number, or a row with the wrong number of fields.
    """
    path = DEFAULT_DATA if path is None else Path(path)
    raw, _ = read_data_file(path)
    return parse_demonstrations(
        raw,
        str(path),
        config,
        columns=columns,
        missing_marker=missing_marker,
        minimum_sample_size=minimum_sample_size,
    )


def _read_records(text: str, source: str) -> tuple[list[str], list[tuple[int, int, list[str]]]]:
    """The header and every record as (first line, last line, fields); CSV errors name the record's first line.

    A record spans several lines only when a quoted field holds line breaks, so the line where the failing
    record starts is where an unclosed quote was opened, not the end of the file where the parser noticed.
    """
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    records: list[tuple[int, int, list[str]]] = []
    end = 0
    try:
        header = [h.strip() for h in next(reader, [])]
        end = reader.line_num
        for row in reader:
            records.append((end + 1, reader.line_num, row))
            end = reader.line_num
    except csv.Error as exc:
        start = end + 1
        opened = _unclosed_quote_line(text, start)
        if opened is not None:
            raise DataFileError(
                f"demonstration file {source} is not valid CSV at line {opened}: a quoted field opened there is "
                f"never closed (the parser read on to line {reader.line_num}: {exc}). Close or remove that quote."
            ) from exc
        where = f"line {start}" if reader.line_num <= start else f"the record starting at line {start}"
        raise DataFileError(
            f"demonstration file {source} is not valid CSV at {where}: {exc}"
            + (f" (noticed at line {reader.line_num})" if reader.line_num > start else "")
        ) from exc
    return header, records


def _unclosed_quote_line(text: str, start: int) -> int | None:
    """The line (from ``start`` on) where a quoted field opens that no quote closes before the end, if any.

    Follows the CSV quoting rules of :mod:`csv`'s default dialect: a field that starts with ``"`` is quoted
    until a ``"`` that is not doubled.
    """
    opened: int | None = None
    physical_lines = io.StringIO(text, newline="").readlines()  # split as the csv reader splits them
    for line, physical in enumerate(physical_lines[start - 1 :], start):
        if '"' not in physical:
            continue  # no quote opens or closes here
        at_field_start = True
        escaped = False
        for i, ch in enumerate(physical):
            if escaped:
                escaped = False
            elif opened is None:
                if ch == '"' and at_field_start:
                    opened = line
                at_field_start = ch == ","
            elif ch == '"':
                if physical.startswith('""', i):
                    escaped = True
                else:
                    opened = None
    return opened


def parse_demonstrations(
    raw: bytes,
    source: str,
    config: LoaderConfig | None = None,
    *,
    columns: ColumnNames | None = None,
    missing_marker: str | None = None,
    minimum_sample_size: int = 10,
) -> tuple[Demonstrations, LoadReport]:
    """Parse the bytes of a demonstration CSV; see :func:`load_demonstrations`. ``source`` names it in errors."""
    config = config or LoaderConfig()
    if columns is not None or missing_marker is not None:
        config = replace(
            config,
            columns=columns or config.columns,
            missing_marker=config.missing_marker if missing_marker is None else missing_marker,
        )
    # Plain files take a column-wise path with the same result; any other file is read row by row.
    fast = parse_fast(raw, source, config, minimum_sample_size)
    if fast is not None:
        demos, report = fast
    else:
        header, rows = read_csv_cells(raw, source, config)
        demos, report = demonstrations_from_cells(
            rows, source, config, episode=config.columns.episode in header, minimum_sample_size=minimum_sample_size
        )
    logger.info("loaded %s: %d of %d rows kept", source, report.rows_kept, report.rows_read)
    return demos, report


def read_csv_cells(
    raw: bytes, source: str, config: LoaderConfig
) -> tuple[list[str], Iterator[tuple[int, dict[str, str]]]]:
    """The header of a demonstration CSV and its non-blank rows as (line, fields by column name), unstripped.

    The file's checks (text, CSV syntax, repeated or missing columns) run at once; each row's (number of
    fields, no record over several lines) as the rows are iterated, so errors come in line order.

    Raises
    ------
    DataFileError
        Empty, binary or non-UTF-8 bytes, invalid CSV, repeated or missing columns.
    DataRowError
        A row with the wrong number of fields, or one that runs over several lines.
    """
    names = config.columns
    if not raw.strip():
        raise DataFileError(f"demonstration file {source} is empty; expected a CSV header and rows")
    if b"\x00" in raw:
        raise DataFileError(f"demonstration file {source} is binary, not CSV text")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFileError(
            f"demonstration file {source} is not UTF-8 text (byte {exc.start}); expected a CSV file"
        ) from exc
    if not text.strip():  # e.g. only a byte-order mark
        raise DataFileError(f"demonstration file {source} is empty; expected a CSV header and rows")

    header, records = _read_records(text, source)

    repeated = sorted(name for name, count in Counter(header).items() if name and count > 1)
    if repeated:
        raise DataFileError(
            f"demonstration file {source}: column(s) {repeated} appear more than once in the header (line 1); "
            "each column needs its own name. Rename or remove the copies."
        )
    missing = [c for c in names.required if c not in header]
    if missing:
        raise DataFileError(
            f"demonstration file {source} lacks column(s) {missing}; found {header}. "
            "Rename them in the file or set the column names in the config's [columns] table."
        )
    index = {name: header.index(name) for name in header}
    ends = {start: end for start, end, _ in records}

    def cells_of_records() -> Iterator[tuple[int, dict[str, str]]]:
        for line, row in ((start, row) for start, _, row in records if row and any(cell.strip() for cell in row)):
            if len(row) != len(header):
                raise DataRowError(
                    f"{source}, line {line}: expected {len(header)} fields as in the header, got {len(row)}"
                    + (
                        f" (the record runs on to line {ends[line]}: is a quote unclosed?)"
                        if ends[line] != line
                        else ""
                    ),
                    line=line,
                    column="",
                )
            if ends[line] != line:
                # A quoted field that holds line breaks: in this export always a quote closed lines too late,
                # which would silently merge the rows in between into one field.
                spanning = next(name for name, i in index.items() if "\n" in row[i] or "\r" in row[i])
                raise DataRowError(
                    f"{source}, line {line}, column {spanning!r}: a quoted field runs on to line {ends[line]}, "
                    "merging those lines into one value; expected one record per line. Close the quote on its "
                    "own line.",
                    line=line,
                    column=spanning,
                )
            yield line, {name: row[i] for name, i in index.items()}

    return header, cells_of_records()


def check_row(
    cells: Mapping[str, str], config: LoaderConfig, *, where: str, line: int
) -> tuple[str | None, dict[str, float], int]:
    """The loader's checks of one row: whether a required value is missing, else its numbers.

    Parameters
    ----------
    cells : mapping of str to str
        The row's fields by column name (as in the header), already stripped of surrounding whitespace.
    config : LoaderConfig
        Column names, missing-value marker and the bound on coordinates.
    where : str
        Names the row in error messages, e.g. ``"d.csv, line 5"``.
    line : int
        The :attr:`DataRowError.line` of an error.

    Returns
    -------
    missing : str or None
        The first required column that holds the missing-value marker or nothing; the row is dropped then,
        and its numbers are not checked.
    values : dict of str to float
        The numeric columns' values, yaws wrapped into (-pi, pi] (empty when ``missing``).
    wrapped : int
        How many yaws were wrapped.

    Raises
    ------
    DataRowError
        A coordinate or yaw that is not a finite number, or beyond ``config.max_abs_coordinate``.
    """
    names = config.columns
    missing_col = next((c for c in names.required if cells[c] in ("", config.missing_marker)), None)
    if missing_col is not None:
        return missing_col, {}, 0
    bound = config.max_abs_coordinate
    yaw_cols = (names.from_yaw, names.to_yaw)
    values: dict[str, float] = {}
    wrapped = 0
    for column in names.numeric:
        cell = cells[column]
        try:
            value = float(cell)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise DataRowError(
                f"{where}, column {column!r}: expected a finite number, got {clip(cell)}",
                line=line,
                column=column,
            )
        if abs(value) > bound:
            unit = "radians" if column in yaw_cols else "metres"
            raise DataRowError(
                f"{where}, column {column!r}: {clip(cell)} is not a physical value; expected "
                f"at most {bound:g} {unit} in absolute value (the [loader] max_abs_coordinate setting)",
                line=line,
                column=column,
            )
        if column in yaw_cols and not -math.pi < value <= math.pi:
            value = wrap_angle(value)
            wrapped += 1
        values[column] = value
    return None, values, wrapped


def demonstrations_from_cells(
    rows: Iterable[tuple[int, Mapping[str, str]]],
    source: str,
    config: LoaderConfig,
    *,
    episode: bool,
    minimum_sample_size: int = 10,
    allow_empty: bool = False,
) -> tuple[Demonstrations, LoadReport]:
    """Demonstrations and load report from rows of fields, as :func:`parse_demonstrations` builds them.

    Parameters
    ----------
    rows : iterable of (line, fields)
        Each row's line number (header = 1) and its fields by column name, unstripped; blank rows left out.
    source : str
        Names the data in messages and in the report.
    config : LoaderConfig
    episode : bool
        Whether the rows have an episode column (``config.columns.episode``).
    minimum_sample_size : int
        Only used to list, in the report, the object types that the fit will leave out.
    allow_empty : bool
        Return empty demonstrations for no rows instead of raising.

    Raises
    ------
    DataFileError
        No rows (unless ``allow_empty``).
    DataRowError
        A bad value (:func:`check_row`).
    """
    names = config.columns
    str_cols = {
        "kitchen": names.kitchen,
        "human": names.human,
        "table": names.table,
        "context": names.context,
        "object_type": names.object_type,
        "from_location": names.from_location,
        "to_location": names.to_location,
    }
    num_cols = names.numeric
    kept_str: dict[str, list[str]] = {k: [] for k in str_cols}
    kept_num: dict[str, list[float]] = {c: [] for c in num_cols}
    kept_lines: list[int] = []
    kept_episode: list[str] = []
    dropped_missing: Counter[str] = Counter()
    dropped_types: Counter[str] = Counter()
    dropped_lines: list[int] = []
    wrapped = 0
    rows_read = 0

    for line, raw_cells in rows:
        rows_read += 1
        cells = {name: value.strip() for name, value in raw_cells.items()}
        missing_col, values, row_wrapped = check_row(cells, config, where=f"{source}, line {line}", line=line)
        if missing_col is not None:
            dropped_missing[missing_col] += 1
            otype = cells[names.object_type]
            dropped_types[otype if otype not in ("", config.missing_marker) else "(missing type)"] += 1
            dropped_lines.append(line)
            continue
        wrapped += row_wrapped
        for key, column in str_cols.items():
            kept_str[key].append(cells[column])
        for column in num_cols:
            kept_num[column].append(values[column])
        kept_lines.append(line)
        if episode:
            kept_episode.append(cells[names.episode])

    if not rows_read and not allow_empty:
        raise DataFileError(f"demonstration file {source} has a header but no rows")

    def strings(key: str) -> np.ndarray:
        return np.array(kept_str[key], dtype=str)

    def numbers(*cols: str) -> np.ndarray:
        return np.array([kept_num[c] for c in cols], dtype=np.float64).T.reshape(len(kept_lines), len(cols))

    demos = Demonstrations(
        kitchen=strings("kitchen"),
        human=strings("human"),
        table=strings("table"),
        context=strings("context"),
        object_type=strings("object_type"),
        from_location=strings("from_location"),
        from_xy=numbers(names.from_x, names.from_y),
        from_yaw=numbers(names.from_yaw)[:, 0],
        to_location=strings("to_location"),
        to_xy=numbers(names.to_x, names.to_y),
        to_yaw=numbers(names.to_yaw)[:, 0],
        line=np.array(kept_lines, dtype=np.int64),
        episode=np.array(kept_episode, dtype=str) if episode else None,
    )
    per_group: Counter[tuple[GroupKey, str]] = Counter(
        ((str(k), str(h), str(t), str(c)), str(o))
        for k, h, t, c, o in zip(demos.kitchen, demos.human, demos.table, demos.context, demos.object_type, strict=True)
    )
    below = tuple(
        (group, otype, count) for (group, otype), count in sorted(per_group.items()) if count < minimum_sample_size
    )
    report = LoadReport(
        source=source,
        rows_read=rows_read,
        rows_kept=demos.n_rows,
        dropped_missing=dict(dropped_missing),
        dropped_lines=tuple(dropped_lines),
        dropped_per_type=dict(sorted(dropped_types.items())),
        yaws_wrapped=wrapped,
        rows_per_type=dict(sorted(Counter(str(t) for t in demos.object_type).items())),
        below_minimum=below,
        minimum_sample_size=minimum_sample_size,
    )
    return demos, report
