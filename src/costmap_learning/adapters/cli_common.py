"""Helpers shared by the command-line adapters (``adapters/cli.py`` and ``adapters/plot_cli.py``).

They turn parsed arguments into core objects: the configuration, the model (through the cache), the query
API, the group names and placed objects. No command logic lives here.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

from costmap_learning.config import Config, load_config
from costmap_learning.errors import DataFileError, QueryError
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements

__all__ = [
    "add_group",
    "add_source",
    "config_from_args",
    "group_args",
    "is_model_file",
    "model_from_args",
    "parse_placed_arg",
    "placements_from_args",
    "print_json",
]


def config_from_args(args: argparse.Namespace) -> Config:
    """The ``--config`` file's settings, with ``--minimum-sample-size`` applied when given."""
    config = load_config(getattr(args, "config", None))
    minimum = getattr(args, "minimum_sample_size", None)
    if minimum is not None:
        config = replace(config, fit=replace(config.fit, minimum_sample_size=minimum))
    return config


def is_model_file(path: Path) -> bool:
    """Whether ``path`` holds a saved model (JSON) rather than a CSV."""
    try:
        with path.open("rb") as f:
            return f.read(64).lstrip().startswith(b"{")
    except OSError as exc:
        raise DataFileError(f"cannot read {path}: {exc.strerror or exc}") from exc


def model_from_args(args: argparse.Namespace) -> PlacementModel:
    """The model named by ``--model`` or ``--data`` (bundled data when neither), through the cache."""
    from costmap_learning.model.cache import load_or_fit
    from costmap_learning.model.persistence import load_model

    if getattr(args, "model", None) is not None and getattr(args, "data", None) is not None:
        raise QueryError("give either --data or --model, not both")
    if getattr(args, "model", None) is not None:
        return load_model(args.model)
    model, _ = load_or_fit(getattr(args, "data", None), config_from_args(args), use_cache=not args.no_cache)
    return model


def placements_from_args(args: argparse.Namespace) -> Placements:
    """The query API over :func:`model_from_args`, with the config's vocabulary file when it names one."""
    from costmap_learning.query import Vocabulary

    config = config_from_args(args)
    vocabulary = Vocabulary.from_file(config.vocabulary) if config.vocabulary else None
    return Placements(model_from_args(args), vocabulary)


def parse_placed_arg(text: str) -> tuple[str, float, float]:
    """Parse a ``--placed TYPE:x,y`` argument into (type, x, y)."""
    otype, sep, coords = text.partition(":")
    parts = coords.split(",")
    if not sep or not otype or len(parts) != 2:
        raise QueryError(f"--placed {text!r}: expected TYPE:x,y, e.g. BOWL:-0.75,1.06")
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise QueryError(f"--placed {text!r}: x and y must be numbers, e.g. BOWL:-0.75,1.06") from exc
    return otype, x, y


def print_json(data: Any, out: TextIO) -> None:
    """Write ``data`` as indented JSON (no NaN) and a newline."""
    json.dump(data, out, indent=2, allow_nan=False)
    out.write("\n")


def group_args(args: argparse.Namespace) -> dict[str, str]:
    """The ``--kitchen/--human/--table/--context`` options as keyword arguments of a query."""
    return {"kitchen": args.kitchen, "human": args.human, "table": args.table, "context": args.context}


def add_source(p: argparse.ArgumentParser) -> None:
    """Add ``--data``, ``--model``, ``--config`` and ``--no-cache``."""
    p.add_argument("--data", type=Path, help="demonstration CSV (default: the bundled generated data)")
    p.add_argument("--model", type=Path, help="a model saved by `costmap-learning fit -o`")
    p.add_argument("--config", type=Path, help="TOML config file (columns, loader, fit, table, vocabulary)")
    p.add_argument("--no-cache", action="store_true", help="fit anew instead of using the model cache")


def add_group(p: argparse.ArgumentParser) -> None:
    """Add ``--kitchen``, ``--human``, ``--table`` and ``--context``."""
    for name in ("kitchen", "human", "table", "context"):
        p.add_argument(f"--{name}", default="", help=f"the {name} (may be omitted when there is only one)")
