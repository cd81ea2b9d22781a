"""Save and load fitted models as JSON lines with a schema version and checksums. Nothing is pickled.

Since schema 2 a file is *indexed*: a header line, an index line, then one line per group::

    {"format": "costmap_learning.model", "schema_version": 2, "layout": "indexed", "sha256": "<of the index>", ...}
    {"fit_config": {...}, "data_sha256": "...", "source": "...", "version": 0,
     "tables": [{"name": "rectangular_table", "x": 2.0, "y": -1.0, "yaw": 0.7, "length": 1.6, "width": 0.8}],
     "groups": [{"key": [...], "items": [[type, rows], ...], "offset": 0, "length": 38123, "sha256": "..."}, ...]}
    {"key": [...], "items": [...], "relations": [...], "left_out": {...}}
    ...

``offset`` counts from the first group line. :func:`read_model` reads the header and the index, checks the
index against the header's sha256 and the file's length against the index, and returns a model whose
``groups`` is a :class:`LazyGroups`: each group is read (``os.pread`` on the file the model keeps open),
checked against its sha256 and decoded the first time it is used, so a model of thousands of groups loads
in milliseconds and a damaged group is refused before it serves anything. ``verify_all=True`` checks every
group at load instead. Files of the single-payload layout (schema 1: the header, then one payload line
holding every group, :func:`model_to_dict`) still load, eagerly.

Parameters are JSON numbers written with Python's shortest round-trip repr; the training rows kept for
plots and inspection are base64 of little-endian float64/int64 bytes (:func:`encode_array`). Both load back
bit-identical. A file whose checksums do not match, whose schema version differs, that is truncated, whose
arrays have the wrong shapes, or that holds no group or a group without object types is refused with
:class:`~costmap_learning.errors.ModelFileError`.

The sha256 protects against accidents only: whoever edits the payload can recompute it. Authenticity needs a
key (:mod:`costmap_learning.model.signing`). With a key, the header also holds ``hmac_sha256``, the HMAC of
the header's other fields in canonical JSON (which include the sha256 of the index or payload, and the index
holds every group line's sha256, so it covers the whole file).
When a key is configured, a file without a valid signature is refused. A signed file loaded without a key is
accepted, as an unsigned one would be, and a warning says its authenticity was not checked.

Since schema 3 the index may hold ``tables``: the tables whose rows the model learned in their own frames
(a config's ``[tables.NAME]``: pose in the map, size), so that a model file queried without that config
still answers in the map where each table stood (:meth:`Config.with_recorded_tables
<costmap_learning.config.Config.with_recorded_tables>`; :attr:`ModelFileInfo.tables`). Files of schemas 1
and 2 load with no tables.

The header may also hold ``load_summary``, the loader's one-line summary of the CSV the model was fitted on
(the cache stores it so that a cache hit can report it).
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import gc
import hashlib
import json
import logging
import math
import os
import tempfile
import threading
import weakref
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from costmap_learning._version import __version__
from costmap_learning.config import FitConfig, TableConfig
from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import ConfigError, ModelFileError
from costmap_learning.model.records import SCHEMA_VERSION, CostmapParams, Group, Item, PlacementModel
from costmap_learning.model.seats import seat_model_from_dict, seat_model_to_dict
from costmap_learning.model.signing import ENV_KEY, ENV_KEY_FILE, FROM_ENVIRONMENT, ModelKey, resolve_key, sign, verify

__all__ = [
    "FORMAT",
    "ModelFileInfo",
    "decode_array",
    "encode_array",
    "fitted_tables",
    "load_model",
    "model_from_dict",
    "model_to_dict",
    "read_model",
    "save_model",
]

logger = logging.getLogger(__name__)

FORMAT = "costmap_learning.model"

_SIGNATURE = "hmac_sha256"


@dataclass(frozen=True)
class ModelFileInfo:
    """What a model file's header says besides the model.

    Attributes
    ----------
    package_version : str
        The version of costmap_learning that wrote it.
    signed : bool
        Whether the header holds a signature (checked only when a key is configured).
    verified : bool
        Whether the signature was checked against a configured key (and matched).
    load_summary : str or None
        The loader's one-line summary of the CSV it was fitted on, without the file name, when recorded.
    tables : tuple of TableConfig
        The tables the model was learned in the frames of (their poses in the map and sizes), as the config
        it was fitted with gave them; empty for a model learned in the map frame and for files of schema
        1 and 2.
    """

    package_version: str
    signed: bool
    verified: bool
    load_summary: str | None = None
    tables: tuple[TableConfig, ...] = ()


def fitted_tables(model: PlacementModel, tables: Sequence[TableConfig]) -> tuple[TableConfig, ...]:
    """The ones of ``tables`` that a group of ``model`` is at: those whose frames its rows were learned in.

    What :func:`save_model` should record of a fit's configured ``[tables.NAME]``; a configured table that no
    group is at (a typo, or too few rows) played no part in the model.
    """
    at = {key[2] for key in model.groups}
    return tuple(t for t in tables if t.name in at)


def _signed_bytes(header: dict[str, Any]) -> bytes:
    """The header without its signature, as canonical JSON: what the signature covers."""
    rest = {k: v for k, v in header.items() if k != _SIGNATURE}
    return json.dumps(rest, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def _costmap_to_dict(c: CostmapParams) -> dict[str, Any]:
    return {
        "means": c.means.tolist(),
        "covariances": c.covariances.tolist(),
        "weights": c.weights.tolist(),
        "orientation_means": c.orientation_means.tolist(),
        "orientation_variances": c.orientation_variances.tolist(),
        "points": encode_array(c.points),
        "yaws": encode_array(c.yaws),
        "labels": encode_array(c.labels),
        "silhouette": [[k, s] for k, s in sorted(c.silhouette.items())],
        "converged": c.converged,
        "background_weight": c.background_weight,
        "background_area": c.background_area,
        "yaw_background_weight": c.yaw_background_weight,
        "yaw_symmetric": c.yaw_symmetric,
    }


_BINARY_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}


def encode_array(arr: np.ndarray) -> dict[str, Any]:
    """A training-data array as plain data: little-endian dtype, shape and base64 of its bytes.

    The training rows are most of a model file; base64 keeps them exact and decodes far faster than JSON
    numbers. Only float64 and int64 arrays are written, and only those two dtypes are read back.
    """
    dtype = "<i8" if np.issubdtype(arr.dtype, np.integer) else "<f8"
    data = np.ascontiguousarray(arr, dtype=_BINARY_DTYPES[dtype])
    return {"dtype": dtype, "shape": list(arr.shape), "base64": base64.b64encode(data.tobytes()).decode("ascii")}


def decode_array(value: Any, what: str) -> np.ndarray:
    """Inverse of :func:`encode_array`, checking dtype, shape and size; raises :class:`ModelFileError`."""
    if not isinstance(value, dict) or set(value) != {"dtype", "shape", "base64"}:
        raise ModelFileError(f"{what}: expected an encoded array with dtype, shape and base64")
    dtype = _BINARY_DTYPES.get(value["dtype"])
    shape = value["shape"]
    if dtype is None:
        raise ModelFileError(f"{what}: dtype {value['dtype']!r} is not one of {sorted(_BINARY_DTYPES)}")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise ModelFileError(f"{what}: expected a list of non-negative sizes as shape, got {shape!r}")
    try:
        raw = base64.b64decode(value["base64"], validate=True)
    except (TypeError, ValueError, OverflowError, binascii.Error) as exc:
        raise ModelFileError(f"{what}: base64 data is corrupt ({exc})") from exc
    if len(raw) != dtype.itemsize * math.prod(shape):
        raise ModelFileError(f"{what}: {len(raw)} bytes do not fill shape {shape}")
    arr = np.frombuffer(raw, dtype=dtype).reshape(shape)  # read-only, like every array of a fitted model
    return arr if dtype.isnative else arr.astype(dtype.newbyteorder("="))


def _array(value: Any, shape: tuple[int | None, ...], what: str, dtype: type = np.float64) -> np.ndarray:
    """``value`` as an array of ``shape`` (None: any size); finiteness is checked by the caller."""
    arr: np.ndarray = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=dtype)
    got = arr.shape
    if len(got) != len(shape):
        raise ModelFileError(f"{what}: expected an array of shape {shape}, got {got}")
    for expected, size in zip(shape, got, strict=True):
        if expected is not None and expected != size:
            raise ModelFileError(f"{what}: expected an array of shape {shape}, got {got}")
    return arr


def _costmap_from_dict(d: dict[str, Any], what: str) -> CostmapParams:
    """One costmap, every field checked (:func:`_check_costmaps` of it alone)."""
    costmap = _costmap_arrays(d, what)
    _check_costmaps([(costmap, what)])
    return costmap


def _costmap_arrays(d: dict[str, Any], what: str) -> CostmapParams:
    """One costmap with its arrays' shapes and its scalar fields checked; the arrays' values are not.

    :func:`_check_costmaps` checks the values (finite, positive definite, weights, labels), for all the
    costmaps of a group at once: a group has tens of them, of a few components each, and numpy's cost per
    call, not the numbers, made the checks most of a group's decoding.
    """
    means = _array(d["means"], (None, 2), f"{what}.means")
    k = means.shape[0]
    if k < 1:
        raise ModelFileError(f"{what}: expected at least one component")
    points = _array(decode_array(d["points"], f"{what}.points"), (None, 2), f"{what}.points")
    n = points.shape[0]
    # Files written before the regularised method have no background fields: they load as 0 / False.
    background = {name: d.get(name, 0.0) for name in ("background_weight", "background_area", "yaw_background_weight")}
    for name, value in background.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ModelFileError(f"{what}.{name}: expected a finite non-negative number, got {value!r}")
    if background["background_weight"] >= 1.0 or background["yaw_background_weight"] >= 1.0:
        raise ModelFileError(f"{what}: background weights must be below 1")
    yaw_symmetric = d.get("yaw_symmetric", False)
    if not isinstance(yaw_symmetric, bool):
        raise ModelFileError(f"{what}.yaw_symmetric: expected true or false, got {yaw_symmetric!r}")
    return CostmapParams(
        means=means,
        covariances=_array(d["covariances"], (k, 2, 2), f"{what}.covariances"),
        weights=_array(d["weights"], (k,), f"{what}.weights"),
        orientation_means=_array(d["orientation_means"], (k,), f"{what}.orientation_means"),
        orientation_variances=_array(d["orientation_variances"], (k,), f"{what}.orientation_variances"),
        points=points,
        yaws=_array(decode_array(d["yaws"], f"{what}.yaws"), (n,), f"{what}.yaws"),
        labels=_array(decode_array(d["labels"], f"{what}.labels"), (n,), f"{what}.labels", np.int64),
        silhouette={int(kk): float(s) for kk, s in d["silhouette"]},
        converged=bool(d["converged"]),
        background_weight=float(background["background_weight"]),
        background_area=float(background["background_area"]),
        yaw_background_weight=float(background["yaw_background_weight"]),
        yaw_symmetric=yaw_symmetric,
    )


_FLOAT_FIELDS = ("means", "covariances", "weights", "orientation_means", "orientation_variances", "points", "yaws")


def _check_costmaps(costmaps: list[tuple[CostmapParams, str]]) -> None:
    """Check the values of costmaps built by :func:`_costmap_arrays`; raise for the first one that is wrong.

    All of them are tested at once, with a few numpy calls; only when that finds a fault are they checked
    one by one (:func:`_check_costmap`), in order, for the message naming the costmap and the field.
    """
    if not costmaps:
        return
    params = [c for c, _ in costmaps]
    covariances = np.concatenate([c.covariances for c in params])
    weights = np.concatenate([c.weights for c in params])
    starts = np.cumsum([0] + [c.n_components for c in params[:-1]])
    labels = np.concatenate([c.labels for c in params])
    bounds = np.repeat([c.n_components for c in params], [c.labels.shape[0] for c in params])
    det = covariances[:, 0, 0] * covariances[:, 1, 1] - covariances[:, 1, 0] ** 2
    fine = (
        bool(np.isfinite(np.concatenate([getattr(c, f).ravel() for c in params for f in _FLOAT_FIELDS])).all())
        and bool(np.all(covariances[:, 0, 0] > 0.0))
        and bool(np.all(det > 0.0))
        and bool(np.all(weights >= 0.0))
        and bool(np.all(np.abs(np.add.reduceat(weights, starts) - 1.0) <= 1e-6))
        and bool(np.all(np.concatenate([c.orientation_variances for c in params]) > 0.0))
        and bool(np.all((labels >= 0) & (labels < bounds)))
    )
    if not fine:
        for costmap, what in costmaps:
            _check_costmap(costmap, what)


def _check_costmap(c: CostmapParams, what: str) -> None:
    """The value checks of :func:`_check_costmaps` for one costmap, naming the field that fails."""
    floats = {f: getattr(c, f) for f in _FLOAT_FIELDS}
    if not np.isfinite(np.concatenate([a.ravel() for a in floats.values()])).all():
        bad = next(name for name, a in floats.items() if not np.isfinite(a).all())
        raise ModelFileError(f"{what}.{bad}: expected finite numbers")
    covariances, weights = c.covariances, c.weights
    # As numpy's eigvalsh, read the lower triangle: a symmetric 2x2 matrix is positive definite iff its first
    # entry and its determinant are positive.
    det = covariances[:, 0, 0] * covariances[:, 1, 1] - covariances[:, 1, 0] ** 2
    if not (np.all(covariances[:, 0, 0] > 0.0) and np.all(det > 0.0)):
        raise ModelFileError(f"{what}.covariances: expected positive definite matrices")
    if np.any(weights < 0.0) or not math.isclose(float(weights.sum()), 1.0, abs_tol=1e-6):
        raise ModelFileError(f"{what}.weights: expected non-negative weights summing to 1")
    if np.any(c.orientation_variances <= 0.0):
        raise ModelFileError(f"{what}.orientation_variances: expected positive variances")
    k, labels = c.n_components, c.labels
    if labels.shape[0] and (labels.min() < 0 or labels.max() >= k):
        raise ModelFileError(f"{what}.labels: expected component indices in 0..{k - 1}")


def _group_to_dict(group: Group) -> dict[str, Any]:
    """One group as JSON-ready plain data: a group line of an indexed file, an entry of a payload's groups."""
    return {
        "key": list(group.key),
        "left_out": dict(group.left_out),
        "relations": [[a, b, list(links)] for (a, b), links in group.relations.items()],
        "items": [
            {
                "object_type": item.object_type,
                "storage_location": item.storage_location,
                "destination_location": item.destination_location,
                "storage": _costmap_to_dict(item.storage),
                "destination": _costmap_to_dict(item.destination),
            }
            for item in group.items.values()
        ],
        **({} if group.seats is None else {"seats": seat_model_to_dict(group.seats)}),
    }


def _model_fields_to_dict(model: PlacementModel) -> dict[str, Any]:
    """Everything of the model but its groups, as JSON-ready plain data."""
    return {
        "fit_config": {
            "minimum_sample_size": model.fit_config.minimum_sample_size,
            "k_min": model.fit_config.k_min,
            "k_max": model.fit_config.k_max,
            "storage_components": model.fit_config.storage_components,
            "random_state": model.fit_config.random_state,
            "n_jobs": model.fit_config.n_jobs,
            "method": model.fit_config.method,
        },
        "data_sha256": model.data_sha256,
        "source": model.source,
        "version": model.version,
    }


def model_to_dict(model: PlacementModel) -> dict[str, Any]:
    """The model as JSON-ready plain data (the one ``payload`` line of a single-payload model file)."""
    return {**_model_fields_to_dict(model), "groups": [_group_to_dict(group) for group in model.groups.values()]}


def _version(value: Any) -> int:
    """The payload's model version: a non-negative integer; absent (files written before it existed) is 0."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ModelFileError(f"version: expected a non-negative integer, got {value!r}")
    return value


def _model_from_fields(fields: dict[str, Any], groups: Mapping[GroupKey, Group]) -> PlacementModel:
    """The model of a payload's (or an index's) fields other than the groups, with the given groups."""
    # Files written before FitConfig.method existed were fitted by the seed procedure.
    fit_config = FitConfig(**{"method": "thesis", **fields["fit_config"]})
    return PlacementModel(
        groups=groups,
        fit_config=fit_config,
        data_sha256=str(fields["data_sha256"]),
        source=str(fields["source"]),
        version=_version(fields.get("version", 0)),
    )


def _group_from_dict(g: dict[str, Any]) -> Group:
    """Rebuild one group from :func:`_group_to_dict`'s output, checking its arrays and relations.

    Raises
    ------
    ModelFileError
        If a field is missing or of the wrong kind or shape (``KeyError`` and the like are turned into it
        by the callers).
    """
    key = tuple(str(v) for v in g["key"])
    if len(key) != 4:
        raise ModelFileError(f"group key {g['key']!r}: expected (kitchen, human, table, context)")
    where = "/".join(key)
    if g["items"] == []:
        raise ModelFileError(f"group {where} has no object types: it can answer no query; refit the model")
    items = {}
    costmaps: list[tuple[CostmapParams, str]] = []
    for it in g["items"]:
        otype = str(it["object_type"])
        storage = _costmap_arrays(it["storage"], f"{where}/{otype}.storage")
        destination = _costmap_arrays(it["destination"], f"{where}/{otype}.destination")
        costmaps += [(storage, f"{where}/{otype}.storage"), (destination, f"{where}/{otype}.destination")]
        items[otype] = Item(
            object_type=otype,
            storage=storage,
            destination=destination,
            storage_location=str(it["storage_location"]),
            destination_location=str(it["destination_location"]),
        )
    _check_costmaps(costmaps)
    relations = {}
    components = {t: item.destination.n_components for t, item in items.items()}
    for a, b, links in g["relations"]:
        if a not in items or b not in items or a == b:
            raise ModelFileError(f"{where}: relation {a}->{b} names an unknown or the same type")
        links = tuple(map(int, links))
        if len(links) != components[a] or (links and (min(links) < 0 or max(links) >= components[b])):
            raise ModelFileError(f"{where}: relation {a}->{b} has component indices out of range")
        relations[(str(a), str(b))] = links
    # Every relation names two different known types, so all ordered pairs are there iff there are as many.
    if len(relations) != len(items) * (len(items) - 1):
        missing = sorted((a, b) for a in items for b in items if a != b and (a, b) not in relations)
        raise ModelFileError(
            f"{where}: every ordered pair of object types needs a relation; missing {missing[:3]}"
            f"{' ...' if len(missing) > 3 else ''}"
        )
    return Group(
        key=(key[0], key[1], key[2], key[3]),
        items=items,
        relations=relations,
        left_out={str(t): int(n) for t, n in g["left_out"].items()},
        seats=None if g.get("seats") is None else seat_model_from_dict(g["seats"], where),
    )


def model_from_dict(payload: dict[str, Any]) -> PlacementModel:
    """Rebuild a model from :func:`model_to_dict`'s output, checking every array's shape.

    Raises
    ------
    ModelFileError
        If a field is missing or of the wrong kind or shape.
    """
    try:
        if payload["groups"] == []:
            raise ModelFileError(
                "the model has no groups: it can answer no query. Refit it from demonstrations that have at "
                "least minimum_sample_size rows of some object type"
            )
        groups: dict[tuple[str, str, str, str], Group] = {}
        for g in payload["groups"]:
            group = _group_from_dict(g)
            if group.key in groups:
                raise ModelFileError(f"group {'/'.join(group.key)} appears more than once")
            groups[group.key] = group
        return _model_from_fields(payload, groups)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, ConfigError) as exc:
        raise ModelFileError(f"malformed model payload ({type(exc).__name__}: {exc})") from exc


SINGLE_PAYLOAD = "payload"
"""Layout of schema 1 files: the header line, then one payload line holding every group."""

INDEXED = "indexed"
"""Layout written since schema 2: the header line, an index line, then one line per group."""

_READABLE_SCHEMAS = (1, 2, 3)

_TABLE_KEYS = ("name", "x", "y", "yaw", "length", "width")


def _tables_to_list(tables: Sequence[TableConfig]) -> list[dict[str, Any]]:
    return [{k: getattr(t, k) for k in _TABLE_KEYS} for t in sorted(tables, key=lambda t: t.name)]


def _tables_from_list(value: Any) -> tuple[TableConfig, ...]:
    """The index's ``tables``: a list of {name, x, y, yaw, length, width}, each table once."""
    if not isinstance(value, list):
        raise ModelFileError(f"tables: expected a list of tables, got {type(value).__name__}")
    tables = []
    for i, entry in enumerate(value):
        if not isinstance(entry, dict) or sorted(entry) != sorted(_TABLE_KEYS):
            raise ModelFileError(f"tables[{i}]: expected an object with the keys {list(_TABLE_KEYS)}, got {entry!r}")
        try:
            tables.append(TableConfig(**entry))
        except ConfigError as exc:
            raise ModelFileError(f"tables[{i}]: {exc}") from exc
    names = [t.name for t in tables]
    if len(set(names)) != len(names):
        raise ModelFileError(f"tables: {sorted({n for n in names if names.count(n) > 1})} recorded more than once")
    return tuple(tables)


class LazyGroups(Mapping[GroupKey, Group]):
    """The groups of an indexed model file, each decoded (and checked) the first time it is looked up.

    Keys, order, length and membership come from the file's index, so listing the groups decodes none.
    A decoded group is kept. Lookups are safe from several threads: two threads that ask for the same new
    group at once may both decode it, and one result is kept. :meth:`replaced` gives the groups with some
    of them replaced (a live refit), the others still undecoded and read from the same file.

    Parameters
    ----------
    keys : sequence of GroupKey
        In the file's order (sorted).
    item_counts : sequence of tuple of (str, int)
        Per group, its object types and their training rows, from the index.
    line : callable
        ``line(i)``: the JSON line of group ``i``, read and checked against its sha256 (or
        :class:`ModelFileError`).
    decode : callable
        ``decode(i, line)``: the group, or :class:`ModelFileError`.
    """

    def __init__(
        self,
        keys: list[GroupKey],
        item_counts: list[tuple[tuple[str, int], ...]],
        line: Callable[[int], bytes],
        decode: Callable[[int, bytes], Group],
    ) -> None:
        self._keys = keys
        self._position = {k: i for i, k in enumerate(keys)}  # in the file
        self._members: Collection[GroupKey] = self._position
        self._item_counts = item_counts
        self._line = line
        self._decode = decode
        self._decoded: dict[GroupKey, Group] = {}
        self._replacements: dict[GroupKey, Group] = {}  # groups that are not (or no longer) the file's
        self._lock = threading.Lock()

    def replaced(self, groups: Mapping[GroupKey, Group], removed: Collection[GroupKey] = ()) -> LazyGroups:
        """These groups with ``groups`` put in (new keys too) and ``removed`` left out, keys sorted.

        The other groups are shared: those decoded so far stay decoded, the rest are read from the same
        file when first used. Nothing is decoded here, so a refit of a few groups of a model of thousands
        costs what those few cost. Saving the result writes the file's lines of the groups it still holds
        as they are, and encodes only the replacements.
        """
        new = LazyGroups.__new__(LazyGroups)
        gone = set(removed) - set(groups)
        new._keys = sorted((set(self._keys) - gone) | set(groups))
        new._position = self._position
        new._members = frozenset(new._keys)
        new._item_counts = self._item_counts
        new._line = self._line  # holds the file open as long as some LazyGroups uses it
        new._decode = self._decode
        with self._lock:
            new._decoded = {k: g for k, g in self._decoded.items() if k not in groups and k not in gone}
        new._replacements = {
            **{k: g for k, g in self._replacements.items() if k not in gone},
            **dict(groups),
        }
        new._lock = threading.Lock()
        return new

    def __getitem__(self, key: GroupKey) -> Group:
        hit = self._decoded.get(key)
        if hit is None:
            hit = self._replacements.get(key)
        if hit is not None:
            return hit
        if key not in self._members:
            raise KeyError(key)  # as a dict
        i = self._position[key]
        group = self._decode(i, self._line(i))
        with self._lock:
            return self._decoded.setdefault(key, group)

    def __iter__(self) -> Iterator[GroupKey]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, key: object) -> bool:
        return key in self._members

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled (e.g. sent to a worker process) as a plain dict: every group decoded, no open file."""
        return (dict, (dict(self.items()),))

    @property
    def n_decoded(self) -> int:
        """How many groups have been decoded so far (replacements count: they are decoded)."""
        return len(self._decoded) + len(self._replacements)

    def item_counts(self, key: GroupKey) -> tuple[tuple[str, int], ...]:
        """The group's object types and their training rows, from the index (decodes nothing)."""
        replacement = self._replacements.get(key)
        if replacement is not None:
            return tuple((t, item.n_samples) for t, item in replacement.items.items())
        if key not in self._members:
            raise KeyError(key)
        return self._item_counts[self._position[key]]

    def line(self, key: GroupKey) -> bytes:
        """The group's line in the file, as saved (its checksum verified at load); a replacement's, encoded."""
        replacement = self._replacements.get(key)
        if replacement is not None:
            return _dumps(_group_to_dict(replacement))
        if key not in self._members:
            raise KeyError(key)
        return self._line(self._position[key])


def item_counts(model: PlacementModel, key: GroupKey) -> tuple[tuple[str, int], ...]:
    """A group's object types and their training rows; from the index, without decoding, for a lazy model."""
    groups = model.groups
    if isinstance(groups, LazyGroups):
        return groups.item_counts(key)
    return tuple((t, item.n_samples) for t, item in groups[key].items.items())


def _dumps(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def _indexed_document(model: PlacementModel, tables: Sequence[TableConfig] = ()) -> tuple[bytes, list[bytes]]:
    """The index line and the group lines of an indexed file, the index recording ``tables`` if any.

    A group of a lazily loaded model is written as the line it was read from, without decoding it.
    """
    groups = model.groups
    lines: list[bytes] = []
    entries: list[dict[str, Any]] = []
    offset = 0
    for key in groups:
        line = groups.line(key) if isinstance(groups, LazyGroups) else _dumps(_group_to_dict(groups[key]))
        entries.append(
            {
                "key": list(key),
                "offset": offset,
                "length": len(line),
                "sha256": hashlib.sha256(line).hexdigest(),
                "items": [[t, n] for t, n in item_counts(model, key)],
            }
        )
        lines.append(line)
        offset += len(line) + 1
    recorded = {"tables": _tables_to_list(tables)} if tables else {}
    return _dumps({**_model_fields_to_dict(model), **recorded, "groups": entries}), lines


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused for a group's decoding (no cycles are made there).

    A group line parses into thousands of lists and dicts at once; left on, the collector would run several
    times per decode and move those temporaries into its older generations, whose collections walk every
    object the process holds: a cost that grows with the groups decoded so far, not with the group at hand.
    Several threads may decode at once: only the one that found the collector running turns it back on.
    """
    running = gc.isenabled()
    if running:
        gc.disable()
    try:
        yield
    finally:
        if running:
            gc.enable()


def _mismatch(path: Path) -> ModelFileError:
    return ModelFileError(
        f"model file {path} is truncated or was modified after it was saved (checksum mismatch); "
        "refusing to serve it. Refit with `costmap-learning fit`."
    )


def _read_single_payload(path: Path, body: bytes, header: dict[str, Any]) -> PlacementModel:
    """The model of a single-payload (schema 1 layout) file's payload line, checked against the header."""
    body = body.rstrip(b"\n")
    if hashlib.sha256(body).hexdigest() != header.get("sha256"):
        raise _mismatch(path)
    try:
        payload = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ModelFileError(f"model file {path}: payload is not valid JSON: {exc}") from exc
    if not isinstance(payload, dict):
        raise ModelFileError(f"model file {path} has no payload object")
    try:
        return model_from_dict(payload)
    except ModelFileError as exc:
        raise ModelFileError(f"model file {path}: {exc}") from exc


def _read_indexed(
    path: Path, file: BinaryIO, header: dict[str, Any], verify_all: bool
) -> tuple[PlacementModel, tuple[TableConfig, ...]]:
    """The model of an indexed file positioned after its header, and the tables its index records; groups are
    read and decoded lazily.

    The index is checked against the header's sha256 and the file's length against the index, here: a
    truncated or extended file is refused at once. Each group line is checked against the index's sha256
    of it when it is read, on first use (or here, with ``verify_all``).
    """
    try:
        index_line = file.readline()
        body_start = file.tell()
        size = os.fstat(file.fileno()).st_size
    except OSError as exc:
        raise ModelFileError(f"cannot read model file {path}: {exc.strerror or exc}") from exc
    if not index_line.endswith(b"\n"):
        raise _mismatch(path)
    index_line = index_line[:-1]
    if hashlib.sha256(index_line).hexdigest() != header.get("sha256"):
        raise _mismatch(path)
    try:
        index = json.loads(index_line)
        if not isinstance(index, dict) or not isinstance(index["groups"], list):
            raise TypeError("the index is not an object with a list of groups")
        if index["groups"] == []:
            raise ModelFileError(
                "the model has no groups: it can answer no query. Refit it from demonstrations that have at "
                "least minimum_sample_size rows of some object type"
            )
        keys: list[GroupKey] = []
        counts: list[tuple[tuple[str, int], ...]] = []
        spans: list[tuple[int, int]] = []
        digests: list[str] = []
        offset = 0
        for entry in index["groups"]:
            key = tuple(str(v) for v in entry["key"])
            if len(key) != 4:
                raise ModelFileError(f"group key {entry['key']!r}: expected (kitchen, human, table, context)")
            where = "/".join(key)
            length = entry["length"]
            if entry["offset"] != offset or isinstance(length, bool) or not isinstance(length, int) or length < 0:
                raise ModelFileError(f"group {where}: its offset or length does not follow the previous group's")
            if entry["items"] == []:
                raise ModelFileError(f"group {where} has no object types: it can answer no query; refit the model")
            keys.append((key[0], key[1], key[2], key[3]))
            counts.append(tuple((str(t), int(n)) for t, n in entry["items"]))
            spans.append((body_start + offset, body_start + offset + length))
            digests.append(str(entry["sha256"]))
            offset += length + 1
        if len(set(keys)) != len(keys):
            repeated = next(k for k in keys if keys.count(k) > 1)
            raise ModelFileError(f"group {'/'.join(repeated)} appears more than once")
        fields = {k: v for k, v in index.items() if k not in ("groups", "tables")}
        tables = _tables_from_list(index["tables"]) if "tables" in index else ()
    except ModelFileError as exc:
        raise ModelFileError(f"model file {path}: {exc}") from exc
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ModelFileError(f"model file {path}: index is not valid JSON: {exc}") from exc
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        raise ModelFileError(f"model file {path}: malformed index ({type(exc).__name__}: {exc})") from exc
    if body_start + offset != size:
        raise _mismatch(path)

    def line(i: int) -> bytes:
        a, b = spans[i]
        try:
            raw = os.pread(file.fileno(), b - a, a)
        except OSError as exc:
            raise ModelFileError(f"cannot read model file {path}: {exc.strerror or exc}") from exc
        if len(raw) != b - a or hashlib.sha256(raw).hexdigest() != digests[i]:
            raise _mismatch(path)
        return raw

    def decode(i: int, raw: bytes) -> Group:
        where = "/".join(keys[i])
        try:
            with _collector_paused():
                group = _group_from_dict(json.loads(raw))
        except ModelFileError as exc:
            raise ModelFileError(f"model file {path}: {exc}") from exc
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise ModelFileError(f"model file {path}: group {where} is not valid JSON: {exc}") from exc
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, ConfigError) as exc:
            raise ModelFileError(
                f"model file {path}: group {where} is malformed ({type(exc).__name__}: {exc})"
            ) from exc
        if group.key != keys[i]:
            held = "/".join(group.key)
            raise ModelFileError(f"model file {path}: group line {i + 1} holds group {held}, not {where}")
        return group

    if verify_all:
        for i in range(len(keys)):
            line(i)
    groups = LazyGroups(keys, counts, line, decode)
    weakref.finalize(line, file.close)  # once no LazyGroups reads from it (see LazyGroups.replaced)
    try:
        return _model_from_fields(fields, groups), tables
    except (ModelFileError, KeyError, TypeError, ValueError, AttributeError, ConfigError) as exc:
        raise ModelFileError(f"model file {path}: malformed index ({type(exc).__name__}: {exc})") from exc


def save_model(
    model: PlacementModel,
    path: str | Path,
    *,
    key: ModelKey = FROM_ENVIRONMENT,
    load_summary: str | None = None,
    tables: Sequence[TableConfig] = (),
) -> Path:
    """Write the model to ``path`` as JSON, atomically (a temporary file renamed into place).

    Parameters
    ----------
    model : PlacementModel
    path : path
    key : bytes, None or FROM_ENVIRONMENT
        The signing key; by default the configured one (:mod:`costmap_learning.model.signing`). Without a
        key the file is not signed.
    load_summary : str, optional
        The loader's one-line summary, kept in the header.
    tables : sequence of TableConfig
        The tables the model's rows were learned in the frames of (the fit's ``[tables.NAME]``), recorded in
        the index so that the file can be queried without that config; see :attr:`ModelFileInfo.tables`.

    Raises
    ------
    ConfigError
        If the configured key cannot be read or is too short.
    OSError
        If the file cannot be written.
    """
    path = Path(path)
    secret = resolve_key(key)
    names = [t.name for t in tables]
    if len(set(names)) != len(names):
        raise ValueError(f"each table is recorded once; {sorted({n for n in names if names.count(n) > 1})} repeats")
    index_line, group_lines = _indexed_document(model, tables)
    header: dict[str, Any] = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "layout": INDEXED,
        "package_version": __version__,
        "sha256": hashlib.sha256(index_line).hexdigest(),
    }
    if load_summary is not None:
        header["load_summary"] = str(load_summary)
    if secret is not None:
        header[_SIGNATURE] = sign(secret, _signed_bytes(header))

    def write(f: BinaryIO) -> None:
        f.write(json.dumps(header).encode() + b"\n" + index_line + b"\n")
        for line in group_lines:
            f.write(line)
            f.write(b"\n")

    if path.exists() and not path.is_file() and not path.is_dir():
        # /dev/null or a FIFO: write through it. Replacing it would put a regular file in its place.
        with path.open("wb") as f:
            write(f)
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_model(path: str | Path, *, key: ModelKey = FROM_ENVIRONMENT) -> PlacementModel:
    """Load a model saved by :func:`save_model`; see :func:`read_model`, which also returns the header."""
    return read_model(path, key=key)[0]


def read_model(
    path: str | Path, *, key: ModelKey = FROM_ENVIRONMENT, verify_all: bool = False
) -> tuple[PlacementModel, ModelFileInfo]:
    """Load a model saved by :func:`save_model`, with what its header says.

    An indexed file's header and index are read and checked at once; each group is read, checked against
    its sha256 and decoded when it is first used (:class:`LazyGroups`), from the file as it was when it was
    opened (the model keeps it open; a file replaced by a later save does not change a loaded model).

    Parameters
    ----------
    path : path
    key : bytes, None or FROM_ENVIRONMENT
        The key to check the signature with; by default the configured one. With a key, a file that is not
        signed, or whose signature does not match, is refused.
    verify_all : bool
        Also check every group's sha256 now, so that a damaged group is refused at load rather than at its
        first use (the model cache does, so that a damaged entry is refitted).

    Raises
    ------
    ModelFileError
        If the file is missing, truncated, not a model, of another schema version, its checksum does not
        match its contents, it holds no group or an empty group, or a key is configured and the file is
        unsigned or its signature does not verify.
    ConfigError
        If the configured key cannot be read or is too short.
    """
    path = Path(path)
    secret = resolve_key(key)
    try:
        file = path.open("rb")
    except OSError as exc:
        raise ModelFileError(f"cannot read model file {path}: {exc.strerror or exc}") from exc
    try:
        model, info = _read_open_file(path, file, secret, verify_all)
    except BaseException:
        file.close()
        raise
    if not isinstance(model.groups, LazyGroups):
        file.close()
    return model, info


def _read_open_file(
    path: Path, file: BinaryIO, secret: bytes | None, verify_all: bool
) -> tuple[PlacementModel, ModelFileInfo]:
    """:func:`read_model` of an open file; an indexed model keeps the file (closed when the model goes)."""
    try:
        head = file.readline()
    except OSError as exc:
        raise ModelFileError(f"cannot read model file {path}: {exc.strerror or exc}") from exc
    try:
        header = json.loads(head)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ModelFileError(f"{path} is not a costmap_learning model file (bad header: {exc})") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ModelFileError(f"{path} is not a costmap_learning model file")
    if header.get("schema_version") not in _READABLE_SCHEMAS:
        raise ModelFileError(
            f"model file {path} has schema version {header.get('schema_version')!r}, this package reads "
            f"versions {list(_READABLE_SCHEMAS)}; refit it with `costmap-learning fit`"
        )
    layout = header.get("layout", SINGLE_PAYLOAD)
    if layout not in (SINGLE_PAYLOAD, INDEXED) or (layout == INDEXED and header["schema_version"] < 2):
        raise ModelFileError(
            f"model file {path} has an unknown layout {layout!r}; refit it with `costmap-learning fit`"
        )
    signed = _SIGNATURE in header
    if secret is not None:
        if not signed:
            raise ModelFileError(
                f"model file {path} is not signed, but a model key is configured (${ENV_KEY} or "
                f"${ENV_KEY_FILE}); refusing to serve it. Refit and save it with the key set."
            )
        try:
            message = _signed_bytes(header)
        except ValueError as exc:  # NaN or infinity in a header field
            raise ModelFileError(f"model file {path}: malformed header ({exc})") from exc
        if not verify(secret, message, header[_SIGNATURE]):
            raise ModelFileError(
                f"model file {path}: its signature does not verify with the configured model key; it was "
                "modified after signing or signed with another key. Refusing to serve it."
            )
    elif signed:
        logger.warning(
            "model file %s is signed, but no model key is configured ($%s or $%s): its authenticity is not "
            "checked, only its checksum",
            path,
            ENV_KEY,
            ENV_KEY_FILE,
        )
    tables: tuple[TableConfig, ...] = ()
    if layout == INDEXED:
        model, tables = _read_indexed(path, file, header, verify_all)
    else:
        try:
            body = file.read()
        except OSError as exc:
            raise ModelFileError(f"cannot read model file {path}: {exc.strerror or exc}") from exc
        model = _read_single_payload(path, body, header)
    summary = header.get("load_summary")
    info = ModelFileInfo(
        package_version=str(header.get("package_version", "")),
        signed=signed,
        verified=secret is not None,
        load_summary=summary if isinstance(summary, str) else None,
        tables=tables,
    )
    return model, info
