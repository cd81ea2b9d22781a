"""Helpers shared by the command-line adapters (``adapters/cli.py`` and ``adapters/plot_cli.py``).

They hold the parser conventions every command follows (help that shows each default, ``-v``/``-q`` before
or after the subcommand, "did you mean" for mistyped commands and options, the exit codes) and turn parsed
arguments into core objects: the configuration, the model (through the cache, with progress and a one-line
load summary on stderr), the query API, the group names and placed objects. No command logic lives here.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import json
import logging
import math
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO, TypedDict

from costmap_learning.config import FIT_METHODS, Config, load_config
from costmap_learning.demonstrations.records import Demonstrations, LoadReport
from costmap_learning.errors import DataFileError, QueryError, clip, did_you_mean
from costmap_learning.model.cache import Progress
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements

if TYPE_CHECKING:
    from costmap_learning.query.table_frame import TableFramePlacements
    from costmap_learning.store import DemonstrationStore
from costmap_learning.query.placements import MAX_ABS_COORDINATE

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CODES_HELP",
    "EXIT_INTERRUPTED",
    "EXIT_NO_FREE_PLACEMENT",
    "EXIT_OK",
    "PROG",
    "CLIParser",
    "HelpFormatter",
    "add_group",
    "add_source",
    "announce_fit",
    "announce_large_input",
    "bounded_float",
    "bounded_int",
    "config_from_args",
    "configure_logging",
    "demonstrations_from_args",
    "fit_progress",
    "group_args",
    "is_model_file",
    "map_placements_from_args",
    "model_and_config_from_args",
    "model_from_args",
    "number_list",
    "open_store_from_args",
    "parse_placed_arg",
    "placements_from_args",
    "print_json",
    "store_url_from_args",
    "warn",
    "warn_ignored",
]

PROG = "costmap-learning"

EXIT_OK = 0
"""An answer was given."""
EXIT_BAD_INPUT = 2
"""Bad input: a usage error, an unknown name or type, a file that cannot be read or is malformed."""
EXIT_NO_FREE_PLACEMENT = 3
"""Every place learned for the requested type is taken: an answer ("nowhere"), not an error."""
EXIT_INTERRUPTED = 130
"""Interrupted with Ctrl-C (128 + SIGINT), as shells report it."""

EXIT_CODES_HELP = """\
exit codes:
  0    an answer was given
  2    bad input: a usage error, an unknown name or object type, a file that cannot be read
       (one message on stderr)
  3    no free placement: every place learned for the requested type is already taken
       (an answer, not an error)
  130  interrupted (Ctrl-C), without a traceback"""

_progress_log = logging.getLogger("costmap_learning.cli.progress")


# -- parser conventions -----------------------------------------------------------------------------------


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Help that keeps the epilog's line breaks and shows every option's default.

    Flags show ``(default: off)``; an option whose default is None must say its default in its own help
    (e.g. "default: the bundled data"), because "None" tells a user nothing.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or "default" in text or action.default is argparse.SUPPRESS:
            return text
        if not (action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE)):
            return text
        if action.nargs == 0 and isinstance(action.default, bool):
            return f"{text} (default: {'on' if action.default else 'off'})"
        if action.default is None:
            return text
        if action.default == [] or action.default == "":
            return f"{text} (default: none)"
        return f"{text} (default: %(default)s)"


def _suggestion(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'X'?"`` for the nearest of ``choices``, or nothing."""
    if len(word) > 256:
        return ""
    # Compared without the dashes, which every option shares: "--bogus" is not near "--verbose".
    names = {c.lstrip("-"): c for c in choices}
    near = difflib.get_close_matches(word.lstrip("-"), list(names), n=1, cutoff=0.7)
    return f"; did you mean {names[near[0]]!r}?" if near else ""


class CLIParser(argparse.ArgumentParser):
    """An argument parser with the conventions of every ``costmap-learning`` command.

    - help shows what each option does and its default (:class:`HelpFormatter`);
    - ``-v/--verbose`` and ``-q/--quiet`` exist on every (sub)command, so they work before or after the
      subcommand; a subcommand's copies default to ``SUPPRESS`` so they never undo the top level's;
    - options are not abbreviated;
    - a mistyped option or argument is reported by the (sub)command it was given to, with that command's
      usage and "did you mean" for the nearest option or command.

    Subparsers made with ``add_subparsers().add_parser`` are of this class too, so commands added by other
    modules (``plot``, ``ros``) follow the same conventions.
    """

    def __init__(self, *args: Any, top_level: bool = False, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        # No prefixes of options: `--dat` gets "did you mean '--data'?", and a new option never changes
        # what an old command line means.
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        default: Any = False if top_level else argparse.SUPPRESS
        self.add_argument(
            "-v", "--verbose", action="store_true", default=default, help="log what is done to stderr (default: off)"
        )
        self.add_argument(
            "-q",
            "--quiet",
            action="store_true",
            default=default,
            help="print only answers, warnings and errors: no progress, no load summary (default: off)",
        )

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        """Parse like argparse, but leftover arguments are an error of this (sub)command, not the caller's."""
        parsed, extras = super().parse_known_args(args, namespace)
        if extras:
            options = [e.split("=", 1)[0] for e in extras if e.startswith("-") and not _is_number(e)]
            hint = _suggestion(options[0], self._option_string_actions) if options else ""
            shown = " ".join(extras)
            self.error(f"unrecognized arguments: {shown if len(shown) <= 80 else clip(shown)}{hint}")
        return parsed, extras

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        # An unknown subcommand or choice names the nearest one.
        if action.choices is not None and value not in action.choices:
            choices = [str(c) for c in action.choices]
            raise argparse.ArgumentError(
                action,
                f"invalid choice: {clip(value)}{_suggestion(str(value), choices)} (choose from {', '.join(choices)})",
            )

    def error(self, message: str) -> NoReturn:
        """Print this command's usage and the message on stderr, and exit with code 2."""
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def bounded_int(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` accepting integers in ``low..high``; the message says the range."""
    expected = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {clip(text)}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def bounded_float(low: float, high: float, *, low_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type`` accepting finite numbers in ``[low, high]`` (``(low, high]`` when ``low_open``)."""
    expected = f"a number in {'(' if low_open else '['}{low:g}, {high:g}]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {clip(text)}") from None
        if not (low < value if low_open else low <= value) or not value <= high:  # NaN fails both
            raise argparse.ArgumentTypeError(f"expected {expected}, got {clip(text)}")
        return value

    parse.__name__ = "number"
    return parse


def number_list(least: int, most: int | None = None) -> Callable[[str], tuple[float, ...]]:
    """An argparse ``type`` accepting ``least`` to ``most`` comma-separated finite numbers, e.g. ``0.5,1.2,0``.

    The range of each number is left to the record that takes them (it names its field); a wrong count or a
    word that is not a number is refused here, naming its position (argparse names the option).
    """
    count = f"{least}" if most == least else f"at least {least}" if most is None else f"{least} to {most}"

    def parse(text: str) -> tuple[float, ...]:
        parts = [part.strip() for part in text.split(",")]
        if not least <= len(parts) <= (most if most is not None else len(parts)):
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers, got {len(parts)} in {clip(text)}"
            )
        values = []
        for i, part in enumerate(parts, 1):
            try:
                value = float(part)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise argparse.ArgumentTypeError(f"number {i} must be a finite number, got {clip(part)}")
            values.append(value)
        return tuple(values)

    parse.__name__ = "numbers"
    return parse


def add_source(p: argparse.ArgumentParser) -> None:
    """Add ``--data``, ``--store``, ``--model``, ``--config`` and ``--no-cache``."""
    p.add_argument(
        "--data", type=Path, metavar="CSV", help="demonstration CSV to fit (default: the bundled generated data)"
    )
    add_store_option(p, "instead of --data")
    p.add_argument(
        "--model",
        type=Path,
        metavar="MODEL",
        help="a model saved by `costmap-learning fit -o`, instead of --data (default: none, use --data)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="TOML",
        help="TOML config file: columns, loader, fit, table, tables, vocabulary (default: the built-in settings)",
    )
    p.add_argument("--no-cache", action="store_true", help="fit anew instead of using the model cache")
    add_method_option(p)


def add_method_option(p: argparse.ArgumentParser) -> None:
    """Add ``--method NAME``: how destination costmaps are fitted (``FitConfig.method``)."""
    p.add_argument(
        "--method",
        choices=FIT_METHODS,
        default=None,
        help="fitting method: 'thesis' is the seed procedure, 'regularised' the quality fixes of issue 10 "
        "(default: the config's [fit] method, else place_settings)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="fit the groups on the Dask cluster of this scheduler, e.g. tcp://10.0.0.5:8786 "
        "(default: the config's [fit] scheduler, else local worker processes)",
    )


def add_store_option(p: argparse.ArgumentParser, what: str = "instead of --data", *, required: bool = False) -> None:
    """Add ``--store URL``: a demonstration store (see :mod:`costmap_learning.store`)."""
    p.add_argument(
        "--store",
        metavar="URL",
        required=required,
        help=f"demonstration store {what}: a SQLite file path, sqlite:///path or postgresql://user@host/db"
        + ("" if required else " (default: the config's [store] url, else none)"),
    )


def add_group(p: argparse.ArgumentParser) -> None:
    """Add ``--kitchen``, ``--human``, ``--table`` and ``--context``."""
    for name in ("kitchen", "human", "table", "context"):
        p.add_argument(
            f"--{name}",
            default="",
            metavar="NAME",
            help=f"the {name} (default: the model's only {name}; required when it has several)",
        )


# -- logging and messages ---------------------------------------------------------------------------------


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        if record.levelno < logging.WARNING:
            return f"{PROG}: {record.getMessage()}"
        return f"{PROG}: {record.levelname.lower()}: {record.getMessage()}"


def configure_logging(args: argparse.Namespace) -> None:
    """Send the package's log to stderr: warnings by default, info with ``-v``, errors only with ``-q``."""
    verbose, quiet = getattr(args, "verbose", False), getattr(args, "quiet", False)
    level = logging.INFO if verbose else logging.ERROR if quiet else logging.WARNING
    logger = logging.getLogger("costmap_learning")
    for handler in list(logger.handlers):  # a second call (tests call main repeatedly) replaces ours
        if getattr(handler, "_costmap_learning_cli", False):
            logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    handler._costmap_learning_cli = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    logger.setLevel(level)
    # Fit progress lines (INFO) are shown by default; -q turns them off at the source.
    _progress_log.setLevel(logging.INFO)


def warn(message: str) -> None:
    """Print one warning line on stderr (shown even with ``-q``)."""
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def warn_ignored(ignored: Iterable[Any], known: Iterable[str] = ()) -> None:
    """One stderr warning per distinct placed object type an answer ignored (``answer.ignored``).

    Parameters
    ----------
    ignored : iterable of IgnoredObject
    known : iterable of str
        The type names the group knows (planner and VR); the nearest one is suggested.
    """
    seen: dict[str, str] = {}
    for item in ignored:
        seen.setdefault(str(item.object_type), str(item.reason))
    candidates = list(known)
    for otype, reason in seen.items():
        warn(f"placed object type {clip(otype)} was ignored: {reason}{did_you_mean(otype, candidates)}")


def _info(args: argparse.Namespace, message: str) -> None:
    """A stderr line for the user unless ``-q``."""
    if not getattr(args, "quiet", False):
        print(f"{PROG}: {message}", file=sys.stderr)


@contextlib.contextmanager
def fit_progress(args: argparse.Namespace) -> Iterator[Progress]:
    """The progress callback of a fit: a bar on a terminal, periodic lines otherwise; nothing with ``-q``."""
    from costmap_learning.adapters.progress import fit_progress as shared

    with shared(sys.stderr, quiet=bool(getattr(args, "quiet", False)), logger=_progress_log) as callback:
        yield callback


# -- arguments to core objects ----------------------------------------------------------------------------


def config_from_args(args: argparse.Namespace) -> Config:
    """The ``--config`` file's settings, with ``--minimum-sample-size`` and ``--method`` applied when given."""
    config = load_config(getattr(args, "config", None))
    minimum = getattr(args, "minimum_sample_size", None)
    if minimum is not None:
        config = replace(config, fit=replace(config.fit, minimum_sample_size=minimum))
    method = getattr(args, "method", None)
    if isinstance(method, str):  # `evaluate --method` is a list of methods to compare, not the fit's
        config = replace(config, fit=replace(config.fit, method=method))
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None:
        config = replace(config, fit=replace(config.fit, scheduler=scheduler))
    return config


def is_model_file(path: Path) -> bool:
    """Whether ``path`` holds a saved model (JSON) rather than a CSV."""
    try:
        with path.open("rb") as f:
            return f.read(64).lstrip().startswith(b"{")
    except OSError as exc:
        raise DataFileError(f"cannot read {path}: {exc.strerror or exc}") from exc


LARGE_INPUT_BYTES = 4_000_000
"""A CSV at least this large is announced on stderr before it is read (its parse takes a second or more)."""


def announce_large_input(args: argparse.Namespace, path: Path | None) -> None:
    """One stderr line before a large CSV is read, so that a long load never starts in silence."""
    try:
        size = path.stat().st_size if path is not None else 0
    except OSError:
        return  # the loader reports it
    if size >= LARGE_INPUT_BYTES:
        _info(args, f"reading {path} ({size / 1e6:.0f} MB) ...")


def announce_fit(args: argparse.Namespace, source: object) -> None:
    """The "fitting SOURCE ..." stderr line (unless ``-q``), printed before the fitting code is imported.

    Importing scikit-learn alone takes about a second, so a fit of small data would otherwise print nothing
    until it is done (issue 12: the first progress line within 1 s).
    """
    _info(args, f"fitting {source} ...")


def load_csv_model(args: argparse.Namespace, path: Path | None, config: Config) -> PlacementModel:
    """The model of a CSV through the cache, with fit progress and the one-line load summary on stderr."""
    from costmap_learning.model.cache import load_or_fit

    announce_large_input(args, path)
    with fit_progress(args) as progress:
        model, info = load_or_fit(path, config, use_cache=not getattr(args, "no_cache", False), progress=progress)
    if info.load_summary:
        _info(args, info.load_summary)
    return model


def model_from_args(args: argparse.Namespace) -> PlacementModel:
    """The model named by ``--model``, ``--data`` or ``--store`` (else the config's store, else the bundled
    data), through the cache."""
    return model_and_config_from_args(args)[0]


def model_and_config_from_args(args: argparse.Namespace) -> tuple[PlacementModel, Config]:
    """:func:`model_from_args`, and the config to query it with.

    That is :func:`config_from_args`, and for a ``--model`` file also the tables the file recorded
    (``[tables.NAME]`` of its fit) that the config does not name: the model was learned in their frames.
    """
    from costmap_learning.model.persistence import read_model

    given = [f"--{name}" for name in ("data", "model", "store") if getattr(args, name, None) is not None]
    if len(given) == 2:
        raise QueryError(f"give either {given[0]} or {given[1]}, not both")
    if len(given) > 2:
        raise QueryError("give one of --data, --model and --store, not all three")
    config = config_from_args(args)
    if getattr(args, "model", None) is not None:
        model, info = read_model(args.model)
        return model, config.with_recorded_tables(info.tables, f"model file {args.model}")
    if getattr(args, "data", None) is None:
        url = store_url_from_args(args, config)
        if url:
            return load_store_model(args, url, config), config
    return load_csv_model(args, getattr(args, "data", None), config), config


def store_url_from_args(args: argparse.Namespace, config: Config | None = None) -> str:
    """``--store``, else the config's ``[store] url`` when no ``--data``/``--model`` is given, else ``""``."""
    url = getattr(args, "store", None)
    if url is not None:
        if not str(url).strip():
            raise QueryError("--store needs a URL: a SQLite file path, sqlite:///path or postgresql://user@host/db")
        return str(url)
    if getattr(args, "data", None) is not None or getattr(args, "model", None) is not None:
        return ""
    return (config or config_from_args(args)).store.url


def open_store_from_args(
    args: argparse.Namespace, config: Config | None = None, *, create: bool = False
) -> DemonstrationStore:
    """The store of ``--store`` (or the config's), opened with the config's loader settings.

    Only the commands that add rows (import, add) pass ``create=True``; for the others a SQLite file that does
    not exist is a StoreError, not a new empty store.
    """
    from costmap_learning.store import open_store

    config = config or config_from_args(args)
    url = store_url_from_args(args, config)
    if not url:
        raise QueryError("no store given: pass --store URL or set [store] url in the --config file")
    return open_store(url, loader=config.loader, create=create)


def load_store_model(args: argparse.Namespace, url: str, config: Config) -> PlacementModel:
    """The model of a store through the cache (keyed by its content version), with progress and load summary."""
    from costmap_learning.model.cache import load_or_fit_store
    from costmap_learning.store import open_store

    with open_store(url, loader=config.loader, create=False) as store, fit_progress(args) as progress:
        model, info = load_or_fit_store(
            store, config, use_cache=not getattr(args, "no_cache", False), progress=progress
        )
    if info.load_summary:
        _info(args, info.load_summary)
    return model


def demonstrations_from_args(
    args: argparse.Namespace, config: Config | None = None
) -> tuple[Demonstrations, LoadReport]:
    """The demonstrations of ``--data`` or ``--store`` (else the config's store, else the bundled data).

    For commands that need the rows rather than a model (``evaluate``).
    """
    from costmap_learning.demonstrations.csv_loader import load_demonstrations

    config = config or config_from_args(args)
    if getattr(args, "data", None) is not None and getattr(args, "store", None) is not None:
        raise QueryError("give either --data or --store, not both")
    url = store_url_from_args(args, config)
    if url:
        with open_store_from_args(args, config) as store:
            snap = store.snapshot(minimum_sample_size=config.fit.minimum_sample_size)
        return snap.demonstrations, snap.report
    return load_demonstrations(
        getattr(args, "data", None), config.loader, minimum_sample_size=config.fit.minimum_sample_size
    )


def placements_from_args(args: argparse.Namespace) -> Placements:
    """The query API over :func:`model_from_args`, with the config's vocabulary file (names and footprints).

    It answers in the model's frame: the frame of each configured table (``[tables.NAME]``, or recorded in
    the ``--model`` file), else the map; :func:`map_placements_from_args` answers in the map.
    """
    return _placements_and_config(args)[0]


def _placements_and_config(args: argparse.Namespace) -> tuple[Placements, Config]:
    from costmap_learning.query import Vocabulary

    model, config = model_and_config_from_args(args)
    vocabulary = Vocabulary.from_file(config.vocabulary) if config.vocabulary else None
    placements = Placements(
        model,
        vocabulary,
        max_abs_coordinate=config.loader.max_abs_coordinate,
        tables=config.table_frames(),
        catalogue=config.catalogue(),
    )
    return placements, config


def map_placements_from_args(args: argparse.Namespace) -> TableFramePlacements:
    """:func:`placements_from_args` answering in the map frame, each table at its configured (or recorded) pose."""
    from costmap_learning.query.table_frame import map_placements

    return map_placements(*_placements_and_config(args))


def parse_placed_arg(text: str, *, max_abs_coordinate: float = MAX_ABS_COORDINATE) -> tuple[str, float, float]:
    """Parse a ``--placed TYPE:x,y`` argument into (type, x, y).

    Raises
    ------
    QueryError
        Naming the argument as typed, when it is not ``TYPE:x,y`` with finite x and y of at most
        ``max_abs_coordinate`` metres in absolute value.
    """
    otype, sep, coords = text.partition(":")
    parts = coords.split(",")
    if not sep or not otype.strip() or len(parts) != 2:
        raise QueryError(f"--placed {clip(text)}: expected TYPE:x,y, e.g. BOWL:-0.75,1.06")
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise QueryError(f"--placed {clip(text)}: x and y must be numbers, e.g. BOWL:-0.75,1.06") from exc
    for axis, value in (("x", x), ("y", y)):
        if not math.isfinite(value):
            raise QueryError(f"--placed {clip(text)}: {axis} must be a finite number of metres, got {value}")
        if abs(value) > max_abs_coordinate:
            raise QueryError(
                f"--placed {clip(text)}: {axis} = {value:g} m is not a physical position; expected metres in the "
                f"data's frame, at most {max_abs_coordinate:g} in absolute value"
            )
    return otype.strip(), x, y


def print_json(data: Any, out: TextIO, *, compact: bool = False) -> None:
    """Write ``data`` as JSON (no NaN) and a newline: indented, or on one line when ``compact``."""
    if compact:
        json.dump(data, out, separators=(",", ":"), allow_nan=False)
    else:
        json.dump(data, out, indent=2, allow_nan=False)
    out.write("\n")


class GroupArgs(TypedDict):
    """The names of a group, as keyword arguments of a query."""

    kitchen: str
    human: str
    table: str
    context: str


def group_args(args: argparse.Namespace) -> GroupArgs:
    """The ``--kitchen/--human/--table/--context`` options as keyword arguments of a query."""
    return {"kitchen": args.kitchen, "human": args.human, "table": args.table, "context": args.context}
