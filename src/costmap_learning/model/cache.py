"""A model cache keyed by the hash of the data file and of the configuration, so a second start skips fitting.

The cache file's name is derived from (data sha256, loader settings, fit parameters, schema and package
version). On a hit the file is loaded with every check of :func:`load_model` (including its signature when a
model key is configured); a file that fails them, or that belongs to other data or parameters, is never
served: the model is refitted and the file replaced. An entry also keeps the loader's one-line summary, so a
hit reports the rows kept and dropped as a fit does.

With tables configured (``[tables.NAME]``, :meth:`Config.table_poses`), every fit here learns the rows of those
tables in their frames (:func:`~costmap_learning.geometry.demonstrations_in_table_frame`), and the poses are
part of the key: a table moved in the config is a new model.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from costmap_learning._version import __version__
from costmap_learning.config import Config, LoaderConfig, TableRect
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, parse_demonstrations, read_data_file
from costmap_learning.demonstrations.records import Demonstrations, LoadReport
from costmap_learning.errors import ModelFileError, clip, did_you_mean
from costmap_learning.model.persistence import read_model, save_model
from costmap_learning.model.records import SCHEMA_VERSION, PlacementModel
from costmap_learning.model.signing import FROM_ENVIRONMENT, ModelKey, resolve_key

__all__ = [
    "CacheInfo",
    "Progress",
    "cache_entry",
    "cache_key",
    "default_cache_dir",
    "fit_and_cache",
    "fit_and_cache_store",
    "fit_from_file",
    "in_table_frames",
    "load_or_fit",
    "load_or_fit_store",
    "seat_tables",
]

logger = logging.getLogger(__name__)

Progress = Callable[[tuple[str, str, str, str], int, int], None]
"""A fit's progress callback: (group key, groups done, groups in all), called as each group is fitted."""


@dataclass(frozen=True)
class CacheInfo:
    """How a model was obtained.

    Attributes
    ----------
    path : Path or None
        The cache file, or None when caching was off or failed.
    hit : bool
        True when the model was loaded from the cache instead of fitted.
    seconds : float
        Time to load or fit, including reading the data.
    reason : str
        Why the cache was not used, when it was not.
    load_summary : str or None
        The loader's one line about the CSV: rows kept, rows dropped and why (:meth:`LoadReport.summary`),
        also on a cache hit, where it is read from the cache entry. None when the model came from a model
        file rather than a CSV.
    """

    path: Path | None
    hit: bool
    seconds: float
    reason: str = ""
    load_summary: str | None = None


def default_cache_dir() -> Path:
    """``$COSTMAP_LEARNING_CACHE``, else ``$XDG_CACHE_HOME/costmap_learning``, else ``~/.cache/costmap_learning``."""
    if os.environ.get("COSTMAP_LEARNING_CACHE"):
        return Path(os.environ["COSTMAP_LEARNING_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "costmap_learning"


def cache_key(data_sha256: str, config: Config) -> str:
    """The hash that names a cache entry: data, loader settings, fit parameters, schema and package version."""
    parts = {
        "data": data_sha256,
        "loader": dataclasses.asdict(config.loader),
        "fit": config.fit.fingerprint(),
        "objects": config.catalogue().fingerprint(),  # which types are symmetric, their classes
        "schema": SCHEMA_VERSION,
        "package": __version__,
    }
    frames = config.frames_fingerprint()
    if frames:  # only then: the keys of configs without tables stay what they were
        parts["tables"] = frames  # poses and sizes
    if config.table != TableRect():  # [table] holds the seats of the tables learned in the map (fit_model's table)
        parts["table"] = dataclasses.asdict(config.table)
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def cache_entry(data_sha256: str, config: Config, cache_dir: str | Path | None = None) -> Path:
    """The cache file of a data file's hash and a configuration, in ``cache_dir`` (default: the default)."""
    return Path(cache_dir or default_cache_dir()) / f"{cache_key(data_sha256, config)[:40]}.model.json"


def seat_tables(config: Config) -> dict[str, TableRect]:
    """The top whose edges hold each table's seats, in the frame its rows are learned in, by ``table_name``.

    A configured ``[tables.NAME]`` gives its centred top, ``±length/2 × ±width/2`` (its rows are learned in
    its frame, :func:`in_table_frames`); a table without one is learned in the map, on the ``[table]``
    rectangle (``config.table``; :func:`fit_model`'s ``table``).
    """
    return {
        t.name: TableRect(t.name, -t.length / 2.0, t.length / 2.0, -t.width / 2.0, t.width / 2.0) for t in config.tables
    }


OFF_TOP_MARGIN = 0.02
"""Metres a row's destination may lie beyond its configured table's edge and still count as on its top (the
margin :func:`~costmap_learning.model.seats.seat_table` allows)."""


def in_table_frames(demos: Demonstrations, config: Config) -> Demonstrations:
    """The rows as every fit of this module learns them: in the frames of the config's tables (if any).

    A configured table that no row names (a typo in ``[tables.NAME]``) and a configured table most of whose
    rows lie off its top in its frame (a wrong pose or size) are logged as warnings; the fit goes on: the
    first table's pose is then unused, the second's rows are learned where they are.
    """
    poses = config.table_poses()
    if not poses:
        return demos
    from costmap_learning.geometry import demonstrations_in_table_frame

    moved = demonstrations_in_table_frame(demos, poses)
    _check_tables(demos, moved, config)
    return moved


def _check_tables(demos: Demonstrations, moved: Demonstrations, config: Config) -> None:
    """Warn about configured tables that no row names, or whose rows mostly lie off their top."""
    names = sorted({str(t) for t in np.unique(demos.table)})
    shown = ", ".join(clip(n) for n in names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
    for t in config.tables:
        rows = demos.table == t.name
        n = int(rows.sum())
        if n == 0:
            logger.warning(
                "[tables.%s]: no row names table %r (the rows' tables: %s)%s; its pose and size are not used",
                t.name,
                t.name,
                shown or "none",
                did_you_mean(t.name, names),
            )
            continue
        half = np.array([t.length / 2.0, t.width / 2.0]) + OFF_TOP_MARGIN
        off = int((np.abs(moved.to_xy[rows]) > half).any(axis=1).sum())
        if 2 * off > n:
            logger.warning(
                "[tables.%s]: %d of the %d rows of table %r lie off its %g x %g m top at x=%g y=%g yaw=%g (more "
                "than %g m beyond its edge); is its pose or size right? They are learned where they lie",
                t.name,
                off,
                n,
                t.name,
                t.length,
                t.width,
                t.x,
                t.y,
                t.yaw,
                OFF_TOP_MARGIN,
            )


def fit_from_file(
    path: str | Path | None, config: Config | None = None, *, progress: Progress | None = None
) -> tuple[PlacementModel, LoadReport]:
    """Load a CSV (``None``: the bundled data) and fit it. Returns the model and the load report."""
    config = config or Config()
    path = DEFAULT_DATA if path is None else Path(path)
    raw, digest = read_data_file(path)
    return _fit_bytes(raw, digest, str(path), config, progress)


def fit_and_cache(
    path: str | Path | None,
    config: Config | None = None,
    *,
    progress: Progress | None = None,
    cache_dir: str | Path | None = None,
    key: ModelKey = FROM_ENVIRONMENT,
) -> tuple[PlacementModel, LoadReport]:
    """Fit a CSV anew, like :func:`fit_from_file`, and store the model in the cache for later loads.

    A later :func:`load_or_fit` of the same file and configuration then loads instead of fitting. A cache
    that cannot be written is logged as a warning; the model is returned all the same.

    Parameters
    ----------
    path : path or None
        The CSV; ``None`` is the bundled data.
    config : Config, optional
    progress : callable, optional
        Called with (group key, groups done, groups in all) as each group is fitted.
    cache_dir : path, optional
        Defaults to :func:`default_cache_dir`.
    key : bytes, None or FROM_ENVIRONMENT
        Signing key of the cache entry; by default the configured one.
    """
    config = config or Config()
    path = DEFAULT_DATA if path is None else Path(path)
    secret = resolve_key(key)
    raw, digest = read_data_file(path)
    model, report = _fit_bytes(raw, digest, str(path), config, progress)
    _store(model, report, cache_entry(digest, config, cache_dir), secret)
    return model, report


def _store(model: PlacementModel, report: LoadReport, entry: Path, key: bytes | None) -> str:
    """Write a cache entry; returns "" or why it could not be written (logged as a warning)."""
    try:
        save_model(model, entry, key=key, load_summary=report.summary(with_source=False))
    except OSError as exc:
        logger.warning("cannot write model cache %s: %s", entry, exc.strerror or exc)
        return f"cache not writable: {exc.strerror or exc}"
    logger.info("stored model in cache %s", entry)
    return ""


def _fit_bytes(
    raw: bytes, digest: str, source: str, config: Config, progress: Progress | None = None
) -> tuple[PlacementModel, LoadReport]:
    from costmap_learning.model.fitting import fit_model  # sklearn is imported only when fitting

    demos, report = parse_demonstrations(raw, source, config.loader, minimum_sample_size=config.fit.minimum_sample_size)
    model = fit_model(
        in_table_frames(demos, config),
        config.fit,
        data_sha256=digest,
        source=source,
        progress=progress,
        catalogue=config.catalogue(),
        tables=seat_tables(config),
        table=config.table,
    )
    return model, report


def load_or_fit(
    path: str | Path | None,
    config: Config | None = None,
    *,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    progress: Progress | None = None,
    key: ModelKey = FROM_ENVIRONMENT,
) -> tuple[PlacementModel, CacheInfo]:
    """The model of a demonstration file, from the cache when a valid entry exists, else fitted and cached.

    Parameters
    ----------
    path : path or None
        The CSV; ``None`` is the bundled data.
    config : Config, optional
    cache_dir : path, optional
        Defaults to :func:`default_cache_dir`.
    use_cache : bool
        False fits without reading or writing the cache.
    progress : callable, optional
        Called with (group key, groups done, groups in all) as each group is fitted, when it is fitted.
    key : bytes, None or FROM_ENVIRONMENT
        The model key: cache entries are signed with it, and an entry that does not verify is refitted.
        By default the configured one (:mod:`costmap_learning.model.signing`).

    Returns
    -------
    model : PlacementModel
    info : CacheInfo
        Whether the cache was hit, and the loader's one-line summary (:attr:`CacheInfo.load_summary`).
    """
    start = time.perf_counter()
    config = config or Config()
    path = DEFAULT_DATA if path is None else Path(path)
    secret = resolve_key(key)
    if not use_cache:
        raw, digest = read_data_file(path)
        model, report = _fit_bytes(raw, digest, str(path), config, progress)
        return model, CacheInfo(None, False, time.perf_counter() - start, "cache disabled", report.summary())
    digest = _file_sha256(path)
    entry = cache_entry(digest, config, cache_dir)
    hit = _cached_model(entry, secret, digest, config)
    if not isinstance(hit, str):
        logger.info("loaded cached model %s", entry)
        return hit[0], CacheInfo(entry, True, time.perf_counter() - start, load_summary=f"{path}: {hit[1]}")
    raw, fitted_digest = read_data_file(path)
    if fitted_digest != digest:  # the file changed since it was hashed: the entry is of the bytes fitted
        entry = cache_entry(fitted_digest, config, cache_dir)
    model, report = _fit_bytes(raw, fitted_digest, str(path), config, progress)
    return model, _stored(model, report, entry, secret, start, hit)


def _file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes, read in chunks (a cache hit needs the hash, not the bytes).

    One reused 1 MiB buffer, hashed outside the GIL (as ``hashlib.file_digest`` of Python 3.11 does): on a
    46 MB CSV about half the CPU of reading the whole file into memory and hashing that. When the file
    cannot be read, :func:`read_data_file` gives the loader's error for it.
    """
    digest = hashlib.sha256()
    buffer = bytearray(1 << 20)
    view = memoryview(buffer)
    try:
        with path.open("rb", buffering=0) as f:
            while n := f.readinto(buffer):
                digest.update(view[:n])
        return digest.hexdigest()
    except OSError:
        return read_data_file(path)[1]  # raises DataFileError naming the problem (or reads it after all)


def _cached_model(
    entry: Path, secret: bytes | None, data_sha256: str, config: Config
) -> tuple[PlacementModel, str] | str:
    """The cache entry's model and load summary when it is whole and of this data and fit; else why not.

    A damaged entry (every group is checked) is refused, so that it is refitted; the reason is logged.
    """
    if not entry.exists():
        return "no cache entry"
    try:
        model, header = read_model(entry, key=secret, verify_all=True)
    except ModelFileError as exc:
        reason = f"cache entry refused: {exc}"
    else:
        if header.load_summary is None:
            reason = "cache entry has no load summary"
        elif model.data_sha256 == data_sha256 and model.fit_config.fingerprint() == config.fit.fingerprint():
            return model, header.load_summary
        else:
            reason = "cache entry belongs to other data or parameters"
    logger.warning("%s; refitting", reason)
    return reason


def _stored(
    model: PlacementModel, report: LoadReport, entry: Path, secret: bytes | None, start: float, reason: str
) -> CacheInfo:
    """Store a fresh fit in the cache; the CacheInfo of a miss (``reason``), or of an entry not writable."""
    failure = _store(model, report, entry, secret)
    seconds = time.perf_counter() - start
    if failure:
        return CacheInfo(None, False, seconds, failure, report.summary())
    return CacheInfo(entry, False, seconds, reason, report.summary())


class _Snapshot(Protocol):
    @property
    def demonstrations(self) -> Demonstrations: ...
    @property
    def report(self) -> LoadReport: ...
    @property
    def content_version(self) -> str: ...


class VersionedSource(Protocol):
    """What :func:`load_or_fit_store` needs of a demonstration store (:mod:`costmap_learning.store`).

    The model stage does not import the store; any object with these members will do.
    """

    @property
    def url(self) -> str: ...
    @property
    def loader(self) -> LoaderConfig: ...
    def content_version(self) -> str: ...
    def snapshot(self, groups: None = None, *, minimum_sample_size: int = 10) -> _Snapshot: ...


def load_or_fit_store(
    store: VersionedSource,
    config: Config | None = None,
    *,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    progress: Progress | None = None,
    key: ModelKey = FROM_ENVIRONMENT,
) -> tuple[PlacementModel, CacheInfo]:
    """The model of a demonstration store, cached under the store's content version instead of a file hash.

    The rows and their content version are read in one transaction (``store.snapshot``), so a model is
    never cached under the version of other rows, also while writers add rows. The loader settings are the
    store's (``store.loader``), in the key as for a file.

    Parameters
    ----------
    store : DemonstrationStore
    config : Config, optional
    cache_dir : path, optional
        Defaults to :func:`default_cache_dir`.
    use_cache : bool
        False fits without reading or writing the cache.
    progress : callable, optional
    key : bytes, None or FROM_ENVIRONMENT
        The model key, as for :func:`load_or_fit`.

    Returns
    -------
    model : PlacementModel
        Its ``data_sha256`` is the content version it was fitted from.
    info : CacheInfo
    """
    start = time.perf_counter()
    config = dataclasses.replace(config or Config(), loader=store.loader)
    secret = resolve_key(key)
    source = f"store {store.url}"
    if not use_cache:
        model, report, _ = _fit_store(store, config, progress)
        return model, CacheInfo(None, False, time.perf_counter() - start, "cache disabled", report.summary())
    version = store.content_version()
    entry = cache_entry(version, config, cache_dir)
    hit = _cached_model(entry, secret, version, config)
    if not isinstance(hit, str):
        logger.info("loaded cached model %s of %s", entry, source)
        return hit[0], CacheInfo(entry, True, time.perf_counter() - start, load_summary=f"{source}: {hit[1]}")
    model, report, version = _fit_store(store, config, progress)  # the version the rows were read at
    return model, _stored(model, report, cache_entry(version, config, cache_dir), secret, start, hit)


def fit_and_cache_store(
    store: VersionedSource,
    config: Config | None = None,
    *,
    progress: Progress | None = None,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    key: ModelKey = FROM_ENVIRONMENT,
) -> tuple[PlacementModel, LoadReport]:
    """Fit a store anew, like :func:`fit_and_cache` a file, and (unless ``use_cache`` is False) cache the model
    under the content version of the rows fitted. Returns the model and the load report."""
    config = dataclasses.replace(config or Config(), loader=store.loader)
    secret = resolve_key(key)
    model, report, version = _fit_store(store, config, progress)
    if use_cache:
        _store(model, report, cache_entry(version, config, cache_dir), secret)
    return model, report


def _fit_store(
    store: VersionedSource, config: Config, progress: Progress | None
) -> tuple[PlacementModel, LoadReport, str]:
    """Fit a store's rows, read in one transaction with their content version; (model, report, version)."""
    from costmap_learning.model.fitting import fit_model  # sklearn is imported only when fitting

    snap = store.snapshot(minimum_sample_size=config.fit.minimum_sample_size)
    model = fit_model(
        in_table_frames(snap.demonstrations, config),
        config.fit,
        data_sha256=snap.content_version,
        source=f"store {store.url}",
        progress=progress,
        catalogue=config.catalogue(),
        tables=seat_tables(config),
        table=config.table,
    )
    return model, snap.report, snap.content_version
