"""The package's own exception types.

Every error a user can cause derives from :class:`CostmapLearningError`, so a caller (the CLI, the ROS node,
an HTTP app) can turn all of them into one kind of answer. Each message says what was expected, what arrived
and what to do.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "ECHO_LIMIT",
    "ConfigError",
    "CostmapLearningError",
    "DataFileError",
    "DataRowError",
    "EmptyModelError",
    "EvaluationError",
    "ModelFileError",
    "NoFreePlacementError",
    "NotFittedError",
    "QueryError",
    "SchedulerError",
    "StoreError",
    "UnknownNameError",
    "UnknownObjectTypeError",
    "clip",
    "did_you_mean",
]

ECHO_LIMIT = 80
"""At most this many characters of a caller's input are echoed in a message or a log line."""


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """``"; did you mean 'X'?"`` with the candidate nearest to ``name`` (case-insensitively), or ``""``.

    Names longer than 256 characters get no suggestion: matching them would cost more than it helps.

    Examples
    --------
    >>> did_you_mean("SPOOON", ["SPOON", "BOWL"])
    "; did you mean 'SPOON'?"
    """
    folded = {c.casefold(): c for c in candidates}
    near = difflib.get_close_matches(name.casefold(), list(folded), n=1) if len(name) <= 256 else []
    return f"; did you mean {folded[near[0]]!r}?" if near else ""


def clip(value: object, limit: int = ECHO_LIMIT) -> str:
    """``repr(value)`` cut to ``limit`` characters, saying how long it was, for echoing input in messages.

    A planner that sends a 100,000-character name gets an error of readable size, and the log stays small.

    Examples
    --------
    >>> clip("BOWL")
    "'BOWL'"
    >>> clip("x" * 200, limit=20)
    "'xxxxxxxxxxxxxxxxxx… (200 characters)"
    """
    text = repr(value)
    if len(text) <= limit:
        return text
    size = len(value) if isinstance(value, (str, bytes, list, tuple)) else len(text)
    return f"{text[: limit - 1]}… ({size} characters)"


class CostmapLearningError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(CostmapLearningError, ValueError):
    """A configuration file or argument is malformed."""


class DataFileError(CostmapLearningError, ValueError):
    """A demonstration file is missing, empty, not CSV, or lacks required columns."""


class DataRowError(DataFileError):
    """One row of a demonstration file holds a value of the wrong kind.

    Attributes
    ----------
    line : int
        The 1-based line number in the file (the header is line 1).
    column : str
        The column name as it appears in the header.
    """

    def __init__(self, message: str, *, line: int, column: str) -> None:
        super().__init__(message)
        self.line = line
        self.column = column


class StoreError(DataFileError):
    """A demonstration store cannot be opened, read or written: a bad URL, an unreachable database, a store
    of another schema version, or a database error."""


class ModelFileError(CostmapLearningError, ValueError):
    """A saved model file is truncated, tampered with, of another schema, or not a model at all."""


class EmptyModelError(CostmapLearningError, ValueError):
    """A model with no group, or a group with no object type, was built: it could answer no query."""


class EvaluationError(CostmapLearningError, ValueError):
    """An evaluation cannot be run as asked: too few or too many folds for the data, an unknown method."""


class SchedulerError(CostmapLearningError, RuntimeError):
    """A fit's workers failed: a Dask scheduler cannot be reached, a group's fit failed on its cluster, or a
    local worker process died."""


class NotFittedError(CostmapLearningError, AttributeError):
    """An estimator was used before ``fit``."""


class QueryError(CostmapLearningError, ValueError):
    """A query is malformed: NaN coordinates, mismatched arrays, bad placed objects."""


class UnknownNameError(QueryError, LookupError):
    """A kitchen, human, table or context is not in the model, and the level has several members."""


class UnknownObjectTypeError(QueryError, LookupError):
    """The requested object type is in neither vocabulary of the model."""


class NoFreePlacementError(QueryError):
    """Every destination component of the requested type is already occupied."""
