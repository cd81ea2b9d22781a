"""Configuration records and the TOML file that sets them.

A config file may hold any of these tables; every key is optional and defaults to SPEC's value::

    [columns]            # names of the CSV columns (SPEC 2.1)
    kitchen = "kitchen_name"
    object_type = "object-type"
    ...

    [loader]
    missing_marker = "NIL"
    max_abs_coordinate = 10000.0   # metres (and radians for yaws); larger values are refused at load

    [fit]
    method = "place_settings"      # or "regularised", "thesis", the seed procedure (see FIT_METHODS)
    minimum_sample_size = 10
    k_min = 2
    k_max = 9
    storage_components = 1
    random_state = 0
    n_jobs = 2

    [table]              # the destination table's rectangle in the map frame, for plots and checks
    name = "IslandArea"
    x_min = -1.32
    x_max = -0.515
    y_min = 0.565
    y_max = 3.02

    [tables.rectangular_table]   # a table the rows name (table_name): where it stood while demonstrated
    x = -0.9175                  # the centre of its top in the map, metres
    y = 1.7925
    yaw = 0.0                    # its heading (its x axis, along its length) in the map, radians; default 0
    length = 0.805               # metres along its x axis
    width = 2.455                # metres along its y axis

    [store]              # the demonstration store: a SQLite file path, sqlite:///path or postgresql://...
    url = "demonstrations.db"

    vocabulary = "vocabulary.toml"   # optional: replaces the planner-to-VR type mapping (SPEC 2.2)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from costmap_learning.errors import ConfigError, clip
from costmap_learning.objects import ObjectCatalogue

_log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from costmap_learning.geometry import TableFrame, TablePose

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "FIT_METHODS",
    "MAX_ABS_COORDINATE",
    "ColumnNames",
    "Config",
    "FitConfig",
    "LoaderConfig",
    "StoreConfig",
    "TableConfig",
    "TableRect",
    "load_config",
]

FIT_METHODS: tuple[str, ...] = ("thesis", "regularised", "place_settings")
"""The fitting methods (``FitConfig.method``); the default is ``place_settings``.

- ``thesis``: the seed procedure of SPEC 3, faithful: a Gaussian mixture whose k (2..9) has the best
  silhouette score of k-means (n_init=10), one wrapped normal per component, no background.
- ``regularised``: k from 1 chosen by BIC, covariance and yaw spread floors, a uniform background over the
  table and a yaw background, both weights chosen by cross-validation inside the training rows; symmetric
  types (the object catalogue) get a uniform yaw density. See :mod:`costmap_learning.model.methods`.
- ``place_settings``: ``regularised`` per type, then the seats of each group are learned jointly from all
  setting items and every setting type gets one component per seat (:mod:`costmap_learning.model.seats`);
  queries answer for the setting the placed objects belong to (:mod:`costmap_learning.query.settings`).
"""

MAX_ABS_COORDINATE = 1e4
"""Default bound, in metres (radians for yaws), on the absolute value of a coordinate: larger is not physical.

It bounds the demonstrations at load and the placed objects of a query, whose arithmetic would overflow."""

MAX_BOUND = 1e9
"""The largest ``max_abs_coordinate`` a configuration may set: squared distances of such values stay exact
enough for the fit."""


@dataclass(frozen=True)
class ColumnNames:
    """Names of the demonstration CSV's columns. The defaults are the KnowRob export's (SPEC 2.1)."""

    kitchen: str = "kitchen_name"
    human: str = "human_name"
    context: str = "context"
    table: str = "table_name"
    object_type: str = "object-type"
    from_location: str = "from-location"
    from_x: str = "from-x"
    from_y: str = "from-y"
    from_yaw: str = "from-orient"
    to_location: str = "to-location"
    to_x: str = "to-x"
    to_y: str = "to-y"
    to_yaw: str = "to-orient"
    arm: str = "arm"
    episode: str = "episode"

    def __post_init__(self) -> None:
        names = [getattr(self, f.name) for f in dataclasses.fields(self)]
        if not all(isinstance(n, str) and n.strip() for n in names):
            raise ConfigError(f"column names must be non-empty strings, got {names}")
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ConfigError(f"each column needs its own name; {repeated} is given for several columns")

    @property
    def required(self) -> tuple[str, ...]:
        """The columns a file must have; ``arm`` and ``episode`` are optional."""
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("arm", "episode"))

    @property
    def numeric(self) -> tuple[str, ...]:
        """The coordinate and yaw columns, which must hold numbers."""
        return (self.from_x, self.from_y, self.from_yaw, self.to_x, self.to_y, self.to_yaw)


@dataclass(frozen=True)
class LoaderConfig:
    """How demonstration files are read.

    Parameters
    ----------
    columns : ColumnNames
        The column names.
    missing_marker : str
        The string that marks a missing value. Empty cells count as missing too.
    max_abs_coordinate : float
        Positions (metres) and yaws (radians) whose absolute value exceeds this are refused at load as
        non-physical; they would overflow the fit's arithmetic. Default 1e4.
    """

    columns: ColumnNames = field(default_factory=ColumnNames)
    missing_marker: str = "NIL"
    max_abs_coordinate: float = MAX_ABS_COORDINATE

    def __post_init__(self) -> None:
        bound = self.max_abs_coordinate
        if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not 0.0 < bound <= MAX_BOUND:
            raise ConfigError(
                f"max_abs_coordinate must be a positive finite number of metres, at most {MAX_BOUND:g} (beyond "
                f"that the fit's arithmetic overflows), got {clip(bound)}"
            )


@dataclass(frozen=True)
class FitConfig:
    """Parameters of the fit (SPEC 3).

    Parameters
    ----------
    method : str
        One of :data:`FIT_METHODS`: how destination costmaps are fitted.
    minimum_sample_size : int
        Object types with fewer rows in a group are left out of it.
    k_min, k_max : int
        The range of destination component counts tried by the silhouette score (``thesis``); ``regularised``
        tries ``1..k_max`` by BIC.
    storage_components : int
        Component count of every storage costmap.
    random_state : int
        Seed of every k-means and Gaussian mixture fit; the same seed gives the same model.
    n_jobs : int
        Worker processes used when there are several groups.
    scheduler : str
        Address of a Dask distributed scheduler (``tcp://host:8786``) to send the group fits to; empty (the
        default) fits in local worker processes. Where a model is fitted changes nothing in it: not compared,
        not in the fingerprint, not saved.
    """

    minimum_sample_size: int = 10
    k_min: int = 2
    k_max: int = 9
    storage_components: int = 1
    random_state: int = 0
    n_jobs: int = 2
    method: str = "place_settings"
    scheduler: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.scheduler, str):
            raise ConfigError(
                f"scheduler must be a Dask scheduler address such as 'tcp://host:8786', got {clip(self.scheduler)}"
            )
        if self.method not in FIT_METHODS:
            raise ConfigError(f"method must be one of {list(FIT_METHODS)}, got {clip(self.method)}")
        for name in ("minimum_sample_size", "k_min", "k_max", "storage_components", "random_state", "n_jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{name} must be an integer, got {clip(value)}")
        if self.minimum_sample_size < 2:
            raise ConfigError(
                f"minimum_sample_size must be >= 2 (a Gaussian mixture cannot be fitted to a single row of an "
                f"object type), got {self.minimum_sample_size}"
            )
        if not 1 <= self.k_min <= self.k_max:
            raise ConfigError(f"need 1 <= k_min <= k_max, got k_min={self.k_min}, k_max={self.k_max}")
        if self.storage_components < 1:
            raise ConfigError(f"storage_components must be >= 1, got {self.storage_components}")
        if not 0 <= self.random_state < 2**32:
            raise ConfigError(f"random_state must be an integer in 0..2**32 - 1, got {self.random_state}")
        if self.n_jobs < 1:
            raise ConfigError(f"n_jobs must be >= 1, got {self.n_jobs}")

    def fingerprint(self) -> str:
        """A hash of every parameter that changes the fitted model (``n_jobs`` and ``scheduler`` do not)."""
        params = dataclasses.asdict(self)
        params.pop("n_jobs")
        params.pop("scheduler")
        return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class TableRect:
    """An axis-aligned table rectangle in the map frame, in metres. The default is IslandArea (SPEC 6)."""

    name: str = "IslandArea"
    x_min: float = -1.32
    x_max: float = -0.515
    y_min: float = 0.565
    y_max: float = 3.02

    def __post_init__(self) -> None:
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ConfigError(f"table {self.name!r} needs x_min < x_max and y_min < y_max, got {self}")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies on the rectangle grown by ``margin`` metres."""
        return self.x_min - margin <= x <= self.x_max + margin and self.y_min - margin <= y <= self.y_max + margin


@dataclass(frozen=True)
class TableConfig:
    """A table the rows name (their ``table_name``): its pose in the map while it was demonstrated on, its size.

    A config's ``[tables.NAME]`` (issue 11 §2). With it, the rows of that table are learned in the table's
    frame (origin the centre of its top, x axis along its ``length``; see :mod:`costmap_learning.geometry`)
    and answers are given in the map for the table's current pose: this one, or the node's tf frame.
    Without it, a table's frame is the map's and its top the rectangle of its placements.

    Attributes
    ----------
    name : str
        The ``table_name`` of its rows, e.g. ``rectangular_table``.
    x, y : float
        The centre of its top in the map, metres.
    yaw : float
        Its heading in the map, radians.
    length, width : float
        The size of its top along its x and y axes, metres.
    """

    name: str
    x: float
    y: float
    length: float
    width: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"a table needs a non-empty name (the rows' table_name), got {clip(self.name)}")
        where = f"table {self.name!r}"
        for key in ("x", "y", "yaw", "length", "width"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{where}: {key} must be a finite number, got {clip(value)}")
            if key in ("x", "y") and abs(value) > MAX_ABS_COORDINATE:
                raise ConfigError(
                    f"{where}: {key} = {value:g} m is not a physical position; at most {MAX_ABS_COORDINATE:g} in "
                    "absolute value"
                )
            if key == "yaw" and abs(value) > 2.0 * math.pi:
                raise ConfigError(f"{where}: yaw must be radians in [-2 pi, 2 pi], got {value:g}")
            if key in ("length", "width") and not 0.0 < value <= 100.0:
                raise ConfigError(f"{where}: {key} must be a number of metres in (0, 100], got {value:g}")
            object.__setattr__(self, key, float(value))

    def pose(self) -> TablePose:
        """Its pose in the map, as the geometry's :class:`~costmap_learning.geometry.TablePose`."""
        from costmap_learning.geometry import TablePose

        return TablePose(self.x, self.y, self.yaw)

    def frame(self) -> TableFrame:
        """The table in its own frame (at the origin, yaw 0): what the queries of a table-frame model use."""
        from costmap_learning.geometry import TableFrame, TablePose

        return TableFrame(self.name, TablePose(), self.length, self.width)


@dataclass(frozen=True)
class StoreConfig:
    """The demonstration store (:mod:`costmap_learning.store`): ``url`` is a file path or ``sqlite:///path``
    (SQLite) or ``postgresql://user@host/db``; ``""`` means none. A relative path in a config file is taken
    relative to that file."""

    url: str = ""


@dataclass(frozen=True)
class Config:
    """Everything a config file can set."""

    loader: LoaderConfig = field(default_factory=LoaderConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    table: TableRect = field(default_factory=TableRect)
    vocabulary: Path | None = None
    store: StoreConfig = field(default_factory=StoreConfig)
    tables: tuple[TableConfig, ...] = ()

    def __post_init__(self) -> None:
        names = [t.name for t in self.tables]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ConfigError(f"each table is configured once; {repeated} is given several times")

    def with_recorded_tables(self, recorded: Sequence[TableConfig], source: str = "the model file") -> Config:
        """This config with the tables a model file recorded (``fit -o``) added, for those it does not name.

        A model is learned in the frames of the tables it was fitted with; a model file records them, so that
        querying it without those ``[tables.NAME]`` still answers in the map where the table stood. Where
        both give a table, the config wins, and a warning says so if their pose or size differ.

        Parameters
        ----------
        recorded : sequence of TableConfig
            The tables the model file recorded (:attr:`ModelFileInfo.tables
            <costmap_learning.model.persistence.ModelFileInfo.tables>`).
        source : str
            What recorded them, for the warning.
        """
        if not recorded:
            return self
        mine = {t.name: t for t in self.tables}
        added = []
        for table in recorded:
            own = mine.get(table.name)
            if own is None:
                added.append(table)
            elif own != table:
                _log.warning(
                    "table %s: the config's [tables.%s] (x=%g y=%g yaw=%g, %g x %g m) differs from the one %s "
                    "was fitted with (x=%g y=%g yaw=%g, %g x %g m); using the config's",
                    table.name,
                    table.name,
                    own.x,
                    own.y,
                    own.yaw,
                    own.length,
                    own.width,
                    source,
                    table.x,
                    table.y,
                    table.yaw,
                    table.length,
                    table.width,
                )
        return self if not added else dataclasses.replace(self, tables=(*self.tables, *added))

    def table_poses(self) -> dict[str, TablePose]:
        """Each configured table's pose in the map, by the ``table_name`` of its rows (empty: the map frame)."""
        return {t.name: t.pose() for t in self.tables}

    def table_frames(self) -> dict[str, TableFrame]:
        """Each configured table in its own frame, by name: the tops the footprint test keeps objects on."""
        return {t.name: t.frame() for t in self.tables}

    def frames_fingerprint(self) -> str:
        """A hash of the configured tables' poses and sizes, which change the fitted model (the frame the rows
        are learned in; the top whose edges hold the seats); "" when there are none."""
        if not self.tables:
            return ""
        tables = sorted((t.name, t.x, t.y, t.yaw, t.length, t.width) for t in self.tables)
        return hashlib.sha256(json.dumps(tables).encode()).hexdigest()

    def tables_fingerprint(self) -> str:
        """A hash of what a fit learns from the tables: the configured tables' poses and sizes
        (:meth:`frames_fingerprint`) and a non-default ``[table]`` (the top whose edges hold the seats of the
        tables learned in the map); "" when neither. It is :meth:`frames_fingerprint` itself when ``[table]``
        is the default, so the keys made from that stay what they were."""
        frames = self.frames_fingerprint()
        if self.table == TableRect():
            return frames
        return hashlib.sha256(json.dumps([frames, dataclasses.asdict(self.table)]).encode()).hexdigest()

    def catalogue(self) -> ObjectCatalogue:
        """The object catalogue: the defaults, with the ``[objects.*]`` tables of the vocabulary file over them.

        Raises
        ------
        ConfigError
            If the vocabulary file cannot be read or has a bad ``[objects.*]`` entry.
        """
        return ObjectCatalogue() if self.vocabulary is None else ObjectCatalogue.from_file(self.vocabulary)


def _build(cls: type[Any], table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {sorted(known)}")
    for key, value in table.items():
        default = getattr(cls(), key)
        expected: type | tuple[type, ...] = (int, float) if isinstance(default, float) else type(default)
        if (isinstance(value, bool) and expected is not bool) or not isinstance(value, expected):
            raise ConfigError(f"{where}.{key}: expected {type(default).__name__}, got {value!r}")
    try:
        return cls(**table)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_config(path: str | Path | None) -> Config:
    """Read a TOML config file; ``None`` gives the defaults.

    Raises
    ------
    ConfigError
        If the file is missing, not TOML, or holds unknown keys or values of the wrong type.
    """
    if path is None:
        return Config()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc
    unknown = sorted(set(data) - {"columns", "loader", "fit", "table", "tables", "vocabulary", "store"})
    if unknown:
        raise ConfigError(
            f"config file {path}: unknown section(s) {unknown}; known are columns, loader, fit, table, tables, "
            "store, vocabulary"
        )
    loader_table = data.get("loader", {})
    if not isinstance(loader_table, dict):
        raise ConfigError(f"{path} [loader]: expected a table, got {type(loader_table).__name__}")
    columns = _build(ColumnNames, data.get("columns", {}), f"{path} [columns]")
    loader = _loader(columns, loader_table, path)
    fit = _build(FitConfig, data.get("fit", {}), f"{path} [fit]")
    table = _build(TableRect, data.get("table", {}), f"{path} [table]")
    vocabulary = data.get("vocabulary")
    if vocabulary is not None:
        if not isinstance(vocabulary, str):
            raise ConfigError(f"{path}: vocabulary must be a file path string, got {vocabulary!r}")
        vocabulary = (path.parent / vocabulary).resolve()
    store = _build(StoreConfig, data.get("store", {}), f"{path} [store]")
    if store.url and "://" not in store.url:  # a bare path: SQLite, relative to the config file
        store = StoreConfig(url=str((path.parent / store.url).resolve()))
    tables = _tables(data.get("tables", {}), path)
    return Config(loader=loader, fit=fit, table=table, vocabulary=vocabulary, store=store, tables=tables)


_TABLE_KEYS = ("x", "y", "yaw", "length", "width")


def _tables(section: Any, path: Path) -> tuple[TableConfig, ...]:
    """The ``[tables.NAME]`` tables: each a pose (x, y, yaw) and a size (length, width)."""
    if not isinstance(section, dict):
        raise ConfigError(
            f"{path} [tables]: expected tables [tables.NAME] with x, y, yaw, length and width, got {clip(section)}"
        )
    tables = []
    for name, values in section.items():
        where = f"{path} [tables.{name}]"
        if not isinstance(values, dict):
            raise ConfigError(f"{where}: expected a table with keys {list(_TABLE_KEYS)}, got {clip(values)}")
        unknown = sorted(set(values) - set(_TABLE_KEYS))
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {list(_TABLE_KEYS)}")
        missing = [k for k in ("x", "y", "length", "width") if k not in values]
        if missing:
            raise ConfigError(
                f"{where}: missing key(s) {missing}; a table needs x, y, length, width (yaw is 0 by default)"
            )
        try:
            tables.append(TableConfig(name=name, **values))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    return tuple(tables)


def _loader(columns: ColumnNames, table: dict[str, Any], path: Path) -> LoaderConfig:
    known = ["max_abs_coordinate", "missing_marker"]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"{path} [loader]: unknown key(s) {unknown}; known keys are {known}")
    marker = table.get("missing_marker", "NIL")
    if not isinstance(marker, str):
        raise ConfigError(f"{path} [loader].missing_marker: expected a string, got {clip(marker)}")
    bound = table.get("max_abs_coordinate", LoaderConfig.max_abs_coordinate)
    if isinstance(bound, bool) or not isinstance(bound, (int, float)):
        raise ConfigError(f"{path} [loader].max_abs_coordinate: expected a number of metres, got {clip(bound)}")
    try:
        return LoaderConfig(columns=columns, missing_marker=marker, max_abs_coordinate=float(bound))
    except ConfigError as exc:
        raise ConfigError(f"{path} [loader]: {exc}") from exc
