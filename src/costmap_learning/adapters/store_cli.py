"""The store commands ``import``, ``export`` and ``add``: CSV files into and out of a demonstration store.

:func:`add_store_parsers` adds them to the main parser; each command function follows the main CLI's
contract (parsed arguments and an output stream in, exit code out; domain errors raised for
:func:`costmap_learning.adapters.cli.main` to report with exit code 2). The store is ``--store URL`` or the
config's ``[store] url``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, TextIO

from costmap_learning.adapters.cli_common import EXIT_OK, add_store_option, config_from_args, open_store_from_args

__all__ = ["add_store_parsers", "cmd_add", "cmd_export", "cmd_import"]

_STORE_EPILOG = (
    "The store is --store URL, else the --config file's [store] url. A SQLite file is created by import and add;"
    " the other commands refuse a path that does not exist."
)


def cmd_import(args: argparse.Namespace, out: TextIO) -> int:
    """Import CSV files into the store; lines imported before (same file, same line) are skipped."""
    config = config_from_args(args)
    with open_store_from_args(args, config, create=True) as store:
        for path in args.csv:
            result = store.import_csv(path)
            print(
                f"imported {path}: {result.added} row{'s' * (result.added != 1)} added, {result.skipped} already "
                f"in the store; store {store.url} at revision {result.revision}, {store.count()} rows",
                file=out,
            )
    return EXIT_OK


def cmd_export(args: argparse.Namespace, out: TextIO) -> int:
    """Write the store's rows as a KnowRob CSV."""
    config = config_from_args(args)
    with open_store_from_args(args, config) as store:
        n = store.export_csv(args.output)
        print(f"exported {n} row{'s' * (n != 1)} of store {store.url} to {args.output}", file=out)
    return EXIT_OK


def cmd_add(args: argparse.Namespace, out: TextIO) -> int:
    """Add every row of CSV files as new demonstrations (never skipped as already seen), all or none per file."""
    config = config_from_args(args)
    with open_store_from_args(args, config, create=True) as store:
        for path in args.rows:
            result = store.add_csv(path, episode=args.episode)
            print(
                f"added {result.added} row{'s' * (result.added != 1)} of {path} to store {store.url}; "
                f"revision {result.revision}",
                file=out,
            )
    return EXIT_OK


def _common(p: argparse.ArgumentParser, what: str) -> None:
    add_store_option(p, what)
    p.add_argument(
        "--config",
        type=Path,
        metavar="TOML",
        help="TOML config file: columns, loader (missing-value marker, bounds), store (default: the built-in settings)",
    )


def add_store_parsers(sub: Any) -> None:
    """Add ``import``, ``export`` and ``add`` to the subparsers ``sub`` of the main parser."""
    p = sub.add_parser(
        "import",
        help="import demonstration CSVs into a store (idempotent: lines imported before are skipped)",
        description="Import KnowRob demonstration CSVs into a demonstration store. Every row keeps its file and "
        "line,\nso importing a file again adds only lines not imported before. Rows are checked as the loader "
        "checks them;\none bad row imports nothing of its file.",
        epilog=_STORE_EPILOG,
    )
    p.add_argument("csv", nargs="+", type=Path, metavar="CSV", help="demonstration CSV file(s)")
    _common(p, "to import into")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser(
        "export",
        help="write a store's demonstrations as a KnowRob CSV",
        description="Write every row of a demonstration store as a KnowRob CSV (with the episode column when any "
        "row has one).\nImporting that file into an empty store and exporting again gives the same file.",
        epilog=_STORE_EPILOG,
    )
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CSV", help="the CSV file to write")
    _common(p, "to export")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "add",
        help="add the rows of CSVs to a store as new demonstrations",
        description="Add every row of CSV files (the KnowRob columns) to a demonstration store as new rows, all "
        "or none per file.\nUnlike import, adding a file twice adds its rows twice.",
        epilog=_STORE_EPILOG,
    )
    p.add_argument("rows", nargs="+", type=Path, metavar="ROWS.csv", help="CSV file(s) of rows to add")
    p.add_argument(
        "--episode",
        metavar="NAME",
        help="the episode of every added row; a row's own episode must be empty or equal (default: the rows' own)",
    )
    _common(p, "to add to")
    p.set_defaults(func=cmd_add)
