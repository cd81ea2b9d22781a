"""The ``costmap-learning plot ...`` commands: parse arguments, draw a figure, save it.

:func:`add_plot_parser` adds the ``plot`` command to the main parser; the command functions follow the
main CLI's contract (parsed arguments in, exit code out, domain errors raised as
:class:`~costmap_learning.errors.CostmapLearningError` for :func:`costmap_learning.adapters.cli.main` to
report). matplotlib is imported only when a plot is drawn.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO, TypedDict

from costmap_learning.errors import QueryError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "add_plot_parser",
    "cmd_plot_costmap",
    "cmd_plot_demo",
    "cmd_plot_orientations",
    "cmd_plot_overlay",
    "cmd_plot_relations",
    "cmd_plot_silhouette",
    "cmd_plot_table",
    "save_figure",
]

AddArguments = Callable[[argparse.ArgumentParser], None]


class _Group(TypedDict):
    kitchen: str
    human: str
    table: str
    context: str


_FORMATS = ("png", "pdf", "svg")
MIN_DPI = 10.0
MAX_DPI = 1000.0

_PLACED_HELP = "an object already placed, e.g. BOWL:-0.75,1.06 (repeatable; default: nothing placed)"
_SCALE_HELP = (
    "colour scale of the heat map: component = each component's density over its own peak, so a low-weight "
    "component shows (weights are labelled); log = the raster's values on a log scale down to 1e-3; global = "
    "the raster's values as a planner gets them (default: component)"
)


# -- helpers ----------------------------------------------------------------------------------------------


def _output_format(path: Path) -> str:
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in _FORMATS:
        raise QueryError(
            f"-o {path}: expected a file name ending in {', '.join('.' + f for f in _FORMATS)}, "
            f"got {path.suffix or 'no suffix'}; e.g. -o spoon.png"
        )
    return suffix


def check_output(path: Path) -> str:
    """Check, before any work is done, that ``path`` can be written; return its image format.

    Raises
    ------
    QueryError
        If the suffix is not .png, .pdf or .svg, the folder does not exist, or the path is a folder.
    """
    if path.is_dir():
        raise QueryError(f"-o {path}: is a folder; give a file name such as {path / 'plot.png'}")
    fmt = _output_format(path)
    parent = path.parent
    if not parent.is_dir():
        raise QueryError(f"-o {path}: folder {parent} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK):
        raise QueryError(f"-o {path}: folder {parent} is not writable; choose another path")
    return fmt


def save_figure(fig: Figure, path: Path, dpi: float = 100.0) -> None:
    """Save ``fig`` at ``path`` in the format its suffix names (png, pdf or svg).

    Raises
    ------
    QueryError
        If the suffix is unsupported or the file cannot be written.
    """
    fmt = check_output(path)
    try:
        fig.savefig(path, format=fmt, dpi=dpi)
    except OSError as exc:
        raise QueryError(f"cannot write plot to {path}: {exc.strerror or exc}; choose a writable path") from exc


def _finish(fig: Figure, args: argparse.Namespace, out: TextIO) -> int:
    save_figure(fig, args.output, args.dpi)
    print(f"wrote {args.output}", file=out)
    return 0


def _common(args: argparse.Namespace) -> tuple[Any, _Group, Any]:
    """Check the output path, then build the query API, the group names and the table rectangle."""
    from costmap_learning.adapters.cli_common import config_from_args, group_args, placements_from_args

    check_output(args.output)
    dpi = getattr(args, "dpi", 100.0)
    if not (math.isfinite(dpi) and MIN_DPI <= dpi <= MAX_DPI):
        raise QueryError(f"--dpi must be a number in [{MIN_DPI}, {MAX_DPI}], got {dpi}")
    names = group_args(args)
    group = _Group(kitchen=names["kitchen"], human=names["human"], table=names["table"], context=names["context"])
    return placements_from_args(args), group, config_from_args(args).table


# -- commands ---------------------------------------------------------------------------------------------


def cmd_plot_costmap(args: argparse.Namespace, out: TextIO) -> int:
    """Draw the costmap answer of one object type given the placed objects."""
    from costmap_learning.adapters.cli_common import parse_placed_arg
    from costmap_learning.plots.costmaps import plot_costmap

    placed = [parse_placed_arg(p) for p in args.placed]
    if args.samples < 0:
        raise QueryError(f"--samples must be a non-negative integer, got {args.samples}")
    placements, group, rect = _common(args)
    fig = plot_costmap(
        placements,
        args.object_type,
        placed=placed,
        storage=args.storage,
        samples=args.samples,
        seed=args.seed,
        equal_weights=args.equal_weights,
        resolution=args.resolution,
        scale=args.scale,
        table_rect=rect,
        **group,
    )
    if placed and not args.storage:
        _warn_ignored(placements, args.object_type, placed, group)
    return _finish(fig, args, out)


def _warn_ignored(placements: Any, object_type: str, placed: list[tuple[str, float, float]], group: Any) -> None:
    """The stderr warning ``query costmap`` gives for placed objects of a type the group does not know."""
    from costmap_learning.adapters.cli_common import warn_ignored

    answer = placements.costmap(object_type, placed=placed, **group)  # memoised: the plot just asked it
    if answer.ignored:
        known = list(placements.model.groups[answer.group].items)
        warn_ignored(answer.ignored, [*placements.vocabulary.planner_types(known), *known])


def cmd_plot_overlay(args: argparse.Namespace, out: TextIO) -> int:
    """Draw two object types' destination costmaps on one table."""
    from costmap_learning.adapters.cli_common import parse_placed_arg
    from costmap_learning.plots.costmaps import plot_overlay

    placed = [parse_placed_arg(p) for p in args.placed]
    placements, group, rect = _common(args)
    fig = plot_overlay(placements, args.type_a, args.type_b, placed=placed, scale=args.scale, table_rect=rect, **group)
    if placed:
        _warn_ignored(placements, args.type_a, placed, group)
    return _finish(fig, args, out)


def cmd_plot_orientations(args: argparse.Namespace, out: TextIO) -> int:
    """Draw the observed yaws and the fitted density of every component."""
    from costmap_learning.plots.learned import plot_orientations

    placements, group, _ = _common(args)
    return _finish(plot_orientations(placements, args.object_type, storage=args.storage, **group), args, out)


def cmd_plot_silhouette(args: argparse.Namespace, out: TextIO) -> int:
    """Draw the silhouette score per k with the chosen k."""
    from costmap_learning.plots.learned import plot_silhouette

    placements, group, _ = _common(args)
    return _finish(plot_silhouette(placements, args.object_type, **group), args, out)


def cmd_plot_relations(args: argparse.Namespace, out: TextIO) -> int:
    """Draw the relations from one type's components to another's."""
    from costmap_learning.plots.learned import plot_relations

    placements, group, rect = _common(args)
    return _finish(plot_relations(placements, args.type_a, args.type_b, table_rect=rect, **group), args, out)


def cmd_plot_table(args: argparse.Namespace, out: TextIO) -> int:
    """Draw every object type's destination components of a group."""
    from costmap_learning.plots.learned import plot_table

    placements, group, rect = _common(args)
    return _finish(plot_table(placements, table_rect=rect, **group), args, out)


def cmd_plot_demo(args: argparse.Namespace, out: TextIO) -> int:
    """Set a table with the demo and draw it."""
    from costmap_learning.plots.demo import plot_demo

    placements, group, rect = _common(args)
    return _finish(plot_demo(placements, seed=args.seed, table_rect=rect, **group), args, out)


# -- parser -----------------------------------------------------------------------------------------------


def add_plot_parser(subparsers: Any, add_source: AddArguments, add_group: AddArguments) -> argparse.ArgumentParser:
    """Add ``plot`` and its subcommands to the main parser's ``subparsers``.

    Parameters
    ----------
    subparsers
        What ``ArgumentParser.add_subparsers`` returned.
    add_source, add_group : callable
        The main CLI's helpers that add ``--data/--model/--config/--no-cache`` and the group names.

    Returns
    -------
    argparse.ArgumentParser
        The ``plot`` parser.
    """
    plot: argparse.ArgumentParser = subparsers.add_parser(
        "plot", help="draw what was learned or a costmap answer as a PNG"
    )
    psub = plot.add_subparsers(dest="plot", required=True)

    def command(
        name: str, func: Callable[[argparse.Namespace, TextIO], int], help_text: str, *types: str
    ) -> argparse.ArgumentParser:
        p: argparse.ArgumentParser = psub.add_parser(name, help=help_text, description=help_text)
        for t in types:
            p.add_argument(t, help="planner or VR object type, e.g. SPOON or SpoonSoup")
        p.add_argument("-o", "--output", type=Path, required=True, help="image file (.png, .pdf or .svg)")
        p.add_argument("--dpi", type=float, default=100.0, help="resolution of a PNG (default 100)")
        add_source(p)
        add_group(p)
        p.set_defaults(func=func)
        return p

    p = command(
        "costmap",
        cmd_plot_costmap,
        "a costmap answer as a heat map, given the objects already placed",
        "object_type",
    )
    p.add_argument("--placed", action="append", default=[], metavar="TYPE:x,y", help=_PLACED_HELP)
    p.add_argument(
        "--storage", action="store_true", help="the storage costmap instead of the destination (default: destination)"
    )
    p.add_argument("--samples", type=int, default=0, metavar="N", help="draw N sampled poses as arrows (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0)")
    p.add_argument("--equal-weights", action="store_true", help="give every component the same weight")
    p.add_argument("--resolution", type=float, default=0.01, help="raster cell size, metres (default 0.01)")
    p.add_argument("--scale", choices=("component", "log", "global"), default="component", help=_SCALE_HELP)

    p = command("overlay", cmd_plot_overlay, "two object types' destination costmaps on one table", "type_a", "type_b")
    p.add_argument("--placed", action="append", default=[], metavar="TYPE:x,y", help=_PLACED_HELP)
    p.add_argument("--scale", choices=("component", "log", "global"), default="component", help=_SCALE_HELP)

    p = command(
        "orientations",
        cmd_plot_orientations,
        "observed yaws and the fitted wrapped-normal density, one panel per component",
        "object_type",
    )
    p.add_argument("--storage", action="store_true", help="the storage costmap's components")

    command("silhouette", cmd_plot_silhouette, "silhouette score per k, with the chosen k", "object_type")
    command(
        "relations",
        cmd_plot_relations,
        "arrows from each component of A to its related component of B",
        "type_a",
        "type_b",
    )
    command("table", cmd_plot_table, "every object type's destination components of a group")
    p = command("demo", cmd_plot_demo, "the table the demo sets, with every placed object and its yaw")
    p.add_argument("--seed", type=int, default=0, help="seed of the demo (default 0)")
    return plot
