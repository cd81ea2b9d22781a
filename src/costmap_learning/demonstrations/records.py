"""Immutable records of loaded demonstrations and of what the loader did with them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["Demonstrations", "LoadReport", "interned"]

NameArray = npt.NDArray[Any]
"""A column of names: given as ``str`` or object arrays, held as an object array (:func:`interned`)."""

GroupKey = tuple[str, str, str, str]
"""(kitchen, human, table, context): one group of the model hierarchy."""


STRING_COLUMNS: tuple[str, ...] = (
    "kitchen",
    "human",
    "table",
    "context",
    "object_type",
    "from_location",
    "to_location",
    "episode",
)
"""The columns of :class:`Demonstrations` that hold names."""


def interned(values: npt.ArrayLike) -> npt.NDArray[np.object_]:
    """Names as an array of Python strings (dtype object), each distinct name one shared ``str``.

    A fixed-width numpy string array stores every name as wide as the widest, 4 bytes a character: 120 bytes
    a row for an episode name of 30 characters. Here a row costs one 8-byte reference, and the few distinct
    names are stored once. Comparisons, ``np.unique`` and sorting work on it as on the fixed-width array.
    """
    a = np.asarray(values)
    if a.dtype == object:
        return a
    if a.size == 0:
        return a.astype(object)
    names, inverse = np.unique(a, return_inverse=True)
    shared = np.empty(names.shape[0], dtype=object)
    shared[:] = [str(n) for n in names.tolist()]
    return np.asarray(shared[inverse.reshape(a.shape)])


@dataclass(frozen=True)
class Demonstrations:
    """Kept demonstration rows, column by column. All arrays have length ``n_rows`` and are read-only.

    Positions are in the map frame, metres; yaws in radians, wrapped into (-pi, pi].

    Attributes
    ----------
    kitchen, human, table, context, object_type, from_location, to_location : ndarray of str, shape (n,)
        Held as dtype object, each distinct name one shared Python ``str`` (:func:`interned`): fixed-width
        string arrays given here are converted.
    from_xy, to_xy : ndarray of float, shape (n, 2)
        Storage and destination positions.
    from_yaw, to_yaw : ndarray of float, shape (n,)
    line : ndarray of int, shape (n,)
        The row's line number in the source file (header = 1).
    episode : ndarray of str, shape (n,), or None when the file has no episode column.
    """

    kitchen: NameArray
    human: NameArray
    table: NameArray
    context: NameArray
    object_type: NameArray
    from_location: NameArray
    from_xy: npt.NDArray[np.float64]
    from_yaw: npt.NDArray[np.float64]
    to_location: NameArray
    to_xy: npt.NDArray[np.float64]
    to_yaw: npt.NDArray[np.float64]
    line: npt.NDArray[np.int64]
    episode: NameArray | None = None

    def __post_init__(self) -> None:
        for name in STRING_COLUMNS:
            value = getattr(self, name)
            if isinstance(value, np.ndarray) and value.dtype != object:
                object.__setattr__(self, name, interned(value))
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def n_rows(self) -> int:
        """Number of kept rows."""
        return int(self.line.shape[0])

    def group_keys(self) -> list[GroupKey]:
        """The distinct (kitchen, human, table, context) groups, sorted."""
        return sorted(
            {
                (str(k), str(h), str(t), str(c))
                for k, h, t, c in zip(self.kitchen, self.human, self.table, self.context, strict=True)
            }
        )

    def select(self, mask: npt.NDArray[np.bool_]) -> Demonstrations:
        """The rows where ``mask`` is true, as a new record."""
        return Demonstrations(
            **{name: (value[mask] if isinstance(value, np.ndarray) else value) for name, value in vars(self).items()}
        )


@dataclass(frozen=True)
class LoadReport:
    """What the loader read, kept and dropped, and why. Nothing is dropped without a line here.

    Attributes
    ----------
    source : str
        The file that was read.
    rows_read, rows_kept : int
    dropped_missing : Mapping[str, int]
        Per column, the rows dropped because that column held the missing-value marker (a row with
        several missing values counts once, under its first missing column).
    dropped_lines : tuple of int
        Line numbers of the dropped rows.
    dropped_per_type : Mapping[str, int]
        Dropped rows per object type (``(missing type)`` when the type itself was missing).
    yaws_wrapped : int
        Yaw values outside (-pi, pi] that were wrapped into it.
    rows_per_type : Mapping[str, int]
        Kept rows per object type.
    below_minimum : tuple of (group, object type, rows)
        Object types that have fewer than ``minimum_sample_size`` rows in a group and are left out of it.
    minimum_sample_size : int
    """

    source: str
    rows_read: int
    rows_kept: int
    dropped_missing: Mapping[str, int] = field(default_factory=dict)
    dropped_lines: tuple[int, ...] = ()
    dropped_per_type: Mapping[str, int] = field(default_factory=dict)
    yaws_wrapped: int = 0
    rows_per_type: Mapping[str, int] = field(default_factory=dict)
    below_minimum: tuple[tuple[GroupKey, str, int], ...] = ()
    minimum_sample_size: int = 10

    @property
    def rows_dropped(self) -> int:
        """Rows read but not kept."""
        return self.rows_read - self.rows_kept

    def summary(self, *, with_source: bool = True) -> str:
        """One line: rows kept, rows dropped and why. Printed to stderr by every command that loads a CSV.

        Examples
        --------
        >>> LoadReport("d.csv", 10, 7, dropped_missing={"to-x": 2, "context": 1}).summary()
        "d.csv: kept 7 of 10 rows, dropped 3 (missing value in 'context' 1, 'to-x' 2)"
        """
        text = f"kept {self.rows_kept} of {self.rows_read} rows"
        if self.rows_dropped:
            why = ", ".join(f"{column!r} {count}" for column, count in sorted(self.dropped_missing.items()))
            text += f", dropped {self.rows_dropped} (missing value in {why})"
        else:
            text += ", dropped none"
        if self.yaws_wrapped:
            text += f"; wrapped {self.yaws_wrapped} yaw(s) into (-pi, pi]"
        return f"{self.source}: {text}" if with_source else text

    def lines(self) -> list[str]:
        """The report as human-readable lines, for the CLI."""
        out = [f"read {self.rows_read} rows from {self.source}: kept {self.rows_kept}, dropped {self.rows_dropped}"]
        for column, count in sorted(self.dropped_missing.items()):
            out.append(f"  dropped {count} row(s) with a missing value in {column!r}")
        if self.dropped_per_type:
            out.append(
                "  dropped rows per object type: "
                + ", ".join(f"{t} {n}" for t, n in sorted(self.dropped_per_type.items()))
            )
        if self.dropped_lines:
            shown = ", ".join(str(n) for n in self.dropped_lines[:20])
            more = " ..." if len(self.dropped_lines) > 20 else ""
            out.append(f"  dropped lines: {shown}{more}")
        if self.yaws_wrapped:
            out.append(f"  wrapped {self.yaws_wrapped} yaw value(s) into (-pi, pi]")
        out.append("  rows per object type: " + ", ".join(f"{t} {n}" for t, n in sorted(self.rows_per_type.items())))
        for group, object_type, count in self.below_minimum:
            out.append(
                f"  left out {object_type} in {'/'.join(group)}: {count} row(s) < minimum_sample_size "
                f"{self.minimum_sample_size}"
            )
        return out
