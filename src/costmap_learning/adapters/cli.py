"""The ``costmap-learning`` command line: a thin adapter over the core.

Every command function takes parsed arguments and returns an exit code. Domain errors become exit code 2 and
a one-line message in one place, :func:`main`; nothing a user can type produces a traceback.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from costmap_learning._version import __version__
from costmap_learning.adapters.cli_common import (
    add_group,
    add_source,
    config_from_args,
    group_args,
    is_model_file,
    parse_placed_arg,
    placements_from_args,
    print_json,
)
from costmap_learning.errors import CostmapLearningError, ModelFileError, QueryError

__all__ = ["build_parser", "main"]

EXIT_USAGE = 2


# -- commands ---------------------------------------------------------------------------------------------


def cmd_fit(args: argparse.Namespace, out: TextIO) -> int:
    """Fit a CSV, print the load and fit report, and save the model."""
    from tqdm import tqdm

    from costmap_learning.adapters.text import fit_report_lines
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model.cache import fit_from_file
    from costmap_learning.model.persistence import save_model

    config = config_from_args(args)
    path = args.csv or DEFAULT_DATA
    bar: Any = None

    def progress(key: tuple[str, str, str, str], done: int, total: int) -> None:
        nonlocal bar
        if total > 1 and not args.quiet:
            if bar is None:
                bar = tqdm(total=total, desc="fitting groups", unit="group", file=sys.stderr)
            bar.update(1)

    try:
        model, report = fit_from_file(path, config, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    for line in report.lines():
        print(line, file=out)
    for line in fit_report_lines(model):
        print(line, file=out)
    if args.output is not None:
        try:
            save_model(model, args.output)
        except OSError as exc:
            raise ModelFileError(f"cannot write model file {args.output}: {exc.strerror or exc}") from exc
        print(f"saved model to {args.output}", file=out)
    return 0


def cmd_inspect(args: argparse.Namespace, out: TextIO) -> int:
    """Print one table per group of a model file or a CSV."""
    from costmap_learning.adapters.text import inspect_lines
    from costmap_learning.model.cache import load_or_fit
    from costmap_learning.model.persistence import load_model

    if args.source is not None and is_model_file(args.source):
        model = load_model(args.source)
    else:
        model, _ = load_or_fit(args.source, config_from_args(args), use_cache=not args.no_cache)
    for line in inspect_lines(model):
        print(line, file=out)
    return 0


def cmd_query_location(args: argparse.Namespace, out: TextIO) -> int:
    """Print the symbolic storage or destination location as JSON."""
    placements = placements_from_args(args)
    location = placements.symbolic_location(args.object_type, storage=args.storage, **group_args(args))
    print_json({"object_type": args.object_type, "storage": args.storage, "location": location}, out)
    return 0


def cmd_query_costmap(args: argparse.Namespace, out: TextIO) -> int:
    """Print a costmap answer as JSON, with a raster and samples on request."""
    placements = placements_from_args(args)
    placed = [parse_placed_arg(p) for p in args.placed]
    location = args.location
    if args.storage and location is None:
        location = placements.symbolic_location(args.object_type, storage=True, **group_args(args))
    answer = placements.costmap(
        args.object_type,
        location=location,
        placed=placed,
        equal_weights=args.equal_weights,
        **group_args(args),
    )
    data = answer.to_dict()
    if args.raster:
        data["raster"] = answer.raster(args.resolution).to_dict()
    if args.samples:
        data["samples"] = [
            {"x": x, "y": y, "yaw": yaw} for x, y, yaw in answer.sample(args.samples, args.seed).tolist()
        ]
    print_json(data, out)
    return 0


def cmd_demo(args: argparse.Namespace, out: TextIO) -> int:
    """Set a breakfast table one object at a time and print every step."""
    from costmap_learning.query.table_setting import set_table

    placements = placements_from_args(args)
    for key in placements.matching_groups(**group_args(args)):
        setting = set_table(placements, kitchen=key[0], human=key[1], table=key[2], context=key[3], seed=args.seed)
        _print_setting(setting, out)
    return 0


def _print_setting(setting: Any, out: TextIO) -> None:
    print(f"setting the table for {' / '.join(setting.group)}", file=out)
    for n, s in enumerate(setting.steps, 1):
        print(
            f"{n:3d}. {s.object_type:<32} step {s.step.value:<10} candidates {list(s.candidates)!s:<14} "
            f"component {s.component}  pose x={s.x:+.3f} y={s.y:+.3f} yaw={s.yaw:+.3f}",
            file=out,
        )
    for otype, why in setting.stopped:
        if why.startswith("no free placement"):
            print(f"     stopped {otype}: {why}", file=out)
    print("finished table:", file=out)
    for s in sorted(setting.steps, key=lambda s: (s.object_type, s.y, s.x)):
        print(f"  {s.object_type:<32} x={s.x:+.3f} y={s.y:+.3f} yaw={math.degrees(s.yaw):+7.1f} deg", file=out)
    print(file=out)


def cmd_generate(args: argparse.Namespace, out: TextIO) -> int:
    """Write generated demonstrations to a CSV."""
    from dataclasses import replace

    from costmap_learning.demonstrations.generator import (
        GeneratorConfig,
        generate_demonstrations,
        large_generator_config,
    )

    config = large_generator_config(args.groups, seed=args.seed) if args.groups else GeneratorConfig()
    config = replace(config, seed=args.seed)
    generated = generate_demonstrations(config)
    generated.write_csv(args.output)
    print(f"wrote {len(generated.rows)} rows in {len(generated.seats)} groups to {args.output}", file=out)
    return 0


def cmd_ros(args: argparse.Namespace, out: TextIO) -> int:
    """Start the ROS node (needs Debian's ROS 1 packages)."""
    try:
        from costmap_learning.adapters.ros.node import main as ros_main
    except ImportError as exc:
        raise QueryError(
            f"the ROS node needs rospy and genpy ({exc}); install Debian's python3-rospy and python3-genpy"
        ) from exc
    return int(ros_main(args.ros_args) or 0)


# -- parser -----------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command."""
    parser = argparse.ArgumentParser(
        prog="costmap-learning",
        description="Learn where a person puts things from VR demonstrations, and answer placement queries.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("fit", help="fit a CSV and print the load and fit report")
    p.add_argument("csv", nargs="?", type=Path, help="demonstration CSV (default: the bundled data)")
    p.add_argument("--config", type=Path)
    p.add_argument("--minimum-sample-size", type=int, default=None)
    p.add_argument("-o", "--output", type=Path, help="save the fitted model here (JSON)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("inspect", help="print what was learned, one table per group")
    p.add_argument("source", nargs="?", type=Path, help="model file or CSV (default: the bundled data)")
    p.add_argument("--config", type=Path)
    p.add_argument("--no-cache", action="store_true")
    p.set_defaults(func=cmd_inspect)

    query = sub.add_parser("query", help="answer a placement query, as JSON")
    qsub = query.add_subparsers(dest="query", required=True)
    p = qsub.add_parser("location", help="symbolic storage or destination location")
    p.add_argument("object_type")
    p.add_argument("--storage", action="store_true", help="the storage location instead of the destination")
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_query_location)

    p = qsub.add_parser("costmap", help="a costmap given the objects already placed")
    p.add_argument("object_type")
    p.add_argument("--placed", action="append", default=[], metavar="TYPE:x,y", help="an object already placed")
    p.add_argument("--location", default=None, help="the storage location name gives the storage costmap")
    p.add_argument("--storage", action="store_true", help="the storage costmap (same as --location STORAGE)")
    p.add_argument("--raster", action="store_true", help="add the raster of SPEC 4.3")
    p.add_argument("--resolution", type=float, default=0.01, help="raster cell size, metres")
    p.add_argument("--samples", type=int, default=0, metavar="N", help="add N sampled poses")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--equal-weights", action="store_true")
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_query_costmap)

    p = sub.add_parser(
        "demo",
        help="set a breakfast table one object at a time (every matching group when names are omitted)",
    )
    p.add_argument("--seed", type=int, default=0)
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("generate", help="write generated demonstrations to a CSV")
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--groups", type=int, default=0, help="about this many (kitchen, human, context) groups")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("ros", help="start the ROS 1 node (arguments go to rospy, e.g. _data:=file.csv)")
    p.add_argument("ros_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_ros)

    from costmap_learning.adapters.plot_cli import add_plot_parser

    add_plot_parser(sub, add_source, add_group)
    return parser


def main(argv: Sequence[str] | None = None, out: TextIO | None = None) -> int:
    """Run the CLI; returns the exit code (2 for bad input, with a message on stderr)."""
    out = out or sys.stdout
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        return int(args.func(args, out))
    except CostmapLearningError as exc:
        print(f"costmap-learning: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader (e.g. `head`) went away; not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
