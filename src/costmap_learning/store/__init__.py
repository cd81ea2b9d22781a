"""Data in: the demonstration store, a database of demonstration rows beside the CSV loader.

SQLite (the embedded default, WAL mode) or PostgreSQL, selected by URL, through SQLAlchemy Core. Rows come in
from CSV files (``import_csv``, idempotent per file and line) or from callers (``add_rows``); they go out as
:class:`~costmap_learning.demonstrations.Demonstrations`, equal to what loading the exported CSV gives, or
as a KnowRob CSV. The model and the queries never import this package.
"""

from costmap_learning.store.database import (
    AddResult,
    DemonstrationStore,
    ImportResult,
    StoreSnapshot,
    open_store,
    sqlalchemy_url,
)

__all__ = ["AddResult", "DemonstrationStore", "ImportResult", "StoreSnapshot", "open_store", "sqlalchemy_url"]
