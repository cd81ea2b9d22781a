"""Fit a :class:`PlacementModel` to demonstrations: the hierarchy kitchen → human → table → context → item.

Groups are independent, so several are fitted in parallel worker processes. Every estimator gets the same
integer ``random_state``, so the result does not depend on the order or the number of workers.

The workers come from a ``forkserver`` (so a parent with threads, such as a ROS node, is never forked) and
never see SIGINT: Ctrl-C reaches the whole process group, but it is the parent's to handle. On
KeyboardInterrupt, or any error, the parent terminates the pool and re-raises, so an interrupted fit ends
at once (a Ctrl-C while the pool starts is held back until it is whole, see :func:`_worker_pool`).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import multiprocessing
import multiprocessing.forkserver
import multiprocessing.pool
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager

import numpy as np
import numpy.typing as npt
from threadpoolctl import threadpool_limits

from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.errors import DataFileError, SchedulerError
from costmap_learning.model.methods import TABLE_PADDING, fit_destination, fit_storage, placement_area
from costmap_learning.model.records import Group, Item, PlacementModel
from costmap_learning.model.relations import nearest_components
from costmap_learning.model.seats import (
    PLACE_SETTINGS,
    fit_place_settings,
    is_setting_class,
    seat_base,
    seat_table,
)
from costmap_learning.objects import ObjectCatalogue

__all__ = ["fit_model", "group_rows", "most_frequent", "storage_locations", "take_rows"]

logger = logging.getLogger(__name__)

_START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"

Progress = Callable[[GroupKey, int, int], None]
"""Called once per fitted group, in group order, with (key, groups done, groups in all)."""


def most_frequent(values: Iterable[str]) -> str:
    """The most frequent value; on ties the alphabetically first, so the choice is deterministic."""
    counts = Counter(values)
    best = max(counts.values())
    return min(v for v, c in counts.items() if c == best)


def storage_locations(demos: Demonstrations) -> dict[tuple[str, str], str]:
    """Symbolic storage location per (kitchen, object type), over all humans, tables and contexts."""
    by_key: dict[tuple[str, str], list[str]] = {}
    for kitchen, otype, loc in zip(demos.kitchen, demos.object_type, demos.from_location, strict=True):
        by_key.setdefault((str(kitchen), str(otype)), []).append(str(loc))
    return {key: most_frequent(locs) for key, locs in sorted(by_key.items())}


def _padded_bounds(xy: npt.NDArray[np.float64]) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of the positions, padded by :data:`TABLE_PADDING`."""
    low, high = xy.min(axis=0) - TABLE_PADDING, xy.max(axis=0) + TABLE_PADDING
    return float(low[0]), float(high[0]), float(low[1]), float(high[1])


MIN_BORROWING_ROWS = 2
"""Fewest rows of a setting type that the ``place_settings`` method fits below ``minimum_sample_size``: its
offset and spread are borrowed from its class in the seat model (two rows give a direction and a spread)."""


def _fit_group(
    key: GroupKey,
    demos: Demonstrations,
    storage: dict[tuple[str, str], str],
    config: FitConfig,
    catalogue: ObjectCatalogue | None = None,
    seat_top: TableRect | None = None,
) -> Group | None:
    """The group's model; None when no object type has enough rows (the model leaves such groups out).

    With the ``place_settings`` method a setting type (dishes, cutlery, drinkware) with fewer than
    ``minimum_sample_size`` rows, but at least :data:`MIN_BORROWING_ROWS`, is kept when the group's seat model
    gives it an offset: it borrows its offset and spread from its class. ``seat_top`` is the table whose edges
    hold the seats, in the rows' frame (:func:`~costmap_learning.model.seats.seat_table`'s ``default``).
    """
    items: dict[str, Item] = {}
    left_out: dict[str, int] = {}
    borrowing: dict[str, int] = {}  # setting types below minimum_sample_size that the seat model may carry
    catalogue = catalogue or ObjectCatalogue()
    # The background of a regularised costmap covers the group's table: the padded rectangle of all its
    # destinations, of every type.
    table = TableRect(key[2], *_padded_bounds(demos.to_xy)) if demos.n_rows else None
    for otype in sorted(set(str(t) for t in demos.object_type)):
        rows = demos.object_type == otype
        n = int(rows.sum())
        if n < config.minimum_sample_size:
            if not (
                config.method == PLACE_SETTINGS
                and n >= MIN_BORROWING_ROWS
                and is_setting_class(catalogue.get(otype).object_class)
            ):
                left_out[otype] = n
                continue
            borrowing[otype] = n
        if config.method == PLACE_SETTINGS and is_setting_class(catalogue.get(otype).object_class):
            # The seats replace its components and choose its background: only its rows are kept.
            area = placement_area(demos.to_xy, table)
            destination = seat_base(demos.to_xy[rows], demos.to_yaw[rows], area, catalogue.get(otype).symmetric)
        else:
            destination = fit_destination(
                demos.to_xy[rows], demos.to_yaw[rows], config, object_type=otype, catalogue=catalogue, table=table
            )
        if config.method == "thesis":  # the seed procedure's scikit-learn estimator, kept as it was
            from costmap_learning.model.costmap import CostmapEstimator

            store = (
                CostmapEstimator(n_components=config.storage_components, random_state=config.random_state)
                .fit(demos.from_xy[rows], demos.from_yaw[rows])
                .params()
            )
        else:
            store = fit_storage(
                demos.from_xy[rows], demos.from_yaw[rows], config.storage_components, config.random_state
            )
        items[otype] = Item(
            object_type=otype,
            storage=store,
            destination=destination,
            storage_location=storage[(key[0], otype)],
            destination_location=most_frequent(str(v) for v in demos.to_location[rows]),
        )
    if len(items) == len(borrowing):  # no type of its own size: the group answers nothing
        left_out.update(borrowing)
        logger.warning(
            "group %s left out of the model: no object type has minimum_sample_size=%d rows (%s)",
            "/".join(key),
            config.minimum_sample_size,
            ", ".join(f"{t} {n}" for t, n in sorted(left_out.items())),
        )
        return None
    seats = None
    if config.method == PLACE_SETTINGS:  # seats learned jointly from all setting items of the group
        area = placement_area(demos.to_xy, table)  # the background's rectangle, as for the other types
        items, seats = fit_place_settings(
            demos,
            items,
            config,
            catalogue=catalogue,
            table=seat_table(demos.to_xy, default=seat_top),
            background_area=area,
        )
        for otype, n in borrowing.items():  # kept only where the seat model carries them
            if seats is None or otype not in seats.offsets:
                del items[otype]
                left_out[otype] = n
        for otype, item in items.items():  # a setting type the seats did not carry (none do): its own fit
            if item.destination.n_components == 0:
                rows = demos.object_type == otype
                destination = fit_destination(
                    demos.to_xy[rows], demos.to_yaw[rows], config, object_type=otype, catalogue=catalogue, table=table
                )
                items[otype] = dataclasses.replace(item, destination=destination)
    relations = {
        (a, b): nearest_components(items[a].destination.means, items[b].destination.means)
        for a in items
        for b in items
        if a != b
    }
    if left_out:
        logger.info("group %s: left out %s (fewer than %d rows)", key, left_out, config.minimum_sample_size)
    return Group(key=key, items=items, relations=relations, left_out=left_out, seats=seats)


_PARENT_WATCH_S = 0.5
"""How often a worker checks that the process that started the fit is still there."""


def _ignore_interrupts(parent: int | None = None) -> None:
    """Worker initializer: SIGINT (Ctrl-C reaches the whole process group) is the parent's to handle.

    With ``parent``, the worker also ends soon after that process is gone, even after a kill -9: it is a
    child of the forkserver, not of the parent, and would otherwise wait for work for ever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _single_threaded()
    if parent is None:
        return

    def watch() -> None:
        while True:
            time.sleep(_PARENT_WATCH_S)
            try:
                os.kill(parent, 0)
            except (ProcessLookupError, PermissionError):  # gone, or its PID reused by another user's process
                os._exit(0)

    threading.Thread(target=watch, name="costmap-learning-fit-parent-watch", daemon=True).start()


@contextmanager
def _worker_pool(n_jobs: int) -> Iterator[multiprocessing.pool.Pool]:
    """A pool of ``n_jobs`` workers that ignore SIGINT, terminated when the block is left.

    The forkserver is spawned with SIGINT ignored, a disposition it keeps through its exec and hands to
    every worker it forks (it would otherwise print a traceback if interrupted while it imports
    scikit-learn); a Ctrl-C in the few milliseconds of that spawn is lost. While the pool starts (about a
    second), a Ctrl-C is only noted, and raised once the pool is whole: raised earlier, it would leave a
    half-started worker behind to print a traceback after the parent has gone.
    """
    context = multiprocessing.get_context(_START_METHOD)
    main_thread = threading.current_thread() is threading.main_thread()
    if _START_METHOD == "forkserver":
        context.set_forkserver_preload([__name__])
        if main_thread:
            handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                multiprocessing.forkserver.ensure_running()  # spawns the server; does not wait for it
            finally:
                signal.signal(signal.SIGINT, handler)
    interrupted: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda signum, _: interrupted.append(signum)) if main_thread else None
    try:
        pool = context.Pool(n_jobs, initializer=_ignore_interrupts, initargs=(os.getpid(),))
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, handler)
    started = list(getattr(pool, "_pool", []))
    try:
        if interrupted:
            raise KeyboardInterrupt
        yield pool
    finally:
        if any(p.exitcode is not None for p in started):
            _abandon(pool)
        else:
            pool.terminate()


def _abandon(pool: multiprocessing.pool.Pool) -> None:
    """End the workers of a pool one of whose workers died, without ``pool.terminate()``.

    ``terminate()`` cannot be trusted once a worker was killed (SIGKILL, out of memory): the dead worker may
    have held the task queue's read lock (an idle worker blocks holding it), the result queue's write lock
    (while sending a result), or left half a result in the pipe, and ``terminate()`` waits on each of these
    for ever. So the pool stops replacing workers, its workers are killed, and its finalizer (which would
    call ``terminate()`` at exit) is cancelled; its handler threads are daemons and are left behind.
    """
    handler = getattr(pool, "_worker_handler", None)
    if handler is not None:
        handler._state = multiprocessing.pool.TERMINATE  # no more replacements
        handler.join(timeout=5.0)
    pool._state = multiprocessing.pool.TERMINATE  # type: ignore[attr-defined]  # no "still running" warning
    for process in list(getattr(pool, "_pool", [])):
        if process.exitcode is None:
            process.kill()
        process.join(timeout=5.0)
    finalizer = getattr(pool, "_terminate", None)
    if finalizer is not None:
        finalizer.cancel()


_WATCH_INTERVAL_S = 1.0
"""How often a parallel fit checks that none of its worker processes died while it waits for a result."""


def _watched(pool: multiprocessing.pool.Pool, results: Iterator[Group | None]) -> Iterator[Group | None]:
    """The pool's results, raising :class:`SchedulerError` if a worker process dies (killed, out of memory).

    A pool replaces a worker that dies, but the group it was fitting never comes back, and the fit would
    wait for ever. The workers never exit on their own, so a worker that is not one of the first ones
    means that one died.
    """
    first = {p.pid for p in getattr(pool, "_pool", [])}
    while True:
        try:
            yield results.next(timeout=_WATCH_INTERVAL_S)  # type: ignore[attr-defined]
        except StopIteration:
            return
        except multiprocessing.TimeoutError:
            now = {p.pid for p in getattr(pool, "_pool", [])}
            if now != first:
                raise SchedulerError(
                    "a worker process of the parallel fit died (killed, or out of memory?); its group was never "
                    "fitted. Fit again, with fewer workers ([fit] n_jobs) if memory is short."
                ) from None


Job = tuple[GroupKey, Demonstrations, dict[tuple[str, str], str], FitConfig, ObjectCatalogue | None, TableRect | None]
"""One group's fit: (key, rows, storage locations, config, object catalogue, the top that holds its seats)."""


_LIMITED: list[object] = []
"""The threadpoolctl limit of this process once :func:`_single_threaded` has set it (kept for its lifetime)."""


def _single_threaded() -> None:
    """Limit this worker process's BLAS and OpenMP pools to one thread, once for its lifetime.

    The group fits are single-threaded by design (the parallelism is across groups), and numpy on a few dozen
    rows gains nothing from threads. Setting the limit costs a few milliseconds (threadpoolctl scans the
    loaded libraries), as much as a small group's fit, so it is set once per worker, not per group.
    """
    if not _LIMITED:
        _LIMITED.append(threadpool_limits(limits=1))


def _fit_job(job: Job) -> Group | None:
    """:func:`_fit_group` of one (key, rows, storage locations, config, catalogue, seat top) job, as a worker runs it.

    scikit-learn's parameter validation and finiteness checks are skipped: the rows were validated by the
    loader and the parameters by :class:`FitConfig`, and on a few dozen rows these checks cost as much as
    the fit. They change no result.
    """
    if job[3].method != "thesis" and "sklearn" not in sys.modules:  # the numpy fits: no scikit-learn to tune
        return _fit_group(*job)
    from sklearn import config_context

    with config_context(assume_finite=True, skip_parameter_validation=True):
        return _fit_group(*job)


def _cluster_fit_job(job: Job) -> Group | None:
    """:func:`_fit_job` on a Dask worker: the worker process is limited to one BLAS thread first (once)."""
    _single_threaded()
    return _fit_job(job)


def group_rows(demos: Demonstrations) -> tuple[list[GroupKey], list[npt.NDArray[np.intp]]]:
    """The sorted group keys and, for each, the indices of its rows in file order.

    One stable sort of integer group codes, so the cost grows as rows x log(rows), not groups x rows as a
    boolean mask per group would. The keys are sorted as :meth:`Demonstrations.group_keys` sorts them
    (numpy orders strings by code point, as Python does).

    Parameters
    ----------
    demos : Demonstrations

    Returns
    -------
    keys : list of GroupKey
    rows : list of ndarray of int, one per key
        Row indices, increasing.
    """
    if demos.n_rows == 0:
        return [], []
    levels = (demos.kitchen, demos.human, demos.table, demos.context)
    names: list[list[str]] = []
    code = np.zeros(demos.n_rows, dtype=np.int64)
    for column in levels:
        members, inverse = _factorized(column)
        names.append(members)
        code = code * len(members) + inverse
    order = np.argsort(code, kind="stable")
    codes, starts = np.unique(code[order], return_index=True)
    bounds = [*starts.tolist(), demos.n_rows]
    keys: list[GroupKey] = []
    for c in codes.tolist():
        parts = []
        for members in reversed(names):
            c, i = divmod(c, len(members))
            parts.append(str(members[i]))
        keys.append((parts[3], parts[2], parts[1], parts[0]))
    return keys, [order[a:b] for a, b in itertools.pairwise(bounds)]


def _factorized(column: npt.NDArray[np.object_]) -> tuple[list[str], npt.NDArray[np.int64]]:
    """(sorted distinct names, each row's index among them): ``np.unique(column, return_inverse=True)``.

    By dicts at C speed instead of a sort of every row's name (the rows hold few distinct names); Python
    orders strings by code point, as numpy does.
    """
    values = [str(v) for v in column.tolist()] if column.dtype != object else column.tolist()
    distinct = sorted(dict.fromkeys(values))
    index = {name: i for i, name in enumerate(distinct)}
    return distinct, np.fromiter(map(index.__getitem__, values), dtype=np.int64, count=len(values))


def take_rows(demos: Demonstrations, rows: npt.NDArray[np.intp]) -> Demonstrations:
    """The demonstrations at the given row indices, as a new record (as :meth:`Demonstrations.select`)."""
    return Demonstrations(
        **{name: (value[rows] if isinstance(value, np.ndarray) else value) for name, value in vars(demos).items()}
    )


def fit_model(
    demos: Demonstrations,
    config: FitConfig | None = None,
    *,
    data_sha256: str = "",
    source: str = "",
    progress: Progress | None = None,
    scheduler: str | None = None,
    catalogue: ObjectCatalogue | None = None,
    tables: Mapping[str, TableRect] | None = None,
    table: TableRect | None = None,
) -> PlacementModel:
    """Fit every group of the demonstrations.

    Parameters
    ----------
    demos : Demonstrations
        Loaded rows.
    config : FitConfig, optional
    data_sha256, source : str
        Recorded in the model, to tie it to its data file.
    progress : callable, optional
        Called with (key, groups done, groups in all) as each group finishes, in group order; for a
        parallel fit also once with 0 done, before the worker processes or the cluster start.
    scheduler : str, optional
        The address of a Dask distributed scheduler (``tcp://host:8786``) to send the group fits to; by
        default ``config.scheduler`` when it is set, else local worker processes. The model is the same
        either way, bit for bit.
    catalogue : ObjectCatalogue, optional
        Which object types are rotationally symmetric, their classes and footprints (the config's
        vocabulary file, :meth:`Config.catalogue`); by default :data:`~costmap_learning.objects.DEFAULT_OBJECTS`.
    tables : mapping of str to TableRect, optional
        By ``table_name``, the top whose edges hold the seats (``place_settings``), in the frame the rows are
        given in: for a configured ``[tables.NAME]`` its centred top
        (:func:`~costmap_learning.model.cache.seat_tables`).
    table : TableRect, optional
        The top of the other tables (the config's ``[table]``); IslandArea when omitted. Either is used only
        when it holds the group's placements, else the placements' rectangle
        (:func:`~costmap_learning.model.seats.seat_table`).

    Returns
    -------
    PlacementModel
        Every group with at least one object type of ``minimum_sample_size`` rows; the other groups are
        left out, with a warning, since they could answer no query. With ``place_settings``, setting types of
        :data:`MIN_BORROWING_ROWS` to ``minimum_sample_size - 1`` rows are kept too, borrowing from their
        class in the seat model.

    Raises
    ------
    DataFileError
        If there are no rows, or no group has any object type with enough rows.
    SchedulerError
        If the Dask scheduler cannot be reached, a group's fit fails on the cluster, or a local worker
        process dies.
    """
    config = config or FitConfig()
    if demos.n_rows == 0:
        raise DataFileError(f"{source or 'the data'} has no usable rows (all were dropped); nothing to fit")
    address = config.scheduler if scheduler is None else scheduler
    storage = storage_locations(demos)
    keys, rows = group_rows(demos)
    jobs: Iterator[Job] = (
        (key, take_rows(demos, r), storage, config, catalogue, (tables or {}).get(key[2], table))
        for key, r in zip(keys, rows, strict=True)
    )
    n_jobs = min(config.n_jobs, len(keys))
    groups: dict[GroupKey, Group] = {}

    def collect(results: Iterable[Group | None]) -> None:
        for done, (key, group) in enumerate(zip(keys, results, strict=True), 1):
            if group is not None:
                groups[key] = group
            if progress is not None:
                progress(key, done, len(keys))

    parallel = bool(address) or (n_jobs > 1 and len(keys) >= 4)
    if parallel and progress is not None:
        progress(keys[0], 0, len(keys))  # shown before the workers or the cluster take their second to start
    if address:
        from costmap_learning.model.cluster import fit_on_cluster  # dask is imported only when used

        collect(fit_on_cluster(address, _cluster_fit_job, jobs))
    elif parallel:
        # Leaving the block terminates the workers, also on KeyboardInterrupt; imap keeps the group order and
        # draws the jobs lazily, so only a few groups' rows are copied at a time.
        with _worker_pool(n_jobs) as pool:
            collect(_watched(pool, pool.imap(_fit_job, jobs)))
    else:
        with threadpool_limits(limits=1):  # once for the whole serial fit, not per group
            collect(_fit_job(job) for job in jobs)
    if not groups:
        raise DataFileError(
            f"{source or 'the data'}: no object type has at least minimum_sample_size="
            f"{config.minimum_sample_size} rows in any group; lower minimum_sample_size or add demonstrations"
        )
    return PlacementModel(groups=groups, fit_config=config, data_sha256=data_sha256, source=source)
