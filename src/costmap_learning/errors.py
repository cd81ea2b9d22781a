"""The package's own exception types.

Every error a user can cause derives from :class:`CostmapLearningError`, so a caller (the CLI, the ROS node,
an HTTP app) can turn all of them into one kind of answer. Each message says what was expected, what arrived
and what to do.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "CostmapLearningError",
    "DataFileError",
    "DataRowError",
    "ModelFileError",
    "NoFreePlacementError",
    "NotFittedError",
    "QueryError",
    "UnknownNameError",
    "UnknownObjectTypeError",
]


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


class ModelFileError(CostmapLearningError, ValueError):
    """A saved model file is truncated, tampered with, of another schema, or not a model at all."""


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
