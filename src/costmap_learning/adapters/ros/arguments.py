"""The command line of the node, ``costmap-learning ros``: the same flags as every other command.

Flags (``--data FILE``) and ROS-style arguments (``_data:=FILE``, ``__ns:=/robot``, ``name:=other``) may be
mixed in any order. A flag and a parameter that give the same setting different values are an error; so is
a parameter value that is not valid YAML. Both are reported as one FATAL line with exit code 2 before
anything contacts the ROS master. This module imports no rospy; :func:`cmd_ros` imports the node lazily.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any, TextIO

from costmap_learning.adapters.ros.parameters import (
    check_agreement,
    command_line_params,
    parameters_epilog,
    params_from_mapping,
)
from costmap_learning.config import FIT_METHODS
from costmap_learning.errors import CostmapLearningError, QueryError

__all__ = [
    "EXIT_BAD_SETTINGS",
    "cmd_ros",
    "configure_ros_parser",
    "fatal",
    "node_argument_parser",
    "prepare",
    "split_arguments",
]

EXIT_BAD_SETTINGS = 2
DESCRIPTION = (
    "Serve get_costmap, get_symbolic_location and get_costmap_grid on the ROS master named by "
    "ROS_MASTER_URI (default http://localhost:11311). ROS remappings (name:=value, __ns:=/robot) and private "
    "parameters (_name:=value) may be mixed with the flags."
)
_FLAG_DESTS = (
    "data",
    "store",
    "model",
    "config",
    "minimum_sample_size",
    "method",
    "scheduler",
    "table_frame",
    "equal_weights",
    "vocabulary",
    "cache_dir",
    "use_cache",
    "lenient_names",
    "max_grid_cells",
    "publish_grid",
    "frame_id",
)


def _add_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", help="demonstration CSV (default: the bundled data)")
    p.add_argument(
        "--store",
        help="demonstration store instead of --data: a SQLite file path, sqlite:///path or postgresql://... "
        "(default: none)",
    )
    p.add_argument(
        "--model",
        help="a model saved by `costmap-learning fit -o`, served instead of fitting data (default: fit the data)",
    )
    p.add_argument("--config", help="TOML config file (columns, loader, fit, table, vocabulary; default: built-in)")
    p.add_argument(
        "--minimum-sample-size", type=int, help="rows an object type needs to be fitted (default: the config's, 10)"
    )
    p.add_argument(
        "--method",
        choices=FIT_METHODS,
        help="fitting method; thesis is the seed procedure (default: the config's [fit] method, else place_settings)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="fit the groups on the Dask cluster of this scheduler, e.g. tcp://10.0.0.5:8786 (default: the "
        "config's [fit] scheduler, else local worker processes)",
    )
    p.add_argument(
        "--table-frame",
        metavar="FRAME",
        help="tf frame of the table: answers follow it, read per query (default: the table's pose in the "
        "config's [tables.NAME], else where it was demonstrated)",
    )
    p.add_argument(
        "--equal-weights", action="store_true", default=None, help="equal component weights (default: the fitted ones)"
    )
    p.add_argument("--vocabulary", help="TOML file replacing the planner-to-VR type mapping (default: SPEC 2.2's)")
    p.add_argument("--cache-dir", help="model cache directory (default: the package's)")
    p.add_argument(
        "--no-cache", dest="use_cache", action="store_false", default=None, help="fit anew (default: use the cache)"
    )
    p.add_argument(
        "--lenient-names",
        action="store_true",
        default=None,
        help="unknown names at one-member levels fall back to that member (default: an error)",
    )
    p.add_argument("--max-grid-cells", type=int, help="most cells per get_costmap_grid reply (default 1000000)")
    p.add_argument(
        "--publish-grid",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="publish ~costmap_grid and ~samples for rviz (default: publish)",
    )
    p.add_argument("--frame-id", help="frame of the published grid and markers (default map)")


def configure_ros_parser(p: argparse.ArgumentParser, *, command: bool = True) -> argparse.ArgumentParser:
    """Set up the ``ros`` subcommand's parser: its flags, ROS arguments, and an epilog of every parameter.

    Parameters
    ----------
    p : ArgumentParser
        A fresh (sub)parser.
    command : bool
        Whether to set ``func`` to :func:`cmd_ros`, as the ``costmap-learning`` CLI dispatches.

    Returns
    -------
    ArgumentParser
        ``p``.
    """
    p.description = DESCRIPTION
    p.epilog = parameters_epilog()
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    _add_flags(p)
    p.add_argument(
        "ros_args",
        nargs=argparse.REMAINDER,
        metavar="ROS_ARG",
        help="ROS arguments: _param:=value (a private parameter), __ns:=/robot, __name:=other, from:=to",
    )
    if command:
        p.set_defaults(func=cmd_ros)
    return p


def node_argument_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m costmap_learning.adapters.ros.node``: the same as ``costmap-learning ros``."""
    return configure_ros_parser(argparse.ArgumentParser(prog="costmap-learning ros"), command=False)


def split_arguments(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]]:
    """The flags given (by parameter name; ``None`` where not given) and the ROS arguments, in order.

    Flags that follow a ROS argument land in argparse's remainder; they are parsed here as well.
    """
    flags = {name: getattr(args, name, None) for name in _FLAG_DESTS}
    ros_args = [a for a in (args.ros_args or []) if ":=" in a]
    rest = [a for a in (args.ros_args or []) if ":=" not in a]
    if rest:
        late = argparse.ArgumentParser(prog="costmap-learning ros", add_help=False)
        _add_flags(late)
        for name, value in vars(late.parse_args(rest)).items():
            if value is not None:
                flags[name] = value
    return flags, ros_args


def prepare(flags: dict[str, Any], ros_args: Sequence[str]) -> dict[str, Any]:
    """Check the flags against the ``_name:=value`` arguments and validate both, before ROS starts.

    Returns
    -------
    dict
        The settings the command line gives, by parameter name: the arguments' values overridden by the
        flags (they agree where both are given).

    Raises
    ------
    ConfigError
        For a value that is not valid YAML or of the wrong kind, or a flag and an argument that disagree.
    """
    from_args = command_line_params(ros_args)
    check_agreement(flags, from_args, "from the command line")
    merged = {**from_args, **{k: v for k, v in flags.items() if v is not None}}
    params_from_mapping(merged)
    return merged


def fatal(message: str, stream: TextIO | None = None) -> int:
    """Print ``message`` as one rospy-style FATAL line and return the exit code for bad settings."""
    text = " ".join(message.split())
    print(f"[FATAL] [{time.time():.6f}]: cannot start: {text}", file=stream or sys.stderr)
    return EXIT_BAD_SETTINGS


def cmd_ros(args: argparse.Namespace, out: TextIO) -> int:
    """Start the ROS node with the parsed ``costmap-learning ros`` arguments; returns the exit code."""
    flags, ros_args = split_arguments(args)
    try:
        prepare(flags, ros_args)
    except CostmapLearningError as err:
        return fatal(str(err))
    try:
        from costmap_learning.adapters.ros.node import run
    except ImportError as exc:
        raise QueryError(
            f"the ROS node needs rospy and genpy ({exc}); install Debian's python3-rospy and python3-genpy"
        ) from exc
    return run(flags, ros_args)
