"""A column-wise fast path of the CSV loader, for the plain files an export writes.

The row-by-row loader (:mod:`costmap_learning.demonstrations.csv_loader`) checks every row as a dict of
cells, which costs seconds at a few hundred thousand rows. This path reads the same files column by column
and gives the same :class:`Demonstrations` and :class:`LoadReport`, value for value, dtype for dtype. It
handles only files without surprises: UTF-8 text without quotes or lone carriage returns, a header with
every required column, every row with the header's number of fields, and every kept number finite and
within bounds. On anything else it returns ``None`` and the caller runs the row-by-row loader, whose
checks and error messages (naming the line and column) are then the ones a user sees.
"""

from __future__ import annotations

import codecs
import itertools
import math
from collections import Counter
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from costmap_learning.circular import wrap_angle
from costmap_learning.config import LoaderConfig
from costmap_learning.demonstrations.records import Demonstrations, GroupKey, LoadReport

__all__ = ["parse_fast"]

_CHUNK_BYTES = 1 << 21
"""Bytes of the file decoded and split into lines and fields at a time (about 10,000 lines): bounds the
memory of the per-line and per-cell strings."""

_ASCII_SPACE = " \t\x0b\x0c\x1c\x1d\x1e\x1f"
"""The ASCII characters str.strip() removes, besides line breaks (which cannot be inside a line here)."""


def parse_fast(
    raw: bytes, source: str, config: LoaderConfig, minimum_sample_size: int = 10
) -> tuple[Demonstrations, LoadReport] | None:
    """The demonstrations and load report of a plain CSV file, or ``None`` when the file needs the slow path.

    Parameters
    ----------
    raw : bytes
        The file's bytes.
    source : str
        Names the file in the report.
    config : LoaderConfig
        Column names, missing-value marker, bound on coordinates.
    minimum_sample_size : int
        Only used to list, in the report, the object types that the fit will leave out.

    Returns
    -------
    (Demonstrations, LoadReport) or None
        Exactly what :func:`~costmap_learning.demonstrations.csv_loader.parse_demonstrations` returns for
        the file; ``None`` when the file is empty, binary, not UTF-8, quoted, has lone carriage returns,
        lacks or repeats columns, has a row of the wrong length, keeps no row, or holds a bad number.
    """
    if b"\x00" in raw or b'"' in raw:
        return None
    try:
        return _parse(raw, source, config, minimum_sample_size)
    except _NotPlain:
        return None


class _NotPlain(Exception):
    """A piece of the file that the fast path does not handle: the caller runs the row-by-row loader."""


def _line_blocks(raw: bytes) -> Iterator[list[str]]:
    """The file's lines, one list per :data:`_CHUNK_BYTES` or so (cut after a newline), header included.

    Decoded piece by piece, so the whole text and a string per line of it are never held at once (at
    a few hundred thousand rows, about twice the file's size). ``\\r\\n`` ends a line as ``\\n`` does;
    :class:`_NotPlain` on a piece that is not UTF-8 or holds a lone carriage return. A newline ends a
    line and a UTF-8 character never contains its byte, so every cut is at a character boundary.
    """
    start = len(codecs.BOM_UTF8) if raw.startswith(codecs.BOM_UTF8) else 0
    size = len(raw)
    while start < size:
        end = raw.find(b"\n", min(start + _CHUNK_BYTES, size))
        end = size if end < 0 else end + 1
        try:
            text = raw[start:end].decode("utf-8")
        except UnicodeDecodeError:
            raise _NotPlain from None
        if "\r" in text:
            text = text.replace("\r\n", "\n")
            if "\r" in text:
                raise _NotPlain
        lines = text.split("\n")
        if text.endswith("\n"):
            lines.pop()  # the empty piece after the last newline: the next block's first line, or nothing
        start = end
        yield lines


def _parse(
    raw: bytes, source: str, config: LoaderConfig, minimum_sample_size: int
) -> tuple[Demonstrations, LoadReport] | None:
    """:func:`parse_fast` past its first checks; raises :class:`_NotPlain` where the file needs the slow path."""
    pieces = _line_blocks(raw)
    head = next(pieces, None)
    if not head:
        return None
    names = config.columns
    header = [h.strip() for h in head[0].split(",")]
    if len(set(header)) != len(header) or any(c not in header for c in names.required):
        return None
    index = {name: header.index(name) for name in header}
    # Cells are stripped as the csv loader strips them; a plain ASCII file without spaces needs no strip.
    strip = not raw.isascii() or any(ch.encode() in raw for ch in _ASCII_SPACE)
    episode = names.episode in index
    str_cols = (
        names.kitchen,
        names.human,
        names.table,
        names.context,
        names.object_type,
        names.from_location,
        names.to_location,
        *((names.episode,) if episode else ()),
    )
    wanted = tuple(dict.fromkeys((*names.required, *str_cols)))  # every column read, each once

    marker = config.missing_marker
    required = names.required
    key_cols = (names.kitchen, names.human, names.table, names.context, names.object_type)
    # The group and type columns hold few distinct names: coded through a dict per column, so the report's
    # counts are integer work and the string arrays are built from the distinct names only.
    key_names: dict[str, dict[str, int]] = {c: {} for c in key_cols}
    key_codes: dict[str, list[npt.NDArray[np.intp]]] = {c: [] for c in key_cols}
    # The other name columns (locations, episodes) are coded the same way: each distinct name is kept once.
    other_names: dict[str, dict[str, int]] = {c: {} for c in str_cols if c not in key_cols}
    other_codes: dict[str, list[npt.NDArray[np.intp]]] = {c: [] for c in other_names}
    kept_numbers: dict[str, list[npt.NDArray[np.float64]]] = {c: [] for c in names.numeric}
    kept_lines: list[int] = []
    dropped_lines: list[int] = []
    dropped_missing: Counter[str] = Counter()
    dropped_types: Counter[str] = Counter()
    rows_read = 0
    n_fields = len(header)
    first = 2  # the file's line number of the block's first line (1 is the header)
    for block in itertools.chain([head[1:]], pieces):
        numbers: list[int] = []
        body: list[str] = []
        for offset, line in enumerate(block, first):
            # A row whose cells are all blank is skipped, as the csv loader skips it.
            # (A first character that is neither a comma nor a space starts a non-blank first cell.)
            if (not line or line[0] == "," or line[0].isspace()) and not line.replace(",", "").strip():
                continue
            if line.count(",") != n_fields - 1:
                return None
            numbers.append(offset)
            body.append(line)
        first += len(block)
        if not body:
            continue
        rows_read += len(body)
        flat = ",".join(body).split(",")  # every line has n_fields fields, so column i is flat[i::n_fields]
        del body
        if strip:
            flat = [v.strip() for v in flat]
        cells: dict[str, list[str]] = {c: flat[index[c] :: n_fields] for c in wanted}
        # A row with a missing value is dropped and counted under its first missing required column.
        first_missing: list[int] | None = None
        if "" in flat or marker in flat:
            for j, c in enumerate(required):
                column = cells[c]
                if "" in column or marker in column:
                    first_missing = first_missing or [-1] * len(numbers)
                    for i, v in enumerate(column):
                        if first_missing[i] < 0 and (v == "" or v == marker):
                            first_missing[i] = j
        del flat
        if first_missing is not None:
            keep = [i for i, j in enumerate(first_missing) if j < 0]
            for i, j in enumerate(first_missing):
                if j >= 0:
                    dropped_missing[required[j]] += 1
                    otype = cells[names.object_type][i]
                    dropped_types[otype if otype not in ("", marker) else "(missing type)"] += 1
                    dropped_lines.append(numbers[i])
            cells = {c: [column[i] for i in keep] for c, column in cells.items()}
            numbers = [numbers[i] for i in keep]
        kept_lines.extend(numbers)
        for c in names.numeric:
            try:
                kept_numbers[c].append(np.array(list(map(float, cells[c])), dtype=np.float64))
            except ValueError:
                return None
        for c in key_cols:
            key_codes[c].append(_codes(cells[c], key_names[c]))
        for c in other_names:
            other_codes[c].append(_codes(cells[c], other_names[c]))
    if not kept_lines:
        return None

    values: dict[str, npt.NDArray[np.float64]] = {}
    wrapped = 0
    yaw_cols = (names.from_yaw, names.to_yaw)
    for c in names.numeric:
        number = np.concatenate(kept_numbers.pop(c))
        if not np.isfinite(number).all() or np.any(np.abs(number) > config.max_abs_coordinate):
            return None
        if c in yaw_cols:
            outside = np.flatnonzero(~((-math.pi < number) & (number <= math.pi)))
            if outside.shape[0]:
                number[outside] = [wrap_angle(a) for a in number[outside].tolist()]
                wrapped += int(outside.shape[0])
        values[c] = number

    # Ranks of each key column's names in sorted order, and the rows' ranks: np.array(names)[ranks] is the
    # column, and (kitchen, human, table, context, type) rank tuples sort as the name tuples do.
    sorted_names: dict[str, npt.NDArray[np.str_]] = {}
    ranks: dict[str, npt.NDArray[np.intp]] = {}
    for c in key_cols:
        distinct = np.array(list(key_names[c]), dtype=str)
        order = np.argsort(distinct, kind="stable")
        rank_of_code = np.empty(len(order), dtype=np.intp)
        rank_of_code[order] = np.arange(len(order))
        sorted_names[c] = distinct[order]
        ranks[c] = rank_of_code[np.concatenate(key_codes.pop(c))]

    def strings(c: str) -> npt.NDArray[np.object_]:
        # Each distinct name one shared str (as Demonstrations holds names, records.interned).
        if c in ranks:
            shared = np.empty(len(sorted_names[c]), dtype=object)
            shared[:] = sorted_names[c].tolist()
            return np.asarray(shared[ranks[c]])
        distinct = np.empty(len(other_names[c]), dtype=object)
        distinct[:] = list(other_names.pop(c))
        return np.asarray(distinct[_concatenate(other_codes.pop(c))])

    def pairs(x: str, y: str) -> npt.NDArray[np.float64]:
        return np.stack([values[x], values[y]], axis=1)

    demos = Demonstrations(
        kitchen=strings(names.kitchen),
        human=strings(names.human),
        table=strings(names.table),
        context=strings(names.context),
        object_type=strings(names.object_type),
        from_location=strings(names.from_location),
        from_xy=pairs(names.from_x, names.from_y),
        from_yaw=values[names.from_yaw],
        to_location=strings(names.to_location),
        to_xy=pairs(names.to_x, names.to_y),
        to_yaw=values[names.to_yaw],
        line=np.array(kept_lines, dtype=np.int64),
        episode=strings(names.episode) if episode else None,
    )
    report = LoadReport(
        source=source,
        rows_read=rows_read,
        rows_kept=demos.n_rows,
        dropped_missing=dict(dropped_missing),
        dropped_lines=tuple(dropped_lines),
        dropped_per_type=dict(sorted(dropped_types.items())),
        yaws_wrapped=wrapped,
        rows_per_type=_rows_per_type(sorted_names[names.object_type], ranks[names.object_type]),
        below_minimum=_below_minimum(
            [sorted_names[c] for c in key_cols], [ranks[c] for c in key_cols], minimum_sample_size
        ),
        minimum_sample_size=minimum_sample_size,
    )
    return demos, report


def _codes(column: list[str], seen: dict[str, int]) -> npt.NDArray[np.intp]:
    """Each value's code in ``seen`` (its first-seen order), new values added: C-speed dict work only."""
    for v in dict.fromkeys(column):
        if v not in seen:
            seen[v] = len(seen)
    return np.fromiter(map(seen.__getitem__, column), dtype=np.intp, count=len(column))


def _concatenate(parts: list[npt.NDArray[np.intp]]) -> npt.NDArray[np.intp]:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _rows_per_type(names: npt.NDArray[np.str_], ranks: npt.NDArray[np.intp]) -> dict[str, int]:
    counts = np.bincount(ranks, minlength=len(names))
    return {str(n): int(k) for n, k in zip(names.tolist(), counts.tolist(), strict=True) if k}


def _below_minimum(
    names: list[npt.NDArray[np.str_]], ranks: list[npt.NDArray[np.intp]], minimum: int
) -> tuple[tuple[GroupKey, str, int], ...]:
    """(group, object type, rows) with fewer than ``minimum`` rows, sorted as the row-by-row loader sorts them.

    ``names`` and ``ranks`` are, for kitchen, human, table, context and type, the sorted names and each row's
    index into them.
    """
    code = np.zeros(ranks[0].shape[0], dtype=np.int64)
    for members, r in zip(names, ranks, strict=True):
        code = code * len(members) + r
    codes, counts = np.unique(code, return_counts=True)
    out: list[tuple[GroupKey, str, int]] = []
    for c, n in zip(codes.tolist(), counts.tolist(), strict=True):
        if n >= minimum:
            continue
        parts: list[str] = []
        for members in reversed(names):
            c, i = divmod(c, len(members))
            parts.append(str(members[i]))
        out.append(((parts[4], parts[3], parts[2], parts[1]), parts[0], int(n)))
    return tuple(out)
