"""The ``costmap-learning serve`` command: the HTTP API and the viewer on uvicorn.

It loads or fits the model once at start (the config's method; other methods are fitted on first request and
cached), then serves on ``--host`` (loopback by default) and ``--port``. Ctrl-C while the model is fitted
exits with 130, as every command; Ctrl-C while serving is uvicorn's clean shutdown, exit 0.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, TextIO

from costmap_learning.adapters.cli_common import (
    EXIT_OK,
    PROG,
    add_method_option,
    add_store_option,
    bounded_int,
    config_from_args,
    fit_progress,
    open_store_from_args,
    store_url_from_args,
)
from costmap_learning.errors import ConfigError, QueryError

__all__ = ["TOKEN_ENV", "add_serve_parser", "cmd_serve", "source_from_args"]

TOKEN_ENV = "COSTMAP_LEARNING_TOKEN"
"""Environment variable holding the write token when ``--token`` is not given (keeps it out of ``ps``)."""


def add_serve_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``serve`` subcommand to the CLI's subparsers."""
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="serve the HTTP API and the browser viewer (FastAPI on uvicorn)",
        description="Serve the query API over HTTP (JSON; /docs describes every endpoint) and the viewer at /.\n"
        "Binds to loopback by default. The model is loaded or fitted once at start.",
    )
    p.add_argument("--data", type=Path, metavar="CSV", help="demonstration CSV to fit (default: the bundled data)")
    p.add_argument("--model", type=Path, metavar="MODEL", help="a saved model instead of --data (default: none)")
    add_store_option(p, "instead of --data; enables POST /api/demonstrations")
    p.add_argument("--config", type=Path, metavar="TOML", help="TOML config file (default: the built-in settings)")
    add_method_option(p)
    p.add_argument("--host", default="127.0.0.1", metavar="ADDRESS", help="address to bind")
    p.add_argument("--port", type=bounded_int(0, 65535), default=8000, metavar="PORT", help="TCP port")
    p.add_argument(
        "--token",
        default=None,
        metavar="T",
        help=f"write endpoints need 'Authorization: Bearer T' (default: ${TOKEN_ENV} if set, else no token)",
    )
    p.add_argument(
        "--max-grid-cells",
        type=bounded_int(1),
        default=1_000_000,
        metavar="N",
        help="largest raster, in cells",
    )
    p.add_argument("--lenient-names", action="store_true", help="unknown names fall back to a level's only member")
    p.add_argument("--no-cache", action="store_true", help="fit anew instead of using the model cache")
    p.set_defaults(func=cmd_serve)
    return p


def source_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~costmap_learning.adapters.http.source.ModelSource` the arguments name, not yet fitted."""
    from costmap_learning.adapters.http.source import ModelSource

    given = [name for name in ("data", "model", "store") if getattr(args, name, None) is not None]
    if len(given) > 1:
        raise QueryError(f"give one of --data, --model and --store, not {' and '.join('--' + g for g in given)}")
    config = config_from_args(args)  # with --method applied
    common: dict[str, Any] = {"lenient_names": args.lenient_names}
    if args.model is not None:
        from costmap_learning.model.persistence import read_model

        model, info = read_model(args.model)  # served in the map where the tables it records stood
        return ModelSource.from_model(
            model, config.with_recorded_tables(info.tables, f"model file {args.model}"), **common
        )
    if store_url_from_args(args, config):
        store = open_store_from_args(args, config)
        return ModelSource.from_store(store, config, use_cache=not args.no_cache, **common)
    return ModelSource.from_csv(args.data, config, use_cache=not args.no_cache, **common)


def cmd_serve(args: argparse.Namespace, out: TextIO) -> int:
    """Fit or load the model, then serve until Ctrl-C."""
    import uvicorn

    from costmap_learning.adapters.http.app import create_app

    token = args.token if args.token is not None else os.environ.get(TOKEN_ENV) or None
    if token is not None and not token.strip():
        raise ConfigError("--token must not be empty")
    source = source_from_args(args)
    try:
        with fit_progress(args) as progress:
            source.progress = progress
            placements = source.placements()  # fit (or load) once, before the port opens
        source.progress = None
        for summary in source.load_summaries if not getattr(args, "quiet", False) else ():
            print(f"{PROG}: {summary}", file=sys.stderr)
        groups = len(placements.model.groups)
        app = create_app(source, token=token, max_grid_cells=args.max_grid_cells)
        if not getattr(args, "quiet", False):
            print(
                f"{PROG}: serving {groups} group{'s' * (groups != 1)} (method {source.default_method}, model "
                f"version {source.version}) on http://{args.host}:{args.port}/ ; API docs at /docs; Ctrl-C stops"
                + ("; writes need the token" if token else ""),
                file=sys.stderr,
                flush=True,
            )
        verbose = bool(getattr(args, "verbose", False))
        level = "info" if verbose else "error" if getattr(args, "quiet", False) else "warning"
        uvicorn.run(app, host=args.host, port=args.port, log_level=level, access_log=verbose)
    finally:
        source.close()
        if source.store is not None:
            source.store.close()
    return EXIT_OK
