"""Where the HTTP app's models come from: a CSV, a saved model or a demonstration store, fitted per method on demand.

:class:`ModelSource` is what :func:`costmap_learning.adapters.http.app.create_app` is given, so tests can hand
the app a source over an already fitted model (:meth:`ModelSource.from_model`). It holds no query logic: it
returns a :class:`~costmap_learning.query.Placements` per fitting method, fitting (through the model cache)
the first time a method is asked for; with a store it serves each method through a live model
(:mod:`costmap_learning.model.live`) that refits in the background as demonstrations are added.

With configured tables (``[tables.NAME]``, issue 11 §2) the models are learned in those tables' frames (the
model cache does that for CSVs; a store is read through :class:`~costmap_learning.query.table_frame.
TableFrameSource`) and every answer is served in the map frame for the table's configured pose
(:func:`~costmap_learning.query.table_frame.map_placements`), as the CLI and the ROS node serve them.
"""

from __future__ import annotations

import dataclasses
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from costmap_learning.config import FIT_METHODS, Config
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import ConfigError, QueryError, clip, did_you_mean
from costmap_learning.model.cache import Progress
from costmap_learning.model.records import PlacementModel
from costmap_learning.objects import ObjectCatalogue
from costmap_learning.query import Placements, Vocabulary
from costmap_learning.query.table_frame import TableFramePlacements, TableFrameSource, map_placements

if TYPE_CHECKING:
    from costmap_learning.model.live import LiveModel

__all__ = ["ModelSource", "Served", "known_methods"]

Served = Placements | TableFramePlacements
"""What a method is served by: the model's query API, in the map frame for the configured tables."""

Fitter = Callable[[Config, "Progress | None"], PlacementModel]
LiveFactory = Callable[[Config, "Progress | None", Callable[[PlacementModel], Served]], "LiveModel[Served]"]


def known_methods(config: Config) -> tuple[str, ...]:
    """The fitting methods (:data:`~costmap_learning.config.FIT_METHODS`), the config's own method first."""
    return (config.fit.method, *(m for m in FIT_METHODS if m != config.fit.method))


def _with_method(config: Config, method: str) -> Config:
    if method == config.fit.method:
        return config
    return dataclasses.replace(config, fit=dataclasses.replace(config.fit, method=method))


def _versioned(model: PlacementModel, version: int) -> PlacementModel:
    return dataclasses.replace(model, version=version)


def _bundled_truth() -> Mapping[tuple[Any, str], int]:
    """The generator's true component counts of the bundled data (its default configuration)."""
    from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations

    return generate_demonstrations(GeneratorConfig()).true_components()


class ModelSource:
    """The served models, one per fitting method, and the demonstrations they were fitted on.

    Parameters
    ----------
    fit : callable (Config, progress) -> PlacementModel
        Fits (or loads from the cache) the model for a config; called once per method, on first use, with
        :attr:`progress` (a fit progress callback, or None).
    config : Config
        The server's config; its ``[fit] method`` is the default method.
    methods : sequence of str, optional
        The methods that may be asked for (default: :func:`known_methods`); the config's method must be one.
    demonstrations : callable () -> Demonstrations, optional
        The demonstrations, for ``/api/evaluate``; None when the source is a saved model.
    store : DemonstrationStore, optional
        Where ``/api/demonstrations`` adds rows; after an add, every fitted method is refitted from it.
    lenient_names : bool
        As :class:`~costmap_learning.query.Placements`.
    truth : callable () -> mapping, optional
        The true component count per (group, type), for ``evaluate``'s k recovery (generated data only).
    live : callable (Config, progress, build) -> LiveModel, optional
        With a store: makes and starts the :class:`~costmap_learning.model.live.LiveModel` of one method,
        which then serves it (refitting in a worker process as rows arrive, swapping atomically); ``fit``
        is not used.
    source_name : str
        Where the demonstrations come from (a CSV path, a store URL), reported by ``/api/evaluate``.

    Raises
    ------
    ConfigError
        When ``methods`` leaves out the config's own method (the one a request without a method gets).

    Notes
    -----
    Every method's model is fitted once; later requests share its :class:`Placements`, which is safe to
    share between threads. With a store, each method's live model swaps in a whole new snapshot after a
    refit, so a request answers from one model, never a mixture; each swap increases its version by one.
    """

    def __init__(
        self,
        fit: Fitter | None,
        config: Config | None = None,
        *,
        methods: Sequence[str] | None = None,
        demonstrations: Callable[[], Demonstrations] | None = None,
        store: Any = None,
        lenient_names: bool = False,
        truth: Callable[[], Mapping[tuple[Any, str], int]] | None = None,
        live: LiveFactory | None = None,
        source_name: str = "",
    ) -> None:
        self.config: Config = config or Config()
        self.default_method: str = self.config.fit.method
        self.methods: tuple[str, ...] = tuple(methods) if methods else known_methods(self.config)
        if self.default_method not in self.methods:
            raise ConfigError(
                f"the default method {self.default_method!r} (the config's [fit] method) is not one of the served "
                f"methods {list(self.methods)}: serve it too, or make one of them the config's method"
            )
        self.store: Any = store
        self.catalogue: ObjectCatalogue = self.config.catalogue()
        self.vocabulary: Vocabulary | None = (
            Vocabulary.from_file(self.config.vocabulary) if self.config.vocabulary else None
        )
        self._fit = fit
        self.progress: Progress | None = None
        self._demonstrations = demonstrations
        self._lenient = lenient_names
        self.truth = truth
        self._live = live
        self._lock = threading.Lock()
        self._served: Mapping[str, Served] = {}
        self._lives: Mapping[str, LiveModel[Served]] = {}
        self._version = 0
        self.evaluation: dict[str, Any] | None = None
        self.source_name: str = source_name
        """Where the demonstrations come from (a CSV path, "bundled", a store URL); ``evaluate``'s source."""
        self.load_summaries: list[str] = []
        """The loader's one-line summary of each CSV fit or cache load, in order (the CLI prints them)."""

    @classmethod
    def from_model(cls, model: PlacementModel, config: Config | None = None, **kwargs: Any) -> ModelSource:
        """A source that serves one fitted model (its own method only)."""
        config = _with_method(config or Config(), model.fit_config.method)
        kwargs.setdefault("methods", (model.fit_config.method,))
        return cls(lambda _config, _progress: model, config, **kwargs)

    @classmethod
    def from_csv(cls, path: Path | None, config: Config | None = None, **kwargs: Any) -> ModelSource:
        """A CSV (None: the bundled data), fitted per method through the model cache."""
        from costmap_learning.demonstrations.csv_loader import load_demonstrations
        from costmap_learning.model.cache import load_or_fit

        use_cache = kwargs.pop("use_cache", True)
        config = config or Config()
        summaries: list[str] = []

        def fit(cfg: Config, progress: Progress | None) -> PlacementModel:
            model, info = load_or_fit(path, cfg, use_cache=use_cache, progress=progress)
            if info.load_summary:
                summaries.append(info.load_summary)
            return model

        def demos() -> Demonstrations:
            return load_demonstrations(path, config.loader, minimum_sample_size=config.fit.minimum_sample_size)[0]

        if path is None:
            kwargs.setdefault("truth", _bundled_truth)
        kwargs.setdefault("source_name", str(path) if path is not None else "bundled demonstrations")
        source = cls(fit, config, demonstrations=demos, **kwargs)
        source.load_summaries = summaries
        return source

    @classmethod
    def from_store(cls, store: Any, config: Config | None = None, **kwargs: Any) -> ModelSource:
        """A demonstration store (``costmap_learning.store``), served live per method.

        Each method gets a :class:`~costmap_learning.model.live.LiveModel`, as the ROS node does: it resumes
        the last fully fitted model of the store from the cache directory (``live/``) or fits the store,
        then refits the groups that gained rows (after :meth:`add_rows`, and every ``poll_period`` seconds
        for other writers) in a worker process and swaps the new model in at once. ``use_cache=False``
        keeps no state on disk.
        """
        from costmap_learning.model.cache import default_cache_dir, seat_tables
        from costmap_learning.model.live import LiveModel, state_key

        use_cache = kwargs.pop("use_cache", True)
        poll_period = kwargs.pop("poll_period", 2.0)
        config = config or Config()
        url = str(store.url)
        store_id = url if "://" in url else str(Path(url).resolve())

        def live(cfg: Config, progress: Progress | None, build: Callable[[PlacementModel], Served]) -> Any:
            catalogue = cfg.catalogue()
            key = state_key(store_id, cfg.fit, catalogue)
            rows: Any = store
            poses = cfg.table_poses()
            if poses:  # every fit reads the rows in their tables' frames
                rows = TableFrameSource(store, poses)
            tables = cfg.tables_fingerprint()
            if tables:  # the saved state is that of these poses and tops
                key = f"{key[:32]}-{tables[:8]}"
            state = default_cache_dir() / "live" / key if use_cache else None
            model = LiveModel(
                rows,
                build,
                config=cfg.fit,
                store_id=store_id,
                state_dir=state,
                source=url,
                poll_period=poll_period,
                catalogue=catalogue,
                tables=seat_tables(cfg),  # the tops whose edges hold the seats, as the cache's fits
                table=cfg.table,
            )
            model.start(progress=progress)
            return model

        def demos() -> Demonstrations:
            snapshot = store.snapshot(minimum_sample_size=config.fit.minimum_sample_size)
            return snapshot.demonstrations  # type: ignore[no-any-return]

        kwargs.setdefault("source_name", re.sub(r"//[^/@]*@", "//", url))  # no password in a report
        return cls(None, config, demonstrations=demos, store=store, live=live, **kwargs)

    # -- serving ----------------------------------------------------------------------------------------

    @property
    def version(self) -> int:
        """The version of the default method's served model (0 before the first fit)."""
        live = self._lives.get(self.default_method)
        return live.current().version if live is not None else self._version

    def method(self, name: str | None) -> str:
        """The method a request means: its own, or the default.

        Raises
        ------
        QueryError
            When the name is not one of :attr:`methods`.
        """
        if name is None or not name.strip():
            return self.default_method
        wanted = name.strip()
        for m in self.methods:
            if m.casefold() == wanted.casefold():
                return m
        raise QueryError(
            f"unknown method {clip(wanted)}; known are {list(self.methods)}{did_you_mean(wanted, self.methods)}"
        )

    def placements(self, method: str | None = None) -> Served:
        """The query API over the model of ``method`` (default: the config's), fitted on first use.

        With configured tables (``[tables.NAME]``) it is a :class:`~costmap_learning.query.table_frame.
        TableFramePlacements`: placed objects and answers in the map frame, each table at its configured pose.
        """
        name = self.method(method)
        live = self._lives.get(name)
        if live is not None:
            return live.current().served
        served = self._served.get(name)
        if served is not None:
            return served
        with self._lock:
            config = _with_method(self.config, name)
            if self._live is not None:
                live = self._lives.get(name)
                if live is None:
                    live = self._live(config, self.progress, self._placements)
                    self._lives = {**self._lives, name: live}
                return live.current().served
            served = self._served.get(name)
            if served is None:
                if self._fit is None:
                    raise QueryError(f"this source cannot fit method {name!r}")
                fitted = self._fit(config, self.progress)
                # A saved model keeps its own version; a fresh fit is version 1.
                version = max(self._version, fitted.version, 1)
                served = self._placements(_versioned(fitted, version))
                self._served = {**self._served, name: served}
                self._version = version
            return served

    def _placements(self, model: PlacementModel) -> Served:
        placements = Placements(
            model,
            self.vocabulary,
            lenient_names=self._lenient,
            max_abs_coordinate=self.config.loader.max_abs_coordinate,
            catalogue=self.catalogue,
            tables=self.config.table_frames(),
        )
        return map_placements(placements, self.config) if self.config.tables else placements

    def demonstrations(self) -> Demonstrations | None:
        """The demonstrations the models are fitted on; None for a saved model."""
        return None if self._demonstrations is None else self._demonstrations()

    # -- writing ----------------------------------------------------------------------------------------

    def add_rows(self, rows: Sequence[Mapping[str, str]], *, episode: str | None, source: str) -> tuple[int, int]:
        """Add demonstration rows to the store (all or none); the live models then refit in the background.

        Returns
        -------
        added, revision : int
            As the store's ``add_rows`` returns them, once the rows are committed.

        Raises
        ------
        QueryError
            When the source has no store.
        DataFileError
            From the store, naming the bad row's index and field.
        """
        if self.store is None:
            raise QueryError("this server has no demonstration store; start it with --store URL to add demonstrations")
        result = self.store.add_rows(rows, source=source, episode=episode)
        if result.added:
            self.evaluation = None
            for live in self._lives.values():
                live.notify()
        return int(result.added), int(result.revision)

    def wait_for_refit(self, timeout: float = 60.0) -> bool:
        """Wait until every live method's model covers the store's current revision; True when they do."""
        if self.store is None:
            return True
        revision = int(self.store.revision())
        return all(live.wait_for_revision(revision, timeout).revision >= revision for live in self._lives.values())

    def close(self) -> None:
        """Stop the live models' refit threads and workers (the store stays open: its opener closes it)."""
        for live in self._lives.values():
            live.close()
