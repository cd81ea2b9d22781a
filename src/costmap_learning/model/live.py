"""Learning while serving (issue 12 section 2): refit the groups that gained demonstrations, swap atomically.

A :class:`LiveModel` serves one *snapshot* at a time: a fitted :class:`PlacementModel`, the object that
answers queries from it (built once per model by a ``build`` function, e.g. ``Placements``), its version
and the store revision it covers. Queries take :meth:`LiveModel.current` once and answer from that
snapshot alone, so an answer always comes from one whole model. A background thread watches the
demonstration store (woken by :meth:`LiveModel.notify` after an add, and polling every ``poll_period``
seconds for other writers), refits only the groups that changed since the served revision, builds the
new snapshot completely and only then swaps it in under a lock. While it refits, queries go on answering
from the previous snapshot.

The refit runs in a worker process by default (``processes=True``): fitting holds the interpreter lock for
long stretches, which would otherwise stall the queries of the serving process. The worker runs at a lower
CPU priority (``worker_nice``, 10 by default), so on a busy machine the serving process gets the CPU first;
it reads the rows itself (``opener``), fits, and also writes the new model file into the state directory,
so the serving process only merges the few refitted groups into its model, builds what answers from it and
swaps one reference. The worker is one process spoken to over a pipe (:class:`_Worker`), one job at a
time: no queue feeder or manager threads that a dead worker could leave blocked.

**What is refitted.** A group's destination and storage costmaps depend only on its own rows, but an item's
symbolic storage location is the most frequent ``from-location`` of its type over the whole *kitchen*
(:func:`~costmap_learning.model.fitting.storage_locations`). So :func:`refit` reads every row of the
kitchens that changed, fits the changed groups anew, and updates the storage locations of the other groups
of those kitchens. The result equals a fit of the whole store (``same_as``), which the tests check.

**Versions.** Every snapshot the live model swaps in gets the next version (:attr:`PlacementModel.version`),
starting after the version of the state it resumed from. Versions only grow within one state directory.

**Crash safety.** After each swap, the model is saved into ``state_dir`` atomically (a temporary file, then
``os.replace``) and then a small manifest naming it, its version and its revision is replaced the same
way; a model file is deleted only once no manifest names it. A process killed at any moment leaves the
previous manifest or the new one, each naming a whole model. On start, a live model whose manifest is
valid for the same store and fit parameters serves that model at once and then refits the groups that
changed after its revision; otherwise it fits the whole store. Acknowledged demonstrations are the store's
to keep (it returns from an add only after the commit); nothing here holds rows that the store does not.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.errors import CostmapLearningError, DataFileError, ModelFileError
from costmap_learning.model.persistence import LazyGroups, load_model, save_model
from costmap_learning.model.records import Group, Item, PlacementModel
from costmap_learning.model.signing import FROM_ENVIRONMENT, ModelKey, resolve_key
from costmap_learning.objects import ObjectCatalogue

__all__ = [
    "MANIFEST",
    "DemonstrationSource",
    "LiveModel",
    "Snapshot",
    "fit_changed",
    "fit_groups",
    "kitchen_groups",
    "merge",
    "refit",
    "state_key",
]

logger = logging.getLogger(__name__)

T = TypeVar("T")

MANIFEST = "manifest.json"
"""Name of the manifest in a live model's state directory."""

_FORMAT = "costmap_learning.live"
_SCHEMA = 1


class DemonstrationSource(Protocol):
    """What a live model needs of a demonstration store (a subset of ``costmap_learning.store``'s contract)."""

    def load(self, groups: Iterable[GroupKey] | None = None) -> Demonstrations:
        """The rows of the given groups (all groups when None)."""
        ...

    def revision(self) -> int:
        """The store's revision; it grows with every commit that adds rows."""
        ...

    def content_version(self) -> str:
        """A string that changes exactly when the content changes."""
        ...

    def groups_changed_since(self, revision: int) -> set[GroupKey]:
        """The groups that gained rows in commits after ``revision``."""
        ...


@dataclass(frozen=True, eq=False)
class Snapshot(Generic[T]):
    """One served state: a model, what answers from it, and where it stands.

    Attributes
    ----------
    model : PlacementModel
        The fitted model; ``model.version`` equals ``version``.
    served : T
        What ``build(model)`` returned, e.g. a ``Placements``.
    version : int
        The model's version.
    revision : int
        Every row the store committed up to this revision is in the model.
    fitted_groups : tuple of GroupKey
        The groups fitted for this snapshot (all of them for a full fit, none when resumed from disk).
    seconds : float
        Time it took to load or fit this snapshot's model.
    """

    model: PlacementModel
    served: T
    version: int
    revision: int
    fitted_groups: tuple[GroupKey, ...] = ()
    seconds: float = 0.0


# -- the pure part: which groups, and one refit ---------------------------------------------------------------


def kitchen_groups(all_groups: Iterable[GroupKey], changed: Collection[GroupKey]) -> list[GroupKey]:
    """The groups of ``all_groups`` (and of ``changed``) in a kitchen that one of ``changed`` belongs to, sorted."""
    kitchens = {key[0] for key in changed}
    return sorted({key for key in all_groups if key[0] in kitchens} | set(changed))


def fit_groups(
    demos: Demonstrations,
    config: FitConfig,
    catalogue: ObjectCatalogue | None = None,
    tables: Mapping[str, TableRect] | None = None,
    table: TableRect | None = None,
) -> dict[GroupKey, Group]:
    """Fit every group of ``demos`` in this process (one worker); groups that qualify for no type are left out.

    The groups' storage locations are those of ``demos`` alone; :func:`refit` replaces them with the
    kitchen's. Runs in the live model's worker process. ``catalogue`` is the object catalogue of the fit
    (the config's vocabulary file); the defaults when omitted. ``tables`` and ``table`` are the tops whose
    edges hold the seats, as :func:`~costmap_learning.model.fitting.fit_model` takes them.
    """
    from costmap_learning.model.fitting import fit_model  # sklearn is imported only when fitting

    if demos.n_rows == 0:
        return {}
    try:
        fitted = fit_model(
            demos, dataclasses.replace(config, n_jobs=1), catalogue=catalogue, tables=tables, table=table
        )
    except DataFileError:  # no group has a type with minimum_sample_size rows
        return {}
    return dict(fitted.groups)


def _exit_with(parent: int, period: float = 0.5) -> None:
    """In the worker: end this process soon after the process ``parent`` is gone (even after a kill -9).

    The worker is a child of the forkserver, not of ``parent``; its pipe would tell it only when it next
    reads, and a worker in the middle of a fit does not read.
    """

    def watch() -> None:
        while True:
            time.sleep(period)
            try:
                os.kill(parent, 0)
            except ProcessLookupError:
                os._exit(0)
            except PermissionError:  # the PID was reused by someone else's process
                os._exit(0)

    threading.Thread(target=watch, name="costmap-learning-parent-watch", daemon=True).start()


class WorkerDied(CostmapLearningError):
    """The refit worker process ended (killed, e.g. by the kernel for memory) before it answered."""


def _serve_jobs(conn: multiprocessing.connection.Connection, parent: int, nice: int) -> None:
    """The worker process's loop: ``(function, args)`` in, ``(True, result)`` or ``(False, error)`` out."""
    _exit_with(parent)
    if nice:
        try:
            os.nice(nice)
        except OSError:  # not allowed here: run at the parent's priority
            pass
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):  # the serving process closed the pipe, or is gone
            return
        if job is None:
            return
        function, args = job
        try:
            reply: tuple[bool, Any] = (True, function(*args))
        except Exception as exc:  # sent back and raised in the serving process
            reply = (False, exc)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception as exc:  # the result or the error does not pickle
            conn.send((False, CostmapLearningError(f"{type(exc).__name__}: {exc}")))


class _Worker:
    """One refit worker process, spoken to over a pipe: one job at a time, sent and answered in the caller.

    There is no queue feeder thread and no manager thread (concurrent.futures' ProcessPoolExecutor has both:
    a worker killed while the feeder wrote a job left the feeder blocked on a pipe that only the serving
    process still read, and the interpreter's exit joined it forever). A send to a dead worker fails at
    once (this process holds no copy of the worker's end), and :meth:`call` waits on the worker's exit as
    well as on its answer.
    """

    def __init__(self, nice: int) -> None:
        context: Any = multiprocessing.get_context(
            "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        )
        self._conn, child = context.Pipe(duplex=True)
        self.process = context.Process(
            target=_serve_jobs, args=(child, os.getpid(), nice), name="costmap-learning-refit", daemon=True
        )
        self.process.start()
        child.close()  # only the worker holds its end: its death is an EOF here, not a hang
        self._lock = threading.Lock()

    def call(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)`` in the worker; its exception is raised here. Raises WorkerDied if it ends."""
        with self._lock:
            try:
                self._conn.send((function, args))
                ready = multiprocessing.connection.wait([self._conn, self.process.sentinel])
                if self._conn not in ready:
                    raise EOFError
                ok, value = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise WorkerDied(
                    f"the refit worker process ended (exit code {self.process.exitcode}) before it answered"
                ) from exc
        if not ok:
            raise value
        return value

    def stop(self, timeout: float = 5.0) -> None:
        """End the worker now (a fit under way is abandoned), wait for it, close the pipe."""
        if self.process.is_alive():
            self.process.terminate()
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout)
        self._conn.close()


def _with_storage(group: Group, storage: Mapping[tuple[str, str], str]) -> Group:
    """``group`` with each item's storage location taken from ``storage`` (by kitchen and type)."""
    items: dict[str, Item] = {}
    changed = False
    for otype, item in group.items.items():
        location = storage.get((group.key[0], otype), item.storage_location)
        if location != item.storage_location:
            item = dataclasses.replace(item, storage_location=location)
            changed = True
        items[otype] = item
    return dataclasses.replace(group, items=items) if changed else group


def fit_changed(
    demos: Demonstrations,
    changed: Collection[GroupKey],
    config: FitConfig,
    fit: Callable[[Demonstrations, FitConfig], Mapping[GroupKey, Group]] = fit_groups,
) -> tuple[dict[GroupKey, Group], dict[tuple[str, str], str]]:
    """Fit the ``changed`` groups' rows of ``demos``; also the storage locations of every kitchen in ``demos``."""
    from costmap_learning.model.fitting import storage_locations

    changed = set(changed)
    keys = np.array(["\x1f".join(k) for k in zip(demos.kitchen, demos.human, demos.table, demos.context, strict=True)])
    wanted = np.isin(keys, ["\x1f".join(k) for k in changed]) if keys.size else np.zeros(0, dtype=bool)
    fitted = dict(fit(demos.select(wanted), config)) if changed else {}
    return fitted, (storage_locations(demos) if demos.n_rows else {})


def merge(
    model: PlacementModel,
    fitted: Mapping[GroupKey, Group],
    storage: Mapping[tuple[str, str], str],
    changed: Collection[GroupKey],
    *,
    version: int,
    data_sha256: str | None = None,
    source: str | None = None,
) -> PlacementModel:
    """``model`` with the ``changed`` groups replaced by ``fitted`` and their kitchens' storage locations updated.

    Groups of other kitchens are not touched: of a lazily loaded model (:class:`LazyGroups`) they stay
    undecoded, so merging a refit of a few groups into a model of thousands decodes only their kitchens.
    """
    changed = set(changed)
    kitchens = {key[0] for key in changed}
    keys = sorted(set(model.groups) - changed | set(fitted))
    updates: dict[GroupKey, Group] = {}
    for key in keys:
        if key in fitted or key[0] in kitchens:
            group = fitted[key] if key in fitted else model.groups[key]
            updates[key] = _with_storage(group, storage) if key[0] in kitchens else group
    groups: Mapping[GroupKey, Group]
    if isinstance(model.groups, LazyGroups):
        groups = model.groups.replaced(updates, removed=changed - set(fitted))
    else:
        groups = {key: updates[key] if key in updates else model.groups[key] for key in keys}
    return PlacementModel(
        groups=groups,
        fit_config=model.fit_config,
        data_sha256=model.data_sha256 if data_sha256 is None else data_sha256,
        source=model.source if source is None else source,
        version=version,
    )


def refit(
    model: PlacementModel,
    demos: Demonstrations,
    changed: Collection[GroupKey],
    *,
    version: int,
    data_sha256: str | None = None,
    source: str | None = None,
    fit: Callable[[Demonstrations, FitConfig], Mapping[GroupKey, Group]] = fit_groups,
) -> PlacementModel:
    """The model after refitting the ``changed`` groups from ``demos``; the other groups are kept.

    :func:`fit_changed` then :func:`merge`.

    Parameters
    ----------
    model : PlacementModel
        The model served so far.
    demos : Demonstrations
        Every row of every group in the kitchens of ``changed`` (see :func:`kitchen_groups`); more rows do no
        harm, fewer give wrong storage locations.
    changed : collection of GroupKey
        The groups that gained rows.
    version : int
        The new model's version.
    data_sha256, source : str, optional
        Recorded in the new model; default the old model's.
    fit : callable
        ``fit(rows of the changed groups, fit config) -> {key: Group}``; default :func:`fit_groups`.

    Returns
    -------
    PlacementModel
        Equal (``same_as``) to a fit of all the rows, when ``model`` was one of the rows it had.
    """
    fitted, storage = fit_changed(demos, changed, model.fit_config, fit)
    return merge(model, fitted, storage, changed, version=version, data_sha256=data_sha256, source=source)


_WORKER_STORE: list[DemonstrationSource] = []
"""The store a refit worker process opened (once) with the live model's ``opener``."""


@dataclass(frozen=True)
class _SaveJob:
    """What the worker needs to write the refitted model: the served model's file, the new file's name, labels."""

    state_dir: str
    base_file: str
    new_file: str
    version: int
    data_sha256: str
    source: str
    key: bytes | None


def _refit_job(
    rows: Demonstrations | Callable[[], DemonstrationSource],
    changed: Collection[GroupKey],
    model_keys: Collection[GroupKey],
    config: FitConfig,
    catalogue: ObjectCatalogue | None,
    save: _SaveJob | None,
    tables: Mapping[str, TableRect] | None = None,
    table: TableRect | None = None,
) -> tuple[dict[GroupKey, Group], dict[tuple[str, str], str], str]:
    """In the worker process: fit the changed groups; also write the merged model file when ``save`` says so.

    ``rows`` is either the kitchens' rows, or a store ``opener``: then the rows are read from the worker's
    own store connection (opened once). The model file is the served one (``save.base_file``, decoded
    lazily) with the refitted groups merged in, as :func:`merge` makes it in the serving process too.

    Returns
    -------
    tuple
        The fitted groups, the kitchens' storage locations, and "" when the file was written, else why not.
    """
    if isinstance(rows, Demonstrations):
        demos = rows
    else:
        if not _WORKER_STORE:
            _WORKER_STORE.append(rows())
        store = _WORKER_STORE[0]
        demos = store.load(kitchen_groups(store.groups_changed_since(0) | set(model_keys), changed))
    fit = functools.partial(fit_groups, catalogue=catalogue, tables=tables, table=table)
    fitted, storage = fit_changed(demos, changed, config, fit)
    if save is None:
        return fitted, storage, "not asked to save"
    try:
        state_dir = Path(save.state_dir)
        base = load_model(state_dir / save.base_file, key=save.key)
        model = merge(
            base, fitted, storage, changed, version=save.version, data_sha256=save.data_sha256, source=save.source
        )
        save_model(model, state_dir / save.new_file, key=save.key)
    except (OSError, CostmapLearningError) as exc:
        return fitted, storage, str(exc)
    return fitted, storage, ""


def state_key(store_id: str, config: FitConfig, catalogue: ObjectCatalogue | None = None) -> str:
    """The name of the state directory of a store (its URL), fit parameters and object catalogue."""
    parts = [store_id, config.fingerprint()]
    if catalogue is not None:
        parts.append(catalogue.fingerprint())
    return hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:24]


# -- saved state ------------------------------------------------------------------------------------------------


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class _Manifest:
    version: int
    revision: int
    model_file: str
    store: str
    fit: str
    content_version: str = ""  # the store's content version at ``revision`` ("" in older manifests: not checked)

    def to_json(self) -> bytes:
        return json.dumps({"format": _FORMAT, "schema_version": _SCHEMA, **dataclasses.asdict(self)}).encode()

    @classmethod
    def read(cls, path: Path) -> _Manifest | None:
        """The manifest at ``path``; None when there is none. A broken one raises ModelFileError."""
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise ModelFileError(f"cannot read the live model manifest {path}: {exc.strerror or exc}") from exc
        try:
            data = json.loads(raw)
            if data.get("format") != _FORMAT or data.get("schema_version") != _SCHEMA:
                raise ValueError("not a live model manifest of this schema")
            manifest = cls(
                version=data["version"],
                revision=data["revision"],
                model_file=data["model_file"],
                store=data["store"],
                fit=data["fit"],
                content_version=data.get("content_version", ""),
            )
            ints = (manifest.version, manifest.revision)
            if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in ints):
                raise ValueError("version and revision must be non-negative integers")
            if not isinstance(manifest.content_version, str):
                raise ValueError("content_version must be a string")
            if not isinstance(manifest.model_file, str) or Path(manifest.model_file).name != manifest.model_file:
                raise ValueError("model_file must be a file name")
        except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
            raise ModelFileError(f"live model manifest {path} is malformed ({exc})") from exc
        return manifest


# -- the live model -------------------------------------------------------------------------------------------


class LiveModel(Generic[T]):
    """The served model of a demonstration store, refitted in the background and swapped atomically.

    Parameters
    ----------
    store : DemonstrationSource
        The demonstrations; the live model only reads it.
    build : callable
        ``build(model) -> T``, what answers queries (e.g. ``Placements``); called once per snapshot, before
        the swap.
    config : FitConfig
        Fit parameters of a full fit (a resumed model must have been fitted with the same).
    store_id : str
        Names the store (its URL) in the state directory's manifest.
    state_dir : path, optional
        Where the last fully fitted model is kept across restarts; None keeps nothing.
    source : str
        Recorded as the model's ``source``.
    poll_period : float
        Seconds between looks at the store's revision, for rows added by other writers; 0 looks only when
        :meth:`notify` is called.
    processes : bool
        Refit in a worker process (default) rather than in the background thread itself.
    on_swap : callable, optional
        Called with each new snapshot right after it is swapped in (in the refit thread).
    key : bytes, None or FROM_ENVIRONMENT
        Signing key of the saved models.
    opener : callable, optional
        A picklable ``opener() -> store`` (e.g. ``functools.partial(open_store, url)``). With it, the worker
        process reads the rows itself, so the serving process spends no time loading them; without it the
        rows are read here and sent to the worker.
    catalogue : ObjectCatalogue, optional
        The object catalogue of every fit (the config's vocabulary file); the defaults when omitted.
    tables, table : optional
        The tops whose edges hold the seats of every fit, as :func:`~costmap_learning.model.fitting.fit_model`
        takes them (:func:`~costmap_learning.model.cache.seat_tables` and the config's ``[table]``).
    worker_nice : int
        How much lower than this process's the worker process's CPU priority is (``os.nice``; 0 keeps it).
        The default, 10, leaves the worker about a tenth of a CPU's share when it competes with the serving
        process, so that queries during a refit are answered about as fast as without one.
    """

    def __init__(
        self,
        store: DemonstrationSource,
        build: Callable[[PlacementModel], T],
        *,
        config: FitConfig,
        store_id: str,
        state_dir: str | Path | None = None,
        source: str = "",
        poll_period: float = 2.0,
        processes: bool = True,
        on_swap: Callable[[Snapshot[T]], None] | None = None,
        key: ModelKey = FROM_ENVIRONMENT,
        opener: Callable[[], DemonstrationSource] | None = None,
        catalogue: ObjectCatalogue | None = None,
        worker_nice: int = 10,
        tables: Mapping[str, TableRect] | None = None,
        table: TableRect | None = None,
    ) -> None:
        self.store = store
        self.tables = None if tables is None else dict(tables)
        self.table = table
        self.worker_nice = worker_nice
        self.catalogue = catalogue
        self.opener = opener
        self.build = build
        self.config = config
        self.store_id = store_id
        self.state_dir = None if state_dir is None else Path(state_dir)
        self.source = source or store_id
        self.poll_period = poll_period
        self.processes = processes
        self.on_swap = on_swap
        self.key = key
        self._lock = threading.Lock()
        self._snapshot: Snapshot[T] | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._swapped = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._worker: _Worker | None = None
        self._busy = False
        self._failures = 0
        self._saved_files: list[str] = []
        self._next_version = 1
        self.last_error: str | None = None

    # -- reading ----------------------------------------------------------------------------------------------

    def current(self) -> Snapshot[T]:
        """The snapshot being served; take it once per query and answer from it alone."""
        snapshot = self._snapshot
        if snapshot is None:
            raise CostmapLearningError("the live model has not been started; call start() first")
        return snapshot

    @property
    def refitting(self) -> bool:
        """True while a refit runs, or when the store has rows the served model does not cover yet."""
        return self._busy or self._wake.is_set()

    def wait_for_revision(self, revision: int, timeout: float) -> Snapshot[T]:
        """Wait until the served snapshot covers ``revision`` (or ``timeout`` seconds pass); returns the current one."""
        deadline = time.monotonic() + timeout
        with self._swapped:
            while self._snapshot is not None and self._snapshot.revision < revision:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._swapped.wait(left)
        return self.current()

    # -- starting and stopping ------------------------------------------------------------------------------

    def start(self, *, background: bool = True, progress: Any = None) -> Snapshot[T]:
        """Serve the saved state if valid (else fit the whole store), then start the refit thread.

        Parameters
        ----------
        background : bool
            Start the refit thread (False: later with :meth:`start_background`, or refit only through
            :meth:`refit_once`).
        progress : callable, optional
            Progress callback of a full fit (group key, done, total).

        Returns
        -------
        Snapshot
            The first snapshot served.
        """
        snapshot = self._resume()
        if snapshot is None:
            snapshot = self._full_fit(progress)
        self._install(snapshot)
        if background:
            self.start_background()
        return snapshot

    def start_background(self) -> None:
        """Start the refit thread (and its worker process); it refits at once if the store is ahead."""
        if self._thread is not None:
            return
        if self.processes:
            self._worker = _Worker(self.worker_nice)
        self._thread = threading.Thread(target=self._run, name="costmap-learning-refit", daemon=True)
        self._thread.start()
        if self.store.revision() > self.current().revision:
            self.notify()

    def _in_worker(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)`` in the worker process; a worker that died (e.g. killed for memory) is replaced."""
        assert self._worker is not None
        try:
            return self._worker.call(function, *args)
        except WorkerDied:
            if self._stop.is_set():
                raise
            logger.warning("the refit worker process died; starting a new one for the next refit")
            self._worker.stop()
            self._worker = _Worker(self.worker_nice)
            raise

    def close(self) -> None:
        """Stop the refit thread and its worker; a refit under way is abandoned (the served model stays)."""
        self._stop.set()
        self._wake.set()
        worker = self._worker
        if worker is not None:
            worker.stop()  # a fit under way holds nothing worth keeping: the worker ends now
        if self._thread is not None:
            self._thread.join(timeout=30.0)
        if self._worker is not None and self._worker is not worker:  # replaced meanwhile
            self._worker.stop()

    def notify(self) -> None:
        """Tell the refit thread the store may have changed (e.g. right after an add)."""
        self._wake.set()

    # -- internals --------------------------------------------------------------------------------------------

    def _resume(self) -> Snapshot[T] | None:
        """The saved state, when it belongs to this store and fit and its revision is not ahead of the store."""
        if self.state_dir is None:
            return None
        start = time.perf_counter()
        try:
            manifest = _Manifest.read(self.state_dir / MANIFEST)
            if manifest is None:
                return None
            self._next_version = manifest.version + 1  # versions keep growing, also after a fresh fit
            why = ""
            if manifest.store != self.store_id or manifest.fit != self.config.fingerprint():
                why = "it belongs to another store or other fit parameters"
            elif manifest.revision > self.store.revision():
                why = f"its revision {manifest.revision} is ahead of the store's {self.store.revision()}"
            elif manifest.content_version and manifest.content_version != self._content_version_at(manifest.revision):
                why = (
                    f"the store's content up to revision {manifest.revision} is not what the model was fitted "
                    "from (the store was replaced)"
                )
            if why:
                logger.warning("not resuming the saved live model in %s: %s; fitting anew", self.state_dir, why)
                return None
            model = load_model(self.state_dir / manifest.model_file, key=self.key)
        except ModelFileError as exc:
            logger.warning("not resuming the saved live model: %s; fitting the whole store anew", exc)
            return None
        model = dataclasses.replace(model, version=manifest.version)
        self._saved_files = [manifest.model_file]
        logger.info(
            "resumed the saved model version %d (store revision %d) from %s",
            manifest.version,
            manifest.revision,
            self.state_dir,
        )
        return Snapshot(model, self.build(model), manifest.version, manifest.revision, (), time.perf_counter() - start)

    def _full_fit(self, progress: Any) -> Snapshot[T]:
        from costmap_learning.model.fitting import fit_model

        start = time.perf_counter()
        revision = self.store.revision()  # before the load: every row up to it is in what load returns
        demos = self.store.load()
        version = self._next_version
        fitted = fit_model(
            demos,
            self.config,
            data_sha256=self.store.content_version(),
            source=self.source,
            progress=progress,
            catalogue=self.catalogue,
            tables=self.tables,
            table=self.table,
        )
        model = dataclasses.replace(fitted, version=version)
        snapshot = Snapshot(
            model, self.build(model), version, revision, tuple(model.groups), time.perf_counter() - start
        )
        self._save(snapshot)
        return snapshot

    def _install(self, snapshot: Snapshot[T]) -> None:
        with self._swapped:
            self._snapshot = snapshot
            self._swapped.notify_all()

    def _content_version_at(self, revision: int) -> str:
        """The store's content version at ``revision``; "" (not checked) for a store that cannot tell."""
        at = getattr(self.store, "content_version_at", None)
        return str(at(revision)) if callable(at) else ""

    def _save(self, snapshot: Snapshot[T], written: str | None = None) -> None:
        """Save the snapshot's model, then the manifest naming it, each atomically; then drop older files.

        ``written`` names a model file the worker has already written into the state directory (the
        snapshot's model, saved atomically): then only the manifest is written here.
        """
        if self.state_dir is None:
            return
        try:
            self.state_dir.mkdir(parents=True, exist_ok=True)
            name = written or self._new_file_name(snapshot.version)
            if written is None:
                save_model(snapshot.model, self.state_dir / name, key=self.key)
            manifest = _Manifest(
                snapshot.version,
                snapshot.revision,
                name,
                self.store_id,
                self.config.fingerprint(),
                self._content_version_at(snapshot.revision),
            )
            _write_atomically(self.state_dir / MANIFEST, manifest.to_json())
        except (OSError, CostmapLearningError) as exc:
            logger.warning("cannot save the live model version %d: %s", snapshot.version, exc)
            if written is not None:
                (self.state_dir / written).unlink(missing_ok=True)  # no manifest names it
            return
        for old in self._saved_files:
            if old != name:
                (self.state_dir / old).unlink(missing_ok=True)
        self._saved_files = [name]

    @staticmethod
    def _new_file_name(version: int) -> str:
        return f"model-{version}-{os.getpid()}-{uuid.uuid4().hex[:8]}.json"

    def refit_once(self) -> Snapshot[T] | None:
        """Refit the groups that changed since the served revision and swap; None when nothing changed."""
        current = self.current()
        revision = self.store.revision()
        if revision <= current.revision:
            return None
        start = time.perf_counter()
        changed = self.store.groups_changed_since(current.revision)  # only the new rows: cheap
        content = self.store.content_version()
        version = current.version + 1
        logger.info(
            "refitting %d group(s) for store revision %d: %s",
            len(changed),
            revision,
            ", ".join("/".join(k) for k in sorted(changed)),
        )
        written: str | None = None
        if self._worker is not None:
            rows: Demonstrations | Callable[[], DemonstrationSource]
            if self.opener is not None:
                rows = self.opener  # the worker reads the rows: this process spends no time on them
            else:
                rows = self.store.load(
                    kitchen_groups(self.store.groups_changed_since(0) | set(current.model.groups), changed)
                )
            save = None
            if self.state_dir is not None and self._saved_files:
                # The worker also writes the model file, so that this process does not encode every group.
                written = self._new_file_name(version)
                save = _SaveJob(
                    str(self.state_dir),
                    self._saved_files[0],
                    written,
                    version,
                    content,
                    self.source,
                    resolve_key(self.key),
                )
            job = (
                rows,
                changed,
                tuple(current.model.groups),
                current.model.fit_config,
                self.catalogue,
                save,
                self.tables,
                self.table,
            )
            fitted, storage, unsaved = self._in_worker(_refit_job, *job)
            if unsaved and save is not None:
                logger.warning("the refit worker did not save model version %d (%s); saving it here", version, unsaved)
                written = None
        else:
            groups = kitchen_groups(self.store.groups_changed_since(0) | set(current.model.groups), changed)
            fitted, storage = fit_changed(self.store.load(groups), changed, current.model.fit_config, self._fit)
        model = merge(current.model, fitted, storage, changed, version=version, data_sha256=content, source=self.source)
        snapshot = Snapshot(
            model, self.build(model), version, revision, tuple(sorted(changed)), time.perf_counter() - start
        )
        self._install(snapshot)
        logger.info(
            "serving model version %d (store revision %d; refitted %d group(s) in %.2f s)",
            version,
            revision,
            len(changed),
            snapshot.seconds,
        )
        if self.on_swap is not None:
            self.on_swap(snapshot)
        self._save(snapshot, written)
        return snapshot

    def _fit(self, demos: Demonstrations, config: FitConfig) -> Mapping[GroupKey, Group]:
        """Fit groups in the refit thread itself (``processes=False``)."""
        return fit_groups(demos, config, self.catalogue, self.tables, self.table)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.poll_period if self.poll_period > 0 else None)
            if self._stop.is_set():
                return
            self._wake.clear()
            self._busy = True
            try:
                self.refit_once()
                self._failures = 0
                self.last_error = None
            except Exception as exc:  # a failed refit must not stop the serving of the old model
                if self._stop.is_set():
                    return
                self._failures += 1
                self.last_error = str(exc)
                logger.error("refit failed (the previous model stays served; retrying): %s", exc)
                self._stop.wait(min(60.0, 0.5 * 2**self._failures))
                self._wake.set()
            finally:
                self._busy = False
