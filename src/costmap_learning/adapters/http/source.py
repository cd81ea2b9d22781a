"""Where the HTTP app's models come from: a CSV, a saved model or a demonstration store, fitted per method on demand.

:class:`ModelSource` is what :func:`costmap_learning.adapters.http.app.create_app` is given, so tests can hand
the app a source over an already fitted model (:meth:`ModelSource.from_model`). It holds no query logic: it
returns a :class:`~costmap_learning.query.Placements` per fitting method, fitting (through the model cache)
the first time a method is asked for, and, with a store, adds demonstrations and refits in a background
thread, swapping the served models atomically.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from costmap_learning.config import FIT_METHODS, Config
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import QueryError, clip, did_you_mean
from costmap_learning.model.cache import Progress
from costmap_learning.model.records import PlacementModel
from costmap_learning.objects import ObjectCatalogue
from costmap_learning.query import Placements, Vocabulary

__all__ = ["ModelSource", "known_methods"]

_log = logging.getLogger(__name__)

Fitter = Callable[[Config, "Progress | None"], PlacementModel]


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
        The methods that may be asked for (default: :func:`known_methods`).
    demonstrations : callable () -> Demonstrations, optional
        The demonstrations, for ``/api/evaluate``; None when the source is a saved model.
    store : DemonstrationStore, optional
        Where ``/api/demonstrations`` adds rows; after an add, every fitted method is refitted from it.
    lenient_names : bool
        As :class:`~costmap_learning.query.Placements`.
    truth : callable () -> mapping, optional
        The true component count per (group, type), for ``evaluate``'s k recovery (generated data only).

    Notes
    -----
    Every method's model is fitted once; later requests share its :class:`Placements`, which is safe to
    share between threads. A refit builds new models aside and swaps the whole mapping at once, so a
    request answers from either the old models or the new ones, never a mixture. Each swap increases the
    model version by one.
    """

    def __init__(
        self,
        fit: Fitter,
        config: Config | None = None,
        *,
        methods: Sequence[str] | None = None,
        demonstrations: Callable[[], Demonstrations] | None = None,
        store: Any = None,
        lenient_names: bool = False,
        truth: Callable[[], Mapping[tuple[Any, str], int]] | None = None,
    ) -> None:
        self.config: Config = config or Config()
        self.default_method: str = self.config.fit.method
        self.methods: tuple[str, ...] = tuple(methods) if methods else known_methods(self.config)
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
        self._lock = threading.Lock()
        self._served: Mapping[str, Placements] = {}
        self._version = 0
        self._refit_lock = threading.Lock()
        self._refit_wanted = threading.Event()
        self._refit_thread: threading.Thread | None = None
        self.evaluation: dict[str, Any] | None = None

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

        def fit(cfg: Config, progress: Progress | None) -> PlacementModel:
            model, info = load_or_fit(path, cfg, use_cache=use_cache, progress=progress)
            if info.load_summary:
                _log.info("%s", info.load_summary)
            return model

        def demos() -> Demonstrations:
            return load_demonstrations(path, config.loader, minimum_sample_size=config.fit.minimum_sample_size)[0]

        if path is None:
            kwargs.setdefault("truth", _bundled_truth)
        return cls(fit, config, demonstrations=demos, **kwargs)

    @classmethod
    def from_store(cls, store: Any, config: Config | None = None, **kwargs: Any) -> ModelSource:
        """A demonstration store (``costmap_learning.store``), fitted per method through the model cache.

        The cache key is the store's content version, and the rows and their version are read together.
        """
        from costmap_learning.model.cache import load_or_fit_store

        use_cache = kwargs.pop("use_cache", True)
        config = config or Config()

        def fit(cfg: Config, progress: Progress | None) -> PlacementModel:
            model, info = load_or_fit_store(store, cfg, use_cache=use_cache, progress=progress)
            if info.load_summary:
                _log.info("%s", info.load_summary)
            return model

        def demos() -> Demonstrations:
            snapshot = store.snapshot(minimum_sample_size=config.fit.minimum_sample_size)
            return snapshot.demonstrations  # type: ignore[no-any-return]

        return cls(fit, config, demonstrations=demos, store=store, **kwargs)

    # -- serving ----------------------------------------------------------------------------------------

    @property
    def version(self) -> int:
        """The version of the served models (0 before the first fit)."""
        return self._version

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

    def placements(self, method: str | None = None) -> Placements:
        """The query API over the model of ``method`` (default: the config's), fitted on first use."""
        name = self.method(method)
        served = self._served.get(name)
        if served is not None:
            return served
        with self._lock:
            served = self._served.get(name)
            if served is None:
                fitted = self._fit(_with_method(self.config, name), self.progress)
                # A saved model keeps its own version; a fresh fit is version 1.
                version = max(self._version, fitted.version, 1)
                model = _versioned(fitted, version)
                served = self._placements(model)
                self._served = {**self._served, name: served}
                self._version = version
            return served

    def _placements(self, model: PlacementModel) -> Placements:
        return Placements(
            model,
            self.vocabulary,
            lenient_names=self._lenient,
            max_abs_coordinate=self.config.loader.max_abs_coordinate,
        )

    def demonstrations(self) -> Demonstrations | None:
        """The demonstrations the models are fitted on; None for a saved model."""
        return None if self._demonstrations is None else self._demonstrations()

    # -- writing ----------------------------------------------------------------------------------------

    def add_rows(self, rows: Sequence[Mapping[str, str]], *, episode: str | None, source: str) -> tuple[int, int]:
        """Add demonstration rows to the store (all or none), then refit in the background.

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
            self.request_refit()
        return int(result.added), int(result.revision)

    def request_refit(self) -> None:
        """Refit every method served so far, in one background thread; requests in the meantime coalesce."""
        self._refit_wanted.set()
        with self._refit_lock:
            if self._refit_thread is None or not self._refit_thread.is_alive():
                self._refit_thread = threading.Thread(target=self._refit_loop, name="costmap-refit", daemon=True)
                self._refit_thread.start()

    def wait_for_refit(self, timeout: float | None = None) -> bool:
        """Wait until no refit is pending or running; True when none is."""
        thread = self._refit_thread
        if thread is not None:
            thread.join(timeout)
            return not thread.is_alive()
        return True

    def _refit_loop(self) -> None:
        while self._refit_wanted.is_set():
            self._refit_wanted.clear()
            methods = list(self._served) or [self.default_method]
            try:
                models = {m: self._fit(_with_method(self.config, m), None) for m in methods}
            except Exception:  # a refit must never stop the server; the old models keep answering
                _log.exception("refit after new demonstrations failed; still serving model version %d", self._version)
                continue
            with self._lock:
                version = self._version + 1
                self._served = {m: self._placements(_versioned(model, version)) for m, model in models.items()}
                self._version = version
            _log.info("refitted %s from the store; serving model version %d", ", ".join(methods), version)
