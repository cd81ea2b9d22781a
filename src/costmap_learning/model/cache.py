"""A model cache keyed by the hash of the data file and of the configuration, so a second start skips fitting.

The cache file's name is derived from (data sha256, loader settings, fit parameters, schema and package
version). On a hit the file is loaded with every check of :func:`load_model`; a file that fails them, or
that belongs to other data or parameters, is never served: the model is refitted and the file replaced.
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

from costmap_learning._version import __version__
from costmap_learning.config import Config
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, parse_demonstrations, read_data_file
from costmap_learning.demonstrations.records import LoadReport
from costmap_learning.errors import ModelFileError
from costmap_learning.model.persistence import load_model, save_model
from costmap_learning.model.records import SCHEMA_VERSION, PlacementModel

__all__ = ["CacheInfo", "cache_key", "default_cache_dir", "fit_from_file", "load_or_fit"]

logger = logging.getLogger(__name__)

Progress = Callable[[tuple[str, str, str, str], int, int], None]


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
    """

    path: Path | None
    hit: bool
    seconds: float
    reason: str = ""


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
        "schema": SCHEMA_VERSION,
        "package": __version__,
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def fit_from_file(
    path: str | Path | None, config: Config | None = None, *, progress: Progress | None = None
) -> tuple[PlacementModel, LoadReport]:
    """Load a CSV (``None``: the bundled data) and fit it. Returns the model and the load report."""
    config = config or Config()
    path = DEFAULT_DATA if path is None else Path(path)
    raw, digest = read_data_file(path)
    return _fit_bytes(raw, digest, str(path), config, progress)


def _fit_bytes(
    raw: bytes, digest: str, source: str, config: Config, progress: Progress | None = None
) -> tuple[PlacementModel, LoadReport]:
    from costmap_learning.model.fitting import fit_model  # sklearn is imported only when fitting

    demos, report = parse_demonstrations(raw, source, config.loader, minimum_sample_size=config.fit.minimum_sample_size)
    return fit_model(demos, config.fit, data_sha256=digest, source=source, progress=progress), report


def load_or_fit(
    path: str | Path | None,
    config: Config | None = None,
    *,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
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
    """
    start = time.perf_counter()
    config = config or Config()
    path = DEFAULT_DATA if path is None else Path(path)
    raw, digest = read_data_file(path)
    if not use_cache:
        model, _ = _fit_bytes(raw, digest, str(path), config)
        return model, CacheInfo(None, False, time.perf_counter() - start, "cache disabled")
    entry = Path(cache_dir or default_cache_dir()) / f"{cache_key(digest, config)[:40]}.model.json"
    reason = "no cache entry"
    if entry.exists():
        try:
            model = load_model(entry)
            if model.data_sha256 == digest and model.fit_config.fingerprint() == config.fit.fingerprint():
                logger.info("loaded cached model %s", entry)
                return model, CacheInfo(entry, True, time.perf_counter() - start)
            reason = "cache entry belongs to other data or parameters"
        except ModelFileError as exc:
            reason = f"cache entry refused: {exc}"
        logger.warning("%s; refitting", reason)
    model, _ = _fit_bytes(raw, digest, str(path), config)
    try:
        save_model(model, entry)
    except OSError as exc:
        logger.warning("cannot write model cache %s: %s", entry, exc)
        return model, CacheInfo(None, False, time.perf_counter() - start, f"cache not writable: {exc}")
    return model, CacheInfo(entry, False, time.perf_counter() - start, reason)
