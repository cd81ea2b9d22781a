"""The node's settings: every private parameter with its default, validated once, at start-up.

This module imports neither rospy nor the generated service types, so ``costmap-learning ros -h`` and the
checks of a command line run without a ROS installation.

A setting can come from three places: the parameter server (a launch file's ``<param>``), a ROS-style
argument ``_name:=value`` (rospy uploads it to the parameter server as ``~name``, its value read as YAML),
and a command-line flag (``--name``). Where a flag and a parameter both give a setting, they must agree;
otherwise the node refuses to start, rather than silently picking one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from costmap_learning.config import FIT_METHODS, ColumnNames, Config, load_config
from costmap_learning.errors import ConfigError, clip

__all__ = [
    "DEFAULT_RESOLUTION",
    "PARAMETERS",
    "NodeParams",
    "Parameter",
    "build_config",
    "check_agreement",
    "command_line_params",
    "describe",
    "parameters_epilog",
    "params_from_mapping",
    "unknown_parameters",
]

DEFAULT_RESOLUTION = 0.01
"""Cell edge of ``get_costmap_grid`` replies that ask for resolution 0, and of the published grid, metres."""


# -- value checks: each turns a raw parameter value into the setting, or raises ConfigError ----------------


def _text(value: Any, name: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f"parameter ~{name} must be a string, got {clip(value)}")
    return value.strip() or None


def _method(value: Any, name: str) -> str | None:
    text = _text(value, name)
    if text is not None and text not in FIT_METHODS:
        raise ConfigError(f"parameter ~{name} must be one of {list(FIT_METHODS)}, got {clip(value)}")
    return text


def _flag(value: Any, name: str) -> bool | None:
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "1", "yes", "false", "0", "no", ""):
        return value.strip().lower() in ("true", "1", "yes")
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    raise ConfigError(f"parameter ~{name} must be true or false, got {clip(value)}")


def _whole(value: Any, name: str) -> int | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        return int(value)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"parameter ~{name} must be a whole number, got {clip(value)}") from None


def _positive_whole(value: Any, name: str) -> int | None:
    number = _whole(value, name)
    if number is not None and number < 1:
        raise ConfigError(f"parameter ~{name} must be a positive whole number, got {clip(value)}")
    return number


def _non_negative_whole(value: Any, name: str) -> int | None:
    number = _whole(value, name)
    if number is not None and number < 0:
        raise ConfigError(f"parameter ~{name} must be a whole number >= 0, got {clip(value)}")
    return number


def _number(value: Any, name: str, *, zero: bool) -> float | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        number = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError, OverflowError):
        number = math.nan
    if not (math.isfinite(number) and (number > 0 or (zero and number == 0))):
        what = "a number >= 0" if zero else "a positive number"
        raise ConfigError(f"parameter ~{name} must be {what}, got {clip(value)}")
    return number


def _positive(value: Any, name: str) -> float | None:
    return _number(value, name, zero=False)


def _non_negative(value: Any, name: str) -> float | None:
    return _number(value, name, zero=True)


def _columns(value: Any, name: str) -> dict[str, str] | None:
    if value is None or value == "":
        return None
    if not isinstance(value, Mapping):
        raise ConfigError(f"parameter ~{name} must be a dictionary of field: column name, got {clip(value)}")
    known = {f.name for f in dataclasses.fields(ColumnNames)}
    unknown = sorted(str(k) for k in set(value) - known)
    if unknown:
        raise ConfigError(f"parameter ~{name} has unknown field(s) {clip(unknown)}; known are {sorted(known)}")
    if not all(isinstance(v, str) and v for v in value.values()):
        raise ConfigError(f"parameter ~{name} must map fields to non-empty column names, got {clip(value)}")
    return dict(value)


class Parameter(NamedTuple):
    """One private parameter: its name (also the :class:`NodeParams` field), default, check and help."""

    name: str
    default: Any
    check: Callable[[Any, str], Any]
    help: str
    flag: str | None = None
    """The command-line flag that sets it (``None``: parameter only)."""


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("data", None, _text, "demonstration CSV (default: the bundled data)", "--data"),
    Parameter("model", None, _text, "a saved model to serve instead of fitting ~data", "--model"),
    Parameter(
        "store",
        None,
        _text,
        "demonstration store (file path, sqlite:///FILE or postgresql://...) to fit from and learn from while "
        "serving: enables ~add_demonstrations (default: the config's [store] url when neither ~data nor ~model "
        "is set)",
        "--store",
    ),
    Parameter("config", None, _text, "TOML config file (columns, loader, fit, table, tables, vocabulary)", "--config"),
    Parameter(
        "minimum_sample_size",
        None,
        _whole,
        "rows an object type needs to be fitted (default: the config's, 10)",
        "--minimum-sample-size",
    ),
    Parameter(
        "method",
        None,
        _method,
        f"fitting method, one of {', '.join(FIT_METHODS)}; thesis is the seed procedure (default: the config's "
        "[fit] method, else place_settings)",
        "--method",
    ),
    Parameter(
        "scheduler",
        None,
        _text,
        "address of a Dask distributed scheduler (tcp://host:8786) to send the group fits to (default: the "
        "config's [fit] scheduler, else local worker processes)",
        "--scheduler",
    ),
    Parameter(
        "table_frame",
        None,
        _text,
        "tf frame of the table (origin the centre of its top, x along its length): answers follow the table "
        "where tf says it is now, read per query (default: the table's pose in the config's [tables.NAME], "
        "else where it was demonstrated)",
        "--table-frame",
    ),
    Parameter("equal_weights", False, _flag, "answer with equal component weights", "--equal-weights"),
    Parameter("columns", None, _columns, "dict of CSV column names by field, e.g. {object_type: type}"),
    Parameter("missing_marker", None, _text, "the CSV's missing-value marker (default: the config's, NIL)"),
    Parameter("vocabulary", None, _text, "TOML file replacing the planner-to-VR type mapping", "--vocabulary"),
    Parameter("cache_dir", None, _text, "model cache directory (default: the package's)", "--cache-dir"),
    Parameter("use_cache", True, _flag, "load and store the model through the cache (--no-cache: false)"),
    Parameter(
        "lenient_names",
        False,
        _flag,
        "an unknown kitchen/name/table/context at a level with one member falls back to that member, with "
        "one warning per name (default: it is an error)",
        "--lenient-names",
    ),
    Parameter(
        "max_grid_cells",
        1_000_000,
        _positive_whole,
        "most cells one get_costmap_grid reply may hold",
        "--max-grid-cells",
    ),
    Parameter("max_concurrent_grids", 2, _positive_whole, "get_costmap_grid requests computed at once; others wait"),
    Parameter("grid_wait", 2.0, _non_negative, "seconds a grid request waits for its turn before it is refused"),
    Parameter("publish_grid", True, _flag, "publish ~costmap_grid and ~samples for rviz (--no-publish-grid: false)"),
    Parameter("frame_id", "map", _text, "frame of the published grid and markers", "--frame-id"),
    Parameter("grid_resolution", DEFAULT_RESOLUTION, _positive, "cell edge of the published grid, metres"),
    Parameter("marker_samples", 50, _non_negative_whole, "poses drawn for ~samples (0: none)"),
    Parameter(
        "refit_period",
        2.0,
        _non_negative,
        "with a store: seconds between looks for rows other writers added (0: only after ~add_demonstrations)",
    ),
    Parameter(
        "master_check_period",
        2.0,
        _non_negative,
        "seconds between checks that the ROS master still knows the node (0: never); after a master "
        "restart the services and topics are registered again",
    ),
)
"""Every private parameter of the node, in the order ``-h`` lists them."""

_BY_NAME = {p.name: p for p in PARAMETERS}


@dataclass(frozen=True)
class NodeParams:
    """The node's settings, read once at start-up; see :data:`PARAMETERS` for each one's meaning."""

    data: str | None = None
    model: str | None = None
    store: str | None = None
    config: str | None = None
    minimum_sample_size: int | None = None
    method: str | None = None
    scheduler: str | None = None
    table_frame: str | None = None
    equal_weights: bool = False
    columns: Mapping[str, str] = field(default_factory=dict)
    missing_marker: str | None = None
    vocabulary: str | None = None
    cache_dir: str | None = None
    use_cache: bool = True
    lenient_names: bool = False
    max_grid_cells: int = 1_000_000
    max_concurrent_grids: int = 2
    grid_wait: float = 2.0
    publish_grid: bool = True
    frame_id: str = "map"
    grid_resolution: float = DEFAULT_RESOLUTION
    marker_samples: int = 50
    refit_period: float = 2.0
    master_check_period: float = 2.0


def _checked(name: str, value: Any) -> Any:
    return _BY_NAME[name].check(value, name)


def params_from_mapping(raw: Mapping[str, Any]) -> NodeParams:
    """Validate private parameters (as ``rospy.get_param("~")`` returns them) into :class:`NodeParams`.

    Parameters
    ----------
    raw : mapping of str to any
        Parameter name (without ``~``) to value; unknown names are ignored (see :func:`unknown_parameters`).

    Raises
    ------
    ConfigError
        For a value of the wrong kind, naming the parameter and (clipped) the value.
    """
    values: dict[str, Any] = {}
    for parameter in PARAMETERS:
        value = _checked(parameter.name, raw.get(parameter.name))
        values[parameter.name] = parameter.default if value is None else value
    if values["columns"] is None:
        values["columns"] = {}
    return NodeParams(**values)


def unknown_parameters(raw: Mapping[str, Any]) -> list[str]:
    """The names in ``raw`` that are no parameter of the node (typos such as ``~dat``), sorted."""
    return sorted(str(name) for name in raw if name not in _BY_NAME)


def command_line_params(argv: Sequence[str]) -> dict[str, Any]:
    """The private parameters that ROS-style arguments (``_name:=value``) set, values read as YAML.

    This mirrors what ``rospy.init_node`` uploads, but fails with a clear error where rospy would raise
    from deep inside.

    Raises
    ------
    ConfigError
        When a value is not valid YAML, e.g. ``_frame_id:=[``.
    """
    import yaml

    found: dict[str, Any] = {}
    for arg in argv:
        if ":=" not in arg:
            continue
        source, _, value = (part.strip() for part in arg.partition(":="))
        if len(source) < 2 or source[0] != "_" or source[1] == "_" or not value:
            continue
        try:
            found[source[1:]] = yaml.safe_load(value)
        except yaml.YAMLError as err:
            problem = str(getattr(err, "problem", None) or "not valid YAML")
            raise ConfigError(
                f"argument {clip(arg)}: the value of ~{source[1:81]} is not valid YAML ({problem}); "
                "quote it, e.g. _frame_id:='\"[map]\"'"
            ) from None
    return found


def check_agreement(flags: Mapping[str, Any], params: Mapping[str, Any], where: str) -> None:
    """Refuse a flag and a parameter that both set one setting to different values.

    Parameters
    ----------
    flags : mapping
        Settings given as command-line flags, by parameter name (``None``: not given).
    params : mapping
        Private parameters from ``where`` (an argument ``_name:=value`` or the parameter server).
    where : str
        Said in the message, e.g. ``"the argument _data:=..."``.

    Raises
    ------
    ConfigError
    """
    for name, flag_value in flags.items():
        if flag_value is None or name not in params or name not in _BY_NAME:
            continue
        given, param = _checked(name, flag_value), _checked(name, params[name])
        if param is not None and given != param:
            option = _BY_NAME[name].flag or f"--{name.replace('_', '-')}"
            raise ConfigError(
                f"{option} {clip(flag_value)} and the parameter ~{name} = {clip(params[name])} ({where}) "
                "disagree; give the setting once"
            )


def parameters_epilog() -> str:
    """The ``-h`` text that lists every private parameter with its default."""
    lines = ["private parameters (~name, set as _name:=value or by a launch file; default in brackets):"]
    for p in PARAMETERS:
        default = "unset" if p.default is None else str(p.default).lower() if isinstance(p.default, bool) else p.default
        flag = f", flag {p.flag}" if p.flag else ""
        lines.append(f"  ~{p.name} [{default}]{flag}: {p.help}")
    lines.append("A flag and a parameter that set the same thing must agree.")
    return "\n".join(lines)


def describe(params: NodeParams) -> str:
    """One log line with every setting, e.g. ``data=demos.csv model=(none) ...``."""
    shown = {
        "data": params.data or "(bundled data)",
        "model": params.model or "(none)",
        "store": params.store or "(none)",
        "config": params.config or "(defaults)",
        "minimum_sample_size": "(config)" if params.minimum_sample_size is None else params.minimum_sample_size,
        "method": params.method or "(config)",
        "scheduler": params.scheduler or "(config)",
        "table_frame": params.table_frame or "(none)",
        "columns": dict(params.columns) or "(defaults)",
        "missing_marker": "(config)" if params.missing_marker is None else params.missing_marker,
        "vocabulary": params.vocabulary or "(default)",
        "cache_dir": params.cache_dir or "(default)",
    }
    return " ".join(f"{f.name}={shown.get(f.name, getattr(params, f.name))}" for f in dataclasses.fields(NodeParams))


def build_config(params: NodeParams) -> Config:
    """The config file's settings with the node's column names, marker, sample size and vocabulary applied.

    Raises
    ------
    ConfigError
        When the file or a resulting value is invalid.
    """
    config = load_config(params.config)
    loader = config.loader
    if params.columns:
        loader = dataclasses.replace(loader, columns=dataclasses.replace(loader.columns, **params.columns))
    if params.missing_marker is not None:
        loader = dataclasses.replace(loader, missing_marker=params.missing_marker)
    fit = config.fit
    if params.minimum_sample_size is not None:
        fit = dataclasses.replace(fit, minimum_sample_size=params.minimum_sample_size)
    if params.method is not None:
        fit = dataclasses.replace(fit, method=params.method)
    if params.scheduler is not None:
        fit = dataclasses.replace(fit, scheduler=params.scheduler)
    vocabulary = Path(params.vocabulary) if params.vocabulary else config.vocabulary  # ~vocabulary wins
    return dataclasses.replace(config, loader=loader, fit=fit, vocabulary=vocabulary)
