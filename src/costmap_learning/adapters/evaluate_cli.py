"""The ``costmap-learning evaluate`` command: held-out quality of each fit method, as one table or as JSON.

:func:`add_evaluate_parser` adds the command to the main parser; :func:`cmd_evaluate` follows the main CLI's
contract (parsed arguments in, exit code out, domain errors raised for
:func:`costmap_learning.adapters.cli.main` to report with exit code 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

__all__ = ["add_evaluate_parser", "cmd_evaluate"]

MAX_FOLDS = 1000


def cmd_evaluate(args: argparse.Namespace, out: TextIO) -> int:
    """Evaluate the named methods (default: every known one) on a CSV, print the table or the JSON report."""
    from costmap_learning.adapters.cli_common import (
        EXIT_OK,
        PROG,
        config_from_args,
        demonstrations_from_args,
        print_json,
        store_url_from_args,
    )
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, read_data_file
    from costmap_learning.evaluation import evaluate, known_methods
    from costmap_learning.evaluation.protocol import check_methods
    from costmap_learning.query import Vocabulary

    quiet = bool(getattr(args, "quiet", False))
    methods = check_methods(args.method or known_methods())  # before any work: a typo fails at once
    config = config_from_args(args)
    demos, report = demonstrations_from_args(args, config)
    if not quiet:
        print(f"{PROG}: {report.summary()}", file=sys.stderr)
    url = store_url_from_args(args, config)
    truth = None
    if not url:
        truth = _bundled_truth(read_data_file(args.data or DEFAULT_DATA)[1], read_data_file(DEFAULT_DATA)[1])
    source = url or (str(args.data) if args.data else "the bundled demonstrations")
    vocabulary = Vocabulary.from_file(config.vocabulary) if config.vocabulary else None

    def progress(line: str) -> None:
        if not quiet:
            print(f"{PROG}: evaluate {line}", file=sys.stderr)

    result = evaluate(
        demos,
        methods,
        folds=args.folds,
        config=config,
        vocabulary=vocabulary,
        truth=truth,
        source=source,
        progress=progress,
    )
    if args.json:
        print_json(result.to_dict(per_type=True), out)
    else:
        print(result.table(), file=out)
    return EXIT_OK


def _bundled_truth(sha256: str, bundled_sha256: str) -> Any:
    """The generator's true component counts when the data is the bundled file (byte for byte), else None."""
    if sha256 != bundled_sha256:
        return None
    from costmap_learning.demonstrations.generator import generate_demonstrations

    return generate_demonstrations().true_components()


def add_evaluate_parser(sub: Any) -> None:
    """Add the ``evaluate`` command to the subparsers ``sub`` of the main parser."""
    from costmap_learning.adapters.cli_common import add_store_option, bounded_int

    p = sub.add_parser(
        "evaluate",
        help="score each fit method on held-out demonstrations, one table row per method",
        description="Score each fit method on held-out demonstrations: K-fold within each group and object "
        "type,\nfitted on the training rows only. One row per method: held-out log-likelihood per demo (mean, "
        "median,\nworst), coverage (Mahalanobis <= 3), yaw log-likelihood (symmetric types apart), next-object "
        "error\n(leave one out, place the others, ask for it) and, on the bundled data, k recovery against the "
        "generator's\ntruth. The README's \"Quality\" section defines every metric.",
    )
    p.add_argument(
        "--data", type=Path, metavar="CSV", help="demonstration CSV to evaluate on (default: the bundled data)"
    )
    add_store_option(p)
    p.add_argument(
        "--config",
        type=Path,
        metavar="TOML",
        help="TOML config file: columns, loader, fit, table, vocabulary (default: the built-in settings)",
    )
    p.add_argument(
        "--method",
        action="extend",
        nargs="+",
        default=None,
        metavar="M",
        help="fit methods to compare, e.g. --method thesis regularised (default: every known method)",
    )
    p.add_argument(
        "--folds",
        type=bounded_int(2, MAX_FOLDS),
        default=5,
        metavar="K",
        help="K of the K-fold split within each group and object type",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the report as JSON, with every object type's scores too, instead of the table",
    )
    p.set_defaults(func=cmd_evaluate)
