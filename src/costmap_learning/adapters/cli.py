"""The ``costmap-learning`` command line: a thin adapter over the core.

Every command function takes parsed arguments and an output stream and returns an exit code. Errors become
exit codes in one place, :func:`main`: domain errors 2 with a one-line message, "no free placement" 3 (an
answer, not an error), Ctrl-C 130; nothing a user can type produces a traceback. The parser conventions
(defaults in help, ``-v``/``-q`` anywhere, "did you mean") live in :mod:`costmap_learning.adapters.cli_common`.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from costmap_learning._version import __version__
from costmap_learning.adapters.cli_common import (
    EXIT_BAD_INPUT,
    EXIT_CODES_HELP,
    EXIT_INTERRUPTED,
    EXIT_NO_FREE_PLACEMENT,
    EXIT_OK,
    PROG,
    CLIParser,
    add_group,
    add_method_option,
    add_source,
    add_store_option,
    announce_fit,
    announce_large_input,
    bounded_float,
    bounded_int,
    config_from_args,
    configure_logging,
    fit_progress,
    group_args,
    is_model_file,
    load_csv_model,
    load_store_model,
    map_placements_from_args,
    number_list,
    open_store_from_args,
    parse_placed_arg,
    print_json,
    store_url_from_args,
    warn_ignored,
)
from costmap_learning.errors import (
    ConfigError,
    CostmapLearningError,
    ModelFileError,
    NoFreePlacementError,
    QueryError,
    did_you_mean,
)

if TYPE_CHECKING:
    from costmap_learning.config import Config
    from costmap_learning.model.records import PlacementModel
    from costmap_learning.query.table_setting import TableSetting

__all__ = ["build_parser", "main"]

MAX_GROUPS = 100_000
"""Most groups ``generate --groups`` writes (the bundled data has about 250 rows per group)."""

MAX_SEED = 2**63 - 1
MAX_SAMPLES = 1_000_000
MAX_SEAT = 1_000
"""Largest ``--seat`` accepted by the parser; a seat the group does not have is refused by the query."""


# -- commands ---------------------------------------------------------------------------------------------


def cmd_fit(args: argparse.Namespace, out: TextIO) -> int:
    """Fit a CSV, print the load and fit report, store the model in the cache, and save it on request."""
    from costmap_learning.adapters.text import fit_report_lines
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model.cache import fit_and_cache, fit_and_cache_store, fit_from_file
    from costmap_learning.model.persistence import fitted_tables, save_model

    config = config_from_args(args)
    if args.csv is not None and args.store is not None:
        raise QueryError("give either a CSV or --store, not both")
    path = args.csv or DEFAULT_DATA
    announce_large_input(args, path)
    # The first line comes at once, before the fitting code (and scikit-learn) is imported: issue 12.
    store_url = store_url_from_args(args, config) if args.csv is None else ""
    if store_url:
        with open_store_from_args(args, config) as store:  # a store that cannot be opened is the only line
            announce_fit(args, store_url)
            with fit_progress(args) as progress:
                model, report = fit_and_cache_store(store, config, progress=progress, use_cache=not args.no_cache)
    else:
        announce_fit(args, path)
        with fit_progress(args) as progress:
            if args.no_cache:
                model, report = fit_from_file(path, config, progress=progress)
            else:
                model, report = fit_and_cache(path, config, progress=progress)
    for line in report.lines():
        print(line, file=out)
    for line in fit_report_lines(model):
        print(line, file=out)
    for line in _frame_lines(config, model):
        print(line, file=out)
    if args.output is not None:
        try:
            # The file records the tables whose frames the rows were learned in: it answers without this config.
            save_model(model, args.output, tables=fitted_tables(model, config.tables))
        except OSError as exc:
            raise ModelFileError(f"cannot write model file {args.output}: {exc.strerror or exc}") from exc
        print(f"saved model to {args.output}", file=out)
    return EXIT_OK


def cmd_inspect(args: argparse.Namespace, out: TextIO) -> int:
    """Print one table per group of a model file or a CSV."""
    from costmap_learning.adapters.text import inspect_lines
    from costmap_learning.model.persistence import read_model

    config = config_from_args(args)
    if args.source is not None and args.store is not None:
        raise QueryError("give either a model file or CSV, or --store, not both")
    if args.source is not None and is_model_file(args.source):
        model, info = read_model(args.source)
        config = config.with_recorded_tables(info.tables, f"model file {args.source}")
    elif args.source is None and store_url_from_args(args, config):
        model = load_store_model(args, store_url_from_args(args, config), config)
    else:
        model = load_csv_model(args, args.source, config)
    for line in inspect_lines(model):
        print(line, file=out)
    for line in _frame_lines(config, model):
        print(line, file=out)
    return EXIT_OK


def _frame_lines(config: Config, model: PlacementModel) -> list[str]:
    """One line per configured table: its rows are learned in its frame, which stands there in the map.

    A configured table that no group of the model is at (a typo in ``[tables.NAME]``, or too few rows) says so
    instead, with the tables the model has.
    """
    at = sorted({key[2] for key in model.groups})
    lines = []
    for t in config.tables:
        if t.name not in at:
            lines.append(
                f"table {t.name}: configured, but no group of the model is at it (the model's tables: "
                f"{', '.join(at) or 'none'}){did_you_mean(t.name, at)}; nothing is learned in its frame"
            )
            continue
        lines.append(
            f"table {t.name}: destinations learned in its frame (origin the centre of its {t.length:g} x {t.width:g} "
            f"m top), which stands at x={t.x:+.4f} y={t.y:+.4f} yaw={t.yaw:+.4f} in the map"
        )
    return lines


def _group_dict(key: tuple[str, str, str, str]) -> dict[str, str]:
    return dict(zip(("kitchen", "human", "table", "context"), key, strict=True))


def cmd_query_location(args: argparse.Namespace, out: TextIO) -> int:
    """Print the symbolic storage or destination location as JSON."""
    placements = map_placements_from_args(args)
    key = placements.resolve_group(**group_args(args))
    item = placements.resolve_item(key, args.object_type)
    data = {
        "requested_type": args.object_type,
        "object_type": item.object_type,
        "group": _group_dict(key),
        "storage": args.storage,
        "location": item.storage_location if args.storage else item.destination_location,
    }
    print_json(data, out, compact=args.compact)
    return EXIT_OK


def cmd_query_costmap(args: argparse.Namespace, out: TextIO) -> int:
    """Print a costmap answer as JSON, with a raster and samples on request."""
    bound = config_from_args(args).loader.max_abs_coordinate
    placed = [parse_placed_arg(p, max_abs_coordinate=bound) for p in args.placed]
    placements = map_placements_from_args(args)  # placed objects and the answer in the map frame
    location = args.location
    if args.storage and location is None:
        location = placements.symbolic_location(args.object_type, storage=True, **group_args(args))
    answer = placements.costmap(
        args.object_type,
        location=location,
        placed=placed,
        equal_weights=args.equal_weights,
        seat=args.seat,
        **group_args(args),
    )
    if answer.ignored:
        known = list(placements.model.groups[answer.group].items)
        warn_ignored(answer.ignored, [*placements.vocabulary.planner_types(known), *known])
    data = {"requested_type": args.object_type, **answer.to_dict()}
    if args.raster:
        data["raster"] = answer.raster(args.resolution).to_dict()
    if args.samples:
        data["samples"] = [
            {"x": x, "y": y, "yaw": yaw} for x, y, yaw in answer.sample(args.samples, args.seed).tolist()
        ]
    print_json(data, out, compact=args.compact)
    return EXIT_OK


def cmd_demo(args: argparse.Namespace, out: TextIO) -> int:
    """Set a breakfast table one object at a time and print every step."""
    placements = map_placements_from_args(args)  # set in the table's frame, printed in the map's
    for key in placements.matching_groups(**group_args(args)):
        setting = placements.set_table(kitchen=key[0], human=key[1], table=key[2], context=key[3], seed=args.seed)
        _print_setting(setting, out)
    return EXIT_OK


def _print_setting(setting: TableSetting, out: TextIO) -> None:
    print(f"setting the table for {' / '.join(setting.group)}", file=out)
    for n, s in enumerate(setting.steps, 1):
        print(
            f"{n:3d}. {s.object_type:<32} step {s.step.value:<10} candidates {list(s.candidates)!s:<14} "
            f"component {s.component}  pose x={s.x:+.3f} y={s.y:+.3f} yaw={s.yaw:+.3f}",
            file=out,
        )
    print("finished table:", file=out)
    for s in sorted(setting.steps, key=lambda s: (s.object_type, s.y, s.x)):
        print(f"  {s.object_type:<32} x={s.x:+.3f} y={s.y:+.3f} yaw={math.degrees(s.yaw):+7.1f} deg", file=out)
    print("why each object type stopped:", file=out)
    for stop in setting.stopped:
        print(f"  {stop.object_type:<32} {stop.placed:>2} placed: {stop.reason.value}", file=out)
    n = len(setting.steps)
    if setting.complete:
        print(f"The table is complete: {n} object{'s' * (n != 1)} placed.", file=out)
    else:
        print(f"The demo stopped at its limit after {n} object{'s' * (n != 1)}; the table may be incomplete.", file=out)
    print(file=out)


_GENERATOR_OPTIONS = {
    "table_pose": "--table-pose",
    "skip_probability": "--skip-probability",
    "skipped_types": "--skip-type",
    "seat_use": "--seat-use",
}
"""The GeneratorConfig fields that ``generate`` sets from options, and the options' names in its messages."""


def cmd_generate(args: argparse.Namespace, out: TextIO) -> int:
    """Write generated demonstrations to a CSV."""
    from dataclasses import replace

    from costmap_learning.demonstrations.generator import (
        GeneratorConfig,
        generate_demonstrations,
        large_generator_config,
    )

    config = large_generator_config(args.groups, seed=args.seed) if args.groups is not None else GeneratorConfig()
    options: dict[str, Any] = {"seed": args.seed}
    if args.table_pose is not None:
        options["table_pose"] = args.table_pose
    if args.skip_probability is not None:
        options["skip_probability"] = args.skip_probability
    if args.skip_type:
        options["skipped_types"] = tuple(dict.fromkeys(args.skip_type))
    if args.seat_use is not None:
        options["seat_use"] = args.seat_use
    try:
        config = replace(config, **options)  # GeneratorConfig checks the values
    except ConfigError as exc:
        message = str(exc)
        for name, option in _GENERATOR_OPTIONS.items():
            message = message.replace(name, option)
        raise ConfigError(f"generate: {message}") from None
    generated = generate_demonstrations(config)
    generated.write_csv(args.output)
    groups = len(generated.seats)
    print(f"wrote {len(generated.rows)} rows in {groups} group{'' if groups == 1 else 's'} to {args.output}", file=out)
    return EXIT_OK


# -- parser -----------------------------------------------------------------------------------------------

_TYPE_HELP = "object type, planner (SPOON, CUP, BREAKFAST-CEREAL, ...) or VR vocabulary (SpoonSoup, Cup, ...)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command."""
    parser = CLIParser(
        prog=PROG,
        top_level=True,
        description="Learn where a person puts things from VR demonstrations, and answer placement queries.\n"
        "Every command works without a data argument: it then uses the bundled generated demonstrations.",
        epilog=f"{EXIT_CODES_HELP}\n\nRun '{PROG} COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, title="commands")

    p = sub.add_parser(
        "fit",
        help="fit a CSV, print the load and fit report, and store the model in the cache",
        description="Fit a demonstration CSV: print the load report (rows kept, dropped and why) and the fit "
        "report,\nstore the model in the cache (so later commands with --data CSV skip fitting) and, with -o, "
        "save it.",
    )
    p.add_argument("csv", nargs="?", type=Path, metavar="CSV", help="demonstration CSV (default: the bundled data)")
    p.add_argument("--config", type=Path, metavar="TOML", help="TOML config file (default: the built-in settings)")
    p.add_argument(
        "--minimum-sample-size",
        type=bounded_int(2),
        default=None,
        metavar="N",
        help="object types with fewer rows in a group are left out (default: the config's, 10)",
    )
    p.add_argument(
        "-o", "--output", type=Path, metavar="MODEL", help="also save the fitted model here, as JSON (default: none)"
    )
    p.add_argument("--no-cache", action="store_true", help="do not store the fitted model in the model cache")
    add_store_option(p, "to fit instead of CSV")
    add_method_option(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser(
        "inspect",
        help="print what was learned, one table per group",
        description="Print what was learned: one table per (kitchen, human, table, context) with each object "
        "type's\nsamples, components, locations and relations.",
    )
    p.add_argument(
        "source",
        nargs="?",
        type=Path,
        metavar="MODEL_OR_CSV",
        help="model file or CSV (default: the bundled data)",
    )
    p.add_argument("--config", type=Path, metavar="TOML", help="TOML config file (default: the built-in settings)")
    p.add_argument("--no-cache", action="store_true", help="fit anew instead of using the model cache")
    add_store_option(p, "to fit instead of MODEL_OR_CSV")
    add_method_option(p)
    p.set_defaults(func=cmd_inspect)

    query = sub.add_parser(
        "query",
        help="answer a placement query, as JSON",
        description="Answer a placement query and print the answer as JSON (shape: docs/query.schema.json).",
    )
    qsub = query.add_subparsers(dest="query", required=True, title="queries")
    p = qsub.add_parser(
        "location",
        help="symbolic storage or destination location",
        description="Print where an object type is kept (--storage) or where it goes, as JSON.",
    )
    p.add_argument("object_type", metavar="TYPE", help=_TYPE_HELP)
    p.add_argument("--storage", action="store_true", help="the storage location instead of the destination")
    p.add_argument("--compact", action="store_true", help="print the JSON on one line")
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_query_location)

    p = qsub.add_parser(
        "costmap",
        help="a costmap given the objects already placed",
        description="Print the costmap of an object type given the objects already placed, as JSON.\n"
        "Exit code 3 when every place learned for the type is taken (no free placement).",
    )
    p.add_argument("object_type", metavar="TYPE", help=_TYPE_HELP)
    p.add_argument(
        "--placed",
        action="append",
        default=[],
        metavar="TYPE:x,y",
        help="an object already placed, e.g. BOWL:-0.75,1.06; repeat for each",
    )
    p.add_argument(
        "--location",
        default=None,
        metavar="NAME",
        help="a location name; the storage location gives the storage costmap (default: the destination)",
    )
    p.add_argument("--storage", action="store_true", help="the storage costmap (same as --location STORAGE)")
    p.add_argument(
        "--raster",
        action="store_true",
        help="add the density on a grid of --resolution cells (rows along +y, columns along +x)",
    )
    p.add_argument(
        "--resolution",
        type=bounded_float(0.0, 1.0, low_open=True),
        default=0.01,
        metavar="METRES",
        help="raster cell size, metres",
    )
    p.add_argument(
        "--samples", type=bounded_int(0, MAX_SAMPLES), default=0, metavar="N", help="add N sampled poses (x, y, yaw)"
    )
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, metavar="N", help="seed of the samples")
    p.add_argument("--equal-weights", action="store_true", help="give every returned component the same weight")
    p.add_argument(
        "--seat",
        type=bounded_int(0, MAX_SEAT),
        default=None,
        metavar="N",
        help="answer for seat N of the group's learned seats (place_settings models; see inspect) "
        "(default: the seat the placed objects start, or any)",
    )
    p.add_argument("--compact", action="store_true", help="print the JSON on one line")
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_query_costmap)

    p = sub.add_parser(
        "demo",
        help="set a breakfast table one object at a time (every matching group when names are omitted)",
        description="Set a breakfast table one object at a time, as a planner would: dishes, cutlery and cups "
        "until every\nplace learned for them is taken, then shared items once each. Without names, every "
        "matching group.",
    )
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, metavar="N", help="seed of the sampled poses")
    add_source(p)
    add_group(p)
    p.set_defaults(func=cmd_demo)

    from costmap_learning.demonstrations.generator import SETTING_OFFSETS  # numpy and the config only

    setting_types = list(SETTING_OFFSETS)
    p = sub.add_parser(
        "generate",
        help="write generated demonstrations to a CSV",
        description="Write generated demonstrations in the KnowRob CSV format. With the default seed and no "
        "--groups\nit writes exactly the bundled data.",
    )
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CSV", help="the CSV file to write")
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, metavar="N", help="seed of the generator")
    p.add_argument(
        "--groups",
        type=bounded_int(1, MAX_GROUPS),
        default=None,
        metavar="N",
        help="about N (kitchen, human, context) groups (default: the bundled data's 4)",
    )
    p.add_argument(
        "--table-pose",
        type=number_list(3, 3),
        default=None,
        metavar="X,Y,YAW",
        help="the table's pose in the map (metres, radians): destinations are generated in its frame and moved; "
        "a negative x needs the = form, --table-pose=-1,2,0.5 (default: 0,0,0, the table where the config says)",
    )
    p.add_argument(
        "--skip-probability",
        type=bounded_float(0.0, 1.0),
        default=None,
        metavar="P",
        help="chance in [0, 1) that a person leaves one setting item out of a setting (default 0)",
    )
    p.add_argument(
        "--skip-type",
        action="append",
        default=[],
        choices=list(setting_types),
        metavar="TYPE",
        help=f"a setting type nobody uses (never laid); repeat for each; one of {', '.join(setting_types)}",
    )
    p.add_argument(
        "--seat-use",
        type=number_list(1),
        default=None,
        metavar="P1,P2,...",
        help="per seat, the chance in (0, 1] that it is set in an episode (default: every seat in every episode; "
        "seats not listed: always)",
    )
    p.set_defaults(func=cmd_generate)

    from costmap_learning.adapters.ros.arguments import configure_ros_parser

    configure_ros_parser(sub.add_parser("ros", help="start the ROS 1 node (flags as elsewhere, or _data:=file.csv)"))

    from costmap_learning.adapters.plot_cli import add_plot_parser

    add_plot_parser(sub, add_source, add_group)

    from costmap_learning.adapters.store_cli import add_store_parsers

    add_store_parsers(sub)

    from costmap_learning.adapters.evaluate_cli import add_evaluate_parser

    add_evaluate_parser(sub)

    from costmap_learning.adapters.serve_cli import add_serve_parser

    add_serve_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None, out: TextIO | None = None) -> int:
    """Run the CLI and return its exit code (see ``EXIT_CODES_HELP``); messages go to stderr."""
    out = out or sys.stdout
    try:
        args = build_parser().parse_args(argv)
        if args.verbose and args.quiet:
            print(f"{PROG}: error: give -v or -q, not both", file=sys.stderr)
            return EXIT_BAD_INPUT
        configure_logging(args)
        return int(args.func(args, out))
    except NoFreePlacementError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)  # "no free placement left for ..."
        return EXIT_NO_FREE_PLACEMENT
    except CostmapLearningError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        if argv is None and threading.current_thread() is threading.main_thread():
            # The process is ending: a second Ctrl-C must not interrupt the clean-up with a traceback.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader (e.g. `head`) went away; not an error of ours
        sys.stderr.close()
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
