"""The store's tables (SQLAlchemy Core): one row per demonstration, and one row of metadata.

``demonstration_rows`` keeps every CSV field as the string the file held (surrounding whitespace removed, as
the loader removes it), so an export writes the values back exactly. ``position`` is the row's place in the
store's order (1, 2, ...; an export writes row ``position`` on line ``position + 1``), ``(source, line)`` is
unique, so importing a file twice adds nothing. ``store_meta`` holds the schema version, the revision counter,
the row count and the content version; writers lock its one row, so two writers never interleave.
"""

from __future__ import annotations

from sqlalchemy import BigInteger, CheckConstraint, Column, Index, Integer, MetaData, Table, Text, UniqueConstraint

__all__ = ["FIELDS", "SCHEMA_VERSION", "meta_table", "metadata", "rows_table"]

SCHEMA_VERSION = 1
"""Version of the tables' layout; a store of another version is refused."""

FIELDS: tuple[tuple[str, str], ...] = (
    ("kitchen", "kitchen"),
    ("human", "human"),
    ("context", "context"),
    ("object_type", "object_type"),
    ("from_location", "from_location"),
    ("from_x", "from_x"),
    ("from_y", "from_y"),
    ("from_yaw", "from_yaw"),
    ("to_location", "to_location"),
    ("to_x", "to_x"),
    ("to_y", "to_y"),
    ("to_yaw", "to_yaw"),
    ("arm", "arm"),
    ("table", "table_name"),
)
"""(:class:`~costmap_learning.config.ColumnNames` attribute, database column) of every KnowRob CSV field, in
the order of the KnowRob export's header (SPEC 2.1), which an export writes."""

metadata = MetaData()

rows_table = Table(
    "demonstration_rows",
    metadata,
    Column("position", BigInteger, primary_key=True, autoincrement=False),
    Column("source", Text, nullable=False),
    Column("line", Integer, nullable=False),
    Column("revision", BigInteger, nullable=False),
    Column("episode", Text, nullable=True),
    *(Column(column, Text, nullable=attribute == "arm") for attribute, column in FIELDS),
    Column("extra", Text, nullable=True),  # JSON object of the other columns of the row's file, or NULL
    UniqueConstraint("source", "line", name="uq_demonstration_rows_source_line"),
    Index("ix_demonstration_rows_revision", "revision"),
    Index("ix_demonstration_rows_group", "kitchen", "human", "table_name", "context"),
)

meta_table = Table(
    "store_meta",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=False),
    Column("schema_version", Integer, nullable=False),
    Column("revision", BigInteger, nullable=False),
    Column("row_count", BigInteger, nullable=False),
    Column("content_version", Text, nullable=False),
    CheckConstraint("id = 1", name="ck_store_meta_one_row"),
)
