"""The demonstration store: demonstration rows in SQLite or PostgreSQL, through SQLAlchemy Core.

A store is opened by URL (:func:`open_store`): a bare file path or ``sqlite:///path`` is a SQLite file (created
on first use, in WAL mode, so readers never wait for a writer), ``postgresql://user:password@host:port/db`` a
PostgreSQL database (driven by psycopg 3). The same code runs on both.

- **Validation is the CSV loader's.** Every row goes through :func:`~costmap_learning.demonstrations.csv_loader.
  check_row` before anything is written; one bad row rejects the whole import or add, naming its line (or
  index) and column. Rows with a missing value are kept, as in the file, and dropped at load as the loader
  drops them.
- **Import is idempotent per (file, line).** A row's source is its file's absolute path; re-importing a file
  adds only lines not seen before. Rows added by :meth:`DemonstrationStore.add_rows` get the caller's source
  label and a unique batch id, so every call adds its rows.
- **Writers never lose rows.** A write locks the metadata row first (SQLite: ``BEGIN IMMEDIATE`` with a busy
  timeout; PostgreSQL: ``SELECT ... FOR UPDATE``), so concurrent writers, in threads or processes, commit one
  after the other. A call returns only after its commit.
- **Revision and content version.** Every commit that adds rows increments the revision and gives its rows
  that revision (:meth:`DemonstrationStore.groups_changed_since`). The content version is a hash chained over
  the exported content of every row in store order, so it changes exactly when the export changes; a model
  fitted from a store is cached under it.
- **Export** writes the KnowRob CSV (header in the KnowRob order, then any other columns the imported files
  had, then ``episode`` when any row has a non-empty one; an empty episode is stored as NULL, like a row
  without one). :meth:`DemonstrationStore.load` hands the same text to the CSV loader, so it equals loading
  that file by construction (and uses the loader's fast path).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import logging
import os
import tempfile
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import URL, Connection, Engine, make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError

from costmap_learning.config import LoaderConfig
from costmap_learning.demonstrations.csv_loader import (
    check_row,
    demonstrations_from_cells,
    parse_demonstrations,
    read_csv_cells,
    read_data_file,
)
from costmap_learning.demonstrations.records import Demonstrations, GroupKey, LoadReport
from costmap_learning.errors import DataFileError, DataRowError, StoreError, clip
from costmap_learning.store.schema import FIELDS, SCHEMA_VERSION, meta_table, metadata, rows_table

__all__ = [
    "EMPTY_CONTENT_VERSION",
    "AddResult",
    "DemonstrationStore",
    "ImportResult",
    "StoreSnapshot",
    "open_store",
    "sqlalchemy_url",
]

logger = logging.getLogger(__name__)

EMPTY_CONTENT_VERSION = hashlib.sha256(b"").hexdigest()
"""The content version of a store without rows."""

BUSY_TIMEOUT_S = 60.0
"""How long a SQLite writer waits for another writer's lock before it fails."""

_INSERT_CHUNK = 2_000
_GROUP_CHUNK = 500
_PG_INIT_LOCK = 0x636F_7374_6D61_70  # pg_advisory_xact_lock key of schema creation ("costmap")
_SQLITE_TABLES = {rows_table.name, meta_table.name}
_CONTENT_COLUMNS = (*(column for _, column in FIELDS), "episode", "extra")
_EXPORTED = (
    rows_table.c.position,
    rows_table.c.episode,
    rows_table.c.extra,
    *(rows_table.c[column] for _, column in FIELDS),
)
_FIRST_FIELD = 3  # in a row of _EXPORTED
_ARM = _FIRST_FIELD + [attribute for attribute, _ in FIELDS].index("arm")


@dataclass(frozen=True)
class ImportResult:
    """What :meth:`DemonstrationStore.import_csv` did.

    Attributes
    ----------
    added : int
        Rows of the file that were new and are now stored.
    skipped : int
        Rows whose (file, line) was already stored.
    revision : int
        The store's revision after the import (unchanged when nothing was added).
    """

    added: int
    skipped: int
    revision: int


@dataclass(frozen=True)
class AddResult:
    """What :meth:`DemonstrationStore.add_rows` did: rows added and the revision that added them."""

    added: int
    revision: int


@dataclass(frozen=True)
class StoreSnapshot:
    """Demonstrations loaded in one read transaction, with the store's state at that moment.

    Attributes
    ----------
    demonstrations : Demonstrations
    report : LoadReport
    content_version : str
        The content version of exactly these rows (the whole store's, also when groups were selected).
    revision : int
    """

    demonstrations: Demonstrations
    report: LoadReport
    content_version: str
    revision: int


def sqlalchemy_url(url: str | os.PathLike[str]) -> URL:
    """The SQLAlchemy URL of a store URL: a bare path is SQLite, ``postgresql://`` uses psycopg 3.

    Raises
    ------
    StoreError
        An empty or unparsable URL, an in-memory SQLite database, or another database or driver.
    """
    text = os.fspath(url).strip() if isinstance(url, (str, os.PathLike)) else ""
    expected = "expected a file path, sqlite:///path or postgresql://user@host:port/database"
    if not text:
        raise StoreError(f"the store URL is empty; {expected}")
    if "://" not in text:
        return URL.create("sqlite", database=str(Path(text).expanduser().resolve()))
    try:
        parsed = make_url(text)
    except ArgumentError as exc:
        raise StoreError(f"store URL {clip(_redacted(text))} cannot be parsed; {expected}") from exc
    scheme = parsed.drivername
    if scheme == "sqlite":
        if not parsed.database or parsed.database == ":memory:":
            raise StoreError(
                f"store URL {clip(text)} names no file; a store must be a file (sqlite:///path/to/store.db) or "
                "a PostgreSQL database"
            )
        return parsed.set(database=str(Path(parsed.database).expanduser().resolve()))
    if scheme in ("postgresql", "postgres", "postgresql+psycopg"):
        if not parsed.database:
            raise StoreError(f"store URL {clip(_redacted(text))} names no database; {expected}")
        return parsed.set(drivername="postgresql+psycopg")
    raise StoreError(
        f"store URL {clip(_redacted(text))} is of an unsupported kind {scheme!r}; {expected} "
        "(SQLite, or PostgreSQL through psycopg 3)"
    )


def _redacted(text: str) -> str:
    try:
        return make_url(text).render_as_string(hide_password=True)
    except ArgumentError:
        return text.split("@")[-1] if "@" in text else text


def open_store(
    url: str | os.PathLike[str], *, loader: LoaderConfig | None = None, create: bool = True
) -> DemonstrationStore:
    """Open (and create, on first use, when ``create``) the demonstration store at ``url``.

    Parameters
    ----------
    url : str or path
        A file path or ``sqlite:///path`` (SQLite, created if missing; its directory must exist), or
        ``postgresql://user:password@host:port/database`` (the database must exist; the tables are created).
    loader : LoaderConfig, optional
        Column names, missing-value marker and coordinate bound used to validate, load and export rows.
    create : bool, default True
        Whether a SQLite file that does not exist is created. Readers (the CLI's export, query, fit, serve ...)
        pass False, so that a mistyped path is an error rather than a new empty store; only the commands that
        add rows (import, add) create one.

    Raises
    ------
    StoreError
        A bad URL, a database that cannot be reached, a file that is not a store, or a store of another
        schema version; with ``create=False``, a SQLite file that does not exist.
    """
    return DemonstrationStore(url, loader=loader, create=create)


class DemonstrationStore:
    """Demonstration rows in a database; see the module docstring. Use :func:`open_store` to make one.

    Safe to use from several threads (every call takes its own connection); a store is also a context
    manager that closes itself.

    Attributes
    ----------
    url : str
        The store's URL for messages, with any password hidden.
    """

    def __init__(
        self, url: str | os.PathLike[str], *, loader: LoaderConfig | None = None, create: bool = True
    ) -> None:
        self._url = sqlalchemy_url(url)
        self._sqlite = self._url.get_backend_name() == "sqlite"
        self._loader = loader or LoaderConfig()
        self._field_columns = [(getattr(self._loader.columns, attribute), column) for attribute, column in FIELDS]
        self.url = str(self._url.database) if self._sqlite else self._url.render_as_string(hide_password=True)
        if self._sqlite:
            parent = Path(str(self._url.database)).parent
            if not parent.is_dir():
                raise StoreError(f"store {self.url}: directory {parent} does not exist; create it first")
            if Path(str(self._url.database)).is_dir():
                raise StoreError(f"store {self.url} is a directory; give the path of a store file")
            if not create and not Path(str(self._url.database)).exists():
                raise StoreError(
                    f"no store at {self.url}; create one with `costmap-learning import CSV --store {self.url}`"
                )
        self._engine = _create_engine(self._url)
        try:
            self._initialise()
        except BaseException:
            self._engine.dispose()
            raise

    # -- life cycle ---------------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the store's connections. Calls after this reconnect."""
        self._engine.dispose()

    def __enter__(self) -> DemonstrationStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"DemonstrationStore({self.url!r})"

    @property
    def loader(self) -> LoaderConfig:
        """The loader settings rows are validated, loaded and exported with."""
        return self._loader

    def _initialise(self) -> None:
        with self._errors("open"), self._transaction(write=True, lock=False) as conn:
            if not self._sqlite:
                conn.execute(sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_INIT_LOCK})
            tables = set(sa.inspect(conn).get_table_names())
            if self._sqlite and tables and not tables & _SQLITE_TABLES:
                raise StoreError(
                    f"{self.url} is a SQLite database of something else (tables {sorted(tables)[:5]}), not a "
                    "demonstration store; give another file"
                )
            if meta_table.name not in tables:
                metadata.create_all(conn)
                conn.execute(
                    meta_table.insert().values(
                        id=1,
                        schema_version=SCHEMA_VERSION,
                        revision=0,
                        row_count=0,
                        content_version=EMPTY_CONTENT_VERSION,
                    )
                )
                logger.info("created demonstration store %s", self.url)
                return
            meta = conn.execute(sa.select(meta_table)).first()
            if meta is None:
                raise StoreError(f"store {self.url} has no metadata row; it is damaged, use another store")
            if meta.schema_version != SCHEMA_VERSION:
                raise StoreError(
                    f"store {self.url} has schema version {meta.schema_version}; this version of costmap_learning "
                    f"reads version {SCHEMA_VERSION}. Export it with a matching version and import the CSV."
                )

    # -- transactions -------------------------------------------------------------------------------------

    @contextlib.contextmanager
    def _transaction(self, *, write: bool, lock: bool = True) -> Iterator[Connection]:
        """A transaction: a write one holds the store's write lock from its start (see the module docstring).

        ``lock=False`` (schema creation, which takes its own lock) skips PostgreSQL's metadata row lock.
        """
        with self._engine.connect() as conn:
            if self._sqlite:
                conn.execution_options(costmap_learning_write=write)
            elif not write:
                conn.execution_options(isolation_level="REPEATABLE READ")  # one snapshot for all reads
            with conn.begin():
                if write and lock and not self._sqlite:
                    conn.execute(sa.select(meta_table.c.id).with_for_update())
                yield conn

    @contextlib.contextmanager
    def _errors(self, action: str) -> Iterator[None]:
        """Turn database errors into :class:`StoreError` naming the store and what was being done."""
        try:
            yield
        except SQLAlchemyError as exc:
            detail = " ".join(str(getattr(exc, "orig", None) or exc).split())
            detail = detail if len(detail) <= 300 else f"{detail[:299]}…"
            hint = ""
            if "is not a database" in detail:
                hint = "; is it a CSV? Import a CSV into a store with `costmap-learning import CSV --store STORE`"
            elif "locked" in detail:
                hint = f"; another writer held it for over {BUSY_TIMEOUT_S:g} s"
            elif not self._sqlite and ("connect" in detail or "Connection refused" in detail):
                hint = "; is the PostgreSQL server running, and are host, port, user and database right?"
            raise StoreError(f"store {self.url}: cannot {action}: {detail}{hint}") from exc

    # -- state --------------------------------------------------------------------------------------------

    def _meta(self, conn: Connection) -> Any:
        return conn.execute(sa.select(meta_table)).one()

    def revision(self) -> int:
        """The revision: 0 for an empty store, +1 with every commit that adds rows."""
        with self._errors("read"), self._transaction(write=False) as conn:
            return int(self._meta(conn).revision)

    def content_version(self) -> str:
        """A hash of the store's content (what an export writes, in order): it changes iff the content does."""
        with self._errors("read"), self._transaction(write=False) as conn:
            return str(self._meta(conn).content_version)

    def content_version_at(self, revision: int) -> str:
        """The content version the store had at ``revision`` (the current one for the current revision or later).

        Recomputed from the rows committed up to ``revision``, so a saved state can check that the store it
        was made from is this one (not a store deleted and imported again to the same or a later revision).
        """
        with self._errors("read"), self._transaction(write=False) as conn:
            meta = self._meta(conn)
            if revision >= int(meta.revision):
                return str(meta.content_version)
            query = (
                sa.select(*(rows_table.c[c] for c in _CONTENT_COLUMNS))
                .where(rows_table.c.revision <= revision)
                .order_by(rows_table.c.position)
            )
            version = EMPTY_CONTENT_VERSION
            for fetched in conn.execute(query):
                version = _chain(version, dict(fetched._mapping))
            return version

    def count(self) -> int:
        """The number of stored rows (rows with a missing value included)."""
        with self._errors("read"), self._transaction(write=False) as conn:
            return int(self._meta(conn).row_count)

    def groups_changed_since(self, revision: int) -> set[GroupKey]:
        """The (kitchen, human, table, context) groups that rows of a later revision than ``revision`` belong to.

        Rows that loading drops (a missing value) change no group and are not counted.
        """
        names = self._loader.columns
        required = [column for attribute, column in FIELDS if getattr(names, attribute) in names.required]
        query = sa.select(*(rows_table.c[c] for c in required)).where(rows_table.c.revision > int(revision))
        changed: set[GroupKey] = set()
        marker = self._loader.missing_marker
        with self._errors("read"), self._transaction(write=False) as conn:
            for row in conn.execute(query).mappings():
                if any(row[c] in ("", marker) for c in required):
                    continue
                changed.add((row["kitchen"], row["human"], row["table_name"], row["context"]))
        return changed

    # -- writing ------------------------------------------------------------------------------------------

    def import_csv(self, path: str | Path) -> ImportResult:
        """Import a KnowRob CSV: every row not yet imported from this file (by line), in one commit.

        Raises
        ------
        DataFileError
            The file cannot be read or is not a demonstration CSV.
        DataRowError
            A bad row, naming its line and column; nothing is imported then.
        StoreError
            A database error.
        """
        path = Path(path)
        raw, _ = read_data_file(path)
        source = str(path.resolve())
        records = self._records_of_csv(raw, str(path))
        if not records:
            raise DataFileError(f"demonstration file {path} has a header but no rows")
        with self._errors("import"), self._transaction(write=True) as conn:
            meta = self._meta(conn)
            stored = {
                row.line: tuple(row[1:])
                for row in conn.execute(
                    sa.select(rows_table.c.line, *(rows_table.c[c] for c in _CONTENT_COLUMNS)).where(
                        rows_table.c.source == source
                    )
                )
            }
            new = [r for r in records if r["line"] not in stored]
            differ = sum(1 for r in records if r["line"] in stored and stored[r["line"]] != _content(r))
            if differ:
                logger.warning(
                    "%s: %d already imported line(s) differ from the stored rows; the stored rows are kept",
                    path,
                    differ,
                )
            revision = self._append(conn, meta, source, new)
        logger.info("imported %s into %s: %d added, %d skipped", path, self.url, len(new), len(records) - len(new))
        return ImportResult(added=len(new), skipped=len(records) - len(new), revision=revision)

    def add_rows(self, rows: Sequence[Mapping[str, str]], *, source: str, episode: str | None = None) -> AddResult:
        """Add demonstration rows, all or none, and return after they are committed.

        Parameters
        ----------
        rows : sequence of mappings
            Each row's fields by CSV column name (the configured names, e.g. ``"to-x"``), values as strings
            as the CSV would hold them (numbers are accepted and written as ``repr`` would). Every required
            column must be there; ``arm``, ``episode`` and other columns are optional.
        source : str
            Who adds them, e.g. ``"ros:/costmap_learning"``; stored with a unique batch id, so every call adds
            its rows (a retry adds them again).
        episode : str, optional
            The episode of every row; a row's own ``episode`` field must then be empty or equal.

        Raises
        ------
        DataRowError
            A bad row, naming its index (from 0) and field; nothing is added then.
        StoreError
            A database error.
        """
        if not isinstance(source, str) or not source.strip():
            raise DataFileError(f"add_rows needs a source naming who adds the rows, got {clip(source)}")
        if isinstance(rows, (str, bytes, Mapping)) or not isinstance(rows, Iterable):
            raise DataFileError(f"rows must be a sequence of mappings of field name to value, got {clip(rows)}")
        if episode is not None and not isinstance(episode, str):
            raise DataFileError(f"episode must be a string, got {clip(episode)}")
        label = source.strip()[:80]
        records = [
            self._record_of_mapping(row, where=f"{label}, row {index}", line=index, episode=episode)
            for index, row in enumerate(rows)
        ]
        return self._add(records, f"{source.strip()}#{uuid.uuid4().hex}")

    def add_csv(self, path: str | Path, *, episode: str | None = None) -> AddResult:
        """Add every row of a CSV as new rows (unlike :meth:`import_csv`, never skipped as already seen).

        Errors name the file's line and column; nothing is added then.
        """
        path = Path(path)
        raw, _ = read_data_file(path)
        records = self._records_of_csv(raw, str(path), episode=episode)
        if not records:
            raise DataFileError(f"demonstration file {path} has a header but no rows")
        return self._add(records, f"add:{path.resolve()}#{uuid.uuid4().hex}")

    def _add(self, records: list[dict[str, Any]], source: str) -> AddResult:
        with self._errors("add rows"), self._transaction(write=True) as conn:
            revision = self._append(conn, self._meta(conn), source, records)
        logger.info("added %d row(s) to %s (revision %d)", len(records), self.url, revision)
        return AddResult(added=len(records), revision=revision)

    def _append(self, conn: Connection, meta: Any, source: str, records: list[dict[str, Any]]) -> int:
        """Insert ``records`` as the next revision, in the transaction holding the write lock; the revision."""
        if not records:
            return int(meta.revision)
        revision = int(meta.revision) + 1
        position = int(meta.row_count)
        version = str(meta.content_version)
        for record in records:
            position += 1
            record["position"] = position
            record["revision"] = revision
            record["source"] = source
            version = _chain(version, record)
        for start in range(0, len(records), _INSERT_CHUNK):
            conn.execute(rows_table.insert(), records[start : start + _INSERT_CHUNK])
        conn.execute(
            meta_table.update()
            .where(meta_table.c.id == 1)
            .values(revision=revision, row_count=position, content_version=version)
        )
        return revision

    def _records_of_csv(self, raw: bytes, source: str, *, episode: str | None = None) -> list[dict[str, Any]]:
        # The loader checks the whole file first (its fast path, where it applies), raising for the first bad
        # row with its line and column; the rows are then taken as they are.
        parse_demonstrations(raw, source, self._loader)
        header, rows = read_csv_cells(raw, source, self._loader)
        names = self._loader.columns
        has_episode = names.episode in header
        records = []
        for line, fields in rows:
            cells = {name: value.strip() for name, value in fields.items()}
            row_episode = cells.pop(names.episode) if has_episode else None
            if episode is not None:
                row_episode = _episode(row_episode, episode, f"{source}, line {line}", line, names.episode)
            records.append(self._record(cells, line, row_episode))
        return records

    def _record_of_mapping(self, row: object, *, where: str, line: int, episode: str | None) -> dict[str, Any]:
        names = self._loader.columns
        if not isinstance(row, Mapping):
            raise DataRowError(
                f"{where}: expected a mapping of CSV field name to value, got {clip(row)}", line=line, column=""
            )
        cells: dict[str, str] = {}
        for key, value in row.items():
            if not isinstance(key, str) or not key.strip() or any(c in key for c in "\r\n\x00"):
                raise DataRowError(
                    f"{where}: field name {clip(key)} is not a CSV column name", line=line, column=str(key)
                )
            cells[key.strip()] = _cell(value, where, key, line)
        missing = [c for c in names.required if c not in cells]
        if missing:
            raise DataRowError(
                f"{where}: missing field(s) {missing}; every row needs the CSV's fields {list(names.required)}",
                line=line,
                column=missing[0],
            )
        if not any(cells.values()):
            raise DataRowError(f"{where}: every field is empty", line=line, column="")
        check_row(cells, self._loader, where=where, line=line)
        row_episode = cells.pop(names.episode, None)
        return self._record(cells, line, _episode(row_episode, episode, where, line, names.episode))

    def _record(self, cells: dict[str, str], line: int, episode: str | None) -> dict[str, Any]:
        """An insertable row from stripped cells by configured column name (episode already taken out).

        An empty episode is stored as NULL, like a row of a file without an episode column, so that the
        content version depends only on the exported content (an export writes both as an empty cell).
        """
        record: dict[str, Any] = {"line": line, "episode": episode or None}
        for name, column in self._field_columns:
            record[column] = cells.pop(name, None)
        record["extra"] = json.dumps(cells, ensure_ascii=False, separators=(",", ":")) if cells else None
        return record

    # -- reading ------------------------------------------------------------------------------------------

    def load(self, groups: Iterable[GroupKey] | None = None) -> Demonstrations:
        """The stored demonstrations (of ``groups`` only, when given), equal to loading the exported CSV.

        Row lines are those of the exported CSV (header = 1); with ``groups``, the rows of those groups with
        the same lines. Rows with a missing value are dropped, as the loader drops them.

        Raises
        ------
        StoreError
            An empty store (when ``groups`` is None) or a database error.
        DataRowError
            A stored value the loader settings refuse (e.g. a stricter ``max_abs_coordinate``).
        """
        return self.snapshot(groups).demonstrations

    def snapshot(self, groups: Iterable[GroupKey] | None = None, *, minimum_sample_size: int = 10) -> StoreSnapshot:
        """:meth:`load`, with the load report, content version and revision read in the same transaction.

        The rows are loaded by the CSV loader itself, from the text an export would write, so they are what
        loading the export gives by construction.
        """
        keys = None if groups is None else sorted({tuple(str(part) for part in key) for key in groups})
        with self._errors("load"), self._transaction(write=False) as conn:
            meta = self._meta(conn)
            if keys is None and not meta.row_count:
                raise StoreError(
                    f"store {self.url} holds no demonstrations yet; import a CSV into it first "
                    "(costmap-learning import CSV --store STORE)"
                )
            has_episode = self._has_episode(conn)
            fetched: list[Any] = []
            if keys is None:
                fetched = list(conn.execute(sa.select(*_EXPORTED).order_by(rows_table.c.position)).all())
            else:
                group_columns = sa.tuple_(
                    rows_table.c.kitchen, rows_table.c.human, rows_table.c.table_name, rows_table.c.context
                )
                for start in range(0, len(keys), _GROUP_CHUNK):
                    chunk = keys[start : start + _GROUP_CHUNK]
                    fetched.extend(conn.execute(sa.select(*_EXPORTED).where(group_columns.in_(chunk))))
                fetched.sort(key=lambda row: row[0])
        source = f"store {self.url}"
        if not fetched:
            demos, report = demonstrations_from_cells(
                [], source, self._loader, episode=has_episode, minimum_sample_size=minimum_sample_size, allow_empty=True
            )
            return StoreSnapshot(demos, report, str(meta.content_version), int(meta.revision))
        text = self._csv_text(fetched, has_episode=has_episode)
        demos, report = parse_demonstrations(
            text.encode("utf-8"), source, self._loader, minimum_sample_size=minimum_sample_size
        )
        if keys is not None:  # lines of the subset's text -> lines of the whole export
            line_of = np.array([0, 0, *(int(row[0]) + 1 for row in fetched)], dtype=np.int64)
            demos = dataclasses.replace(demos, line=line_of[demos.line])
            report = dataclasses.replace(report, dropped_lines=tuple(int(line_of[n]) for n in report.dropped_lines))
        return StoreSnapshot(demos, report, str(meta.content_version), int(meta.revision))

    def _has_episode(self, conn: Connection) -> bool:
        query = sa.select(rows_table.c.position).where(rows_table.c.episode.is_not(None)).limit(1)
        return conn.execute(query).first() is not None

    def export_csv(self, path: str | Path) -> int:
        """Write the store as a KnowRob CSV (atomically: a reader never sees half a file); the rows written.

        The header is the KnowRob one (``arm`` only when some row has one), then any other columns of the
        imported files in order of first appearance, then ``episode`` when some row has one. Importing the
        file into an empty store and exporting again gives the same file.

        Raises
        ------
        DataFileError
            The file cannot be written.
        StoreError
            A database error.
        """
        path = Path(path)
        with self._errors("export"), self._transaction(write=False) as conn:
            fetched = conn.execute(sa.select(*_EXPORTED).order_by(rows_table.c.position)).all()
        text = self._csv_text(fetched, has_episode=any(row[1] is not None for row in fetched))
        _write_atomically(path, text)
        logger.info("exported %d row(s) of %s to %s", len(fetched), self.url, path)
        return len(fetched)

    def _csv_text(self, fetched: Sequence[Any], *, has_episode: bool) -> str:
        """The KnowRob CSV of rows (tuples of :data:`_EXPORTED`), in the given order; see :meth:`export_csv`."""
        names = self._loader.columns
        has_arm = any(row[_ARM] is not None for row in fetched)
        extras: dict[str, None] = {}
        for row in fetched:
            if row[2]:
                extras.update(dict.fromkeys(json.loads(row[2])))
        header = [getattr(names, a) for a, _ in FIELDS if a != "arm" or has_arm]
        header += [*extras, *([names.episode] if has_episode else [])]
        clash = sorted({h for h in header if header.count(h) > 1})
        if clash:
            raise StoreError(
                f"store {self.url}: column(s) {clash} of imported files clash with the configured column names; "
                "export with the [columns] settings the files were imported with"
            )

        def records() -> Iterator[list[str]]:
            for row in fetched:
                values = list(row[_FIRST_FIELD:])  # only arm may be None
                if has_arm:
                    values[_ARM - _FIRST_FIELD] = values[_ARM - _FIRST_FIELD] or ""
                else:
                    del values[_ARM - _FIRST_FIELD]
                if extras:
                    extra = json.loads(row[2]) if row[2] else {}
                    values += [extra.get(name, "") for name in extras]
                if has_episode:
                    values.append(row[1] or "")
                yield values

        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(records())
        return buffer.getvalue()


def _create_engine(url: URL) -> Engine:
    if url.get_backend_name() != "sqlite":
        return sa.create_engine(url, pool_pre_ping=True, connect_args={"connect_timeout": 10})
    engine = sa.create_engine(url, connect_args={"timeout": BUSY_TIMEOUT_S})

    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # SQLAlchemy, not the driver, begins transactions (below)
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            mode = cursor.execute("PRAGMA journal_mode = WAL").fetchone()
            if mode and str(mode[0]).lower() != "wal":
                logger.warning("store %s: journal mode is %s, not WAL", url.database, mode[0])
            cursor.execute("PRAGMA synchronous = FULL")  # a commit survives a crash of the process or the OS
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        # A writer takes the write lock at the start, waiting up to the busy timeout, so two writers never
        # both read the same revision; a reader takes a snapshot and never waits (WAL).
        write = conn.get_execution_options().get("costmap_learning_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")

    return engine


def _cell(value: object, where: str, key: str, line: int) -> str:
    """A field's value as the CSV string: strings stripped; numbers written as Python writes them."""
    if isinstance(value, str):
        text = value
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        text = repr(value)
    else:
        raise DataRowError(
            f"{where}, column {key!r}: expected a string (or a number), got {clip(value)}", line=line, column=key
        )
    if any(c in text for c in "\r\n\x00"):
        raise DataRowError(
            f"{where}, column {key!r}: a value may not hold a line break or NUL character, got {clip(text)}",
            line=line,
            column=key,
        )
    return text.strip()


def _episode(own: str | None, given: str | None, where: str, line: int, column: str) -> str | None:
    """A row's episode: the given one, which a row's own non-empty episode must equal."""
    if given is None:
        return own
    given = given.strip()
    if own and own != given:
        raise DataRowError(
            f"{where}, column {column!r}: the row's episode {clip(own)} differs from the episode {clip(given)} "
            "given for all rows",
            line=line,
            column=column,
        )
    return given


def _content(record: Mapping[str, Any]) -> tuple[Any, ...]:
    return tuple(record[c] for c in _CONTENT_COLUMNS)


def _chain(version: str, record: Mapping[str, Any]) -> str:
    """The content version after appending ``record``: sha256 of the previous one and the row's content."""
    text = json.dumps(_content(record), ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(f"{version}\n{text}".encode()).hexdigest()


def _write_atomically(path: Path, text: str) -> None:
    if path.exists() and not path.is_file() and not path.is_dir():
        # /dev/null or a FIFO: write through it. Replacing it would put a regular file in its place.
        try:
            with path.open("w", encoding="utf-8", newline="") as f:
                f.write(text)
        except OSError as exc:
            raise DataFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
        return
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise DataFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise DataFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
