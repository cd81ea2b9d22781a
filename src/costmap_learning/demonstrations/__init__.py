"""Data in: demonstration CSVs (SPEC 2.1), their loader and a generator of synthetic ones."""

from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, load_demonstrations, parse_demonstrations
from costmap_learning.demonstrations.records import Demonstrations, GroupKey, LoadReport

__all__ = [
    "DEFAULT_DATA",
    "Demonstrations",
    "GroupKey",
    "LoadReport",
    "load_demonstrations",
    "parse_demonstrations",
]
