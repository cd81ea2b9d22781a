"""Run group fits on a Dask distributed cluster, in group order, with a bounded number of jobs in flight.

The fit of one group is a pure function of its rows and the configuration, so it can run anywhere that
has this package installed: a worker of the cluster receives the job (the group's rows, its storage
locations and the :class:`~costmap_learning.config.FitConfig`), fits it with one thread, and sends back the
:class:`~costmap_learning.model.records.Group`. Results are yielded in the order of the jobs, so the model
is the one the local worker processes give, bit for bit.

At most a few jobs per worker thread are submitted at a time: a fit of 10,000 groups never holds every
group's rows on the scheduler at once, and results arrive while later groups are still being cut out.
"""

from __future__ import annotations

import logging
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from costmap_learning.errors import CostmapLearningError, SchedulerError

__all__ = ["CONNECT_TIMEOUT_S", "NO_WORKERS_TIMEOUT_S", "fit_on_cluster"]

logger = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 10.0
"""Seconds to wait for the scheduler to answer before giving up with a :class:`SchedulerError`."""

_JOBS_PER_THREAD = 4
"""Jobs kept in flight per worker thread of the cluster (at least 8 in all)."""

J = TypeVar("J")
R = TypeVar("R")


NO_WORKERS_TIMEOUT_S = 60.0
"""A cluster without a single worker for this long fails the fit (instead of waiting for ever)."""

_POLL_S = 1.0


def _wait(client: Any, future: Any, address: str) -> Any:
    """The future's result; :class:`SchedulerError` once the cluster has had no worker for a while."""
    from distributed import TimeoutError as DaskTimeoutError

    without_workers = 0.0
    while True:
        try:
            return future.result(timeout=_POLL_S)
        except (DaskTimeoutError, TimeoutError):
            if client.nthreads():
                without_workers = 0.0
                continue
            without_workers += _POLL_S
            if without_workers >= NO_WORKERS_TIMEOUT_S:
                raise SchedulerError(
                    f"the Dask cluster at {address!r} has had no worker for {NO_WORKERS_TIMEOUT_S:.0f} s; start "
                    "workers with `dask worker ADDRESS`, or fit without --scheduler"
                ) from None


def fit_on_cluster(address: str, fit: Callable[[J], R], jobs: Iterable[J]) -> Iterator[R]:
    """``fit(job)`` for every job, computed on the Dask cluster at ``address``, yielded in job order.

    Parameters
    ----------
    address : str
        The scheduler's address, e.g. ``tcp://10.0.0.5:8786`` (what ``dask scheduler`` prints), or
        ``inproc://...`` / ``tls://...`` as Dask accepts them.
    fit : callable
        A module-level function (workers import it by name, so they need this package installed).
    jobs : iterable
        Drawn lazily, a few per worker thread ahead of the results.

    Yields
    ------
    The results, in the order of ``jobs``.

    Raises
    ------
    SchedulerError
        If the scheduler cannot be reached within :data:`CONNECT_TIMEOUT_S`, or a job fails on the cluster
        for a reason other than the package's own errors (which are re-raised as they are), e.g. a worker
        that died more often than Dask allows.
    """
    from distributed import Client

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(
            f"cannot reach the Dask scheduler at {address!r} ({type(exc).__name__}: {exc}); start one with "
            "`dask scheduler` and workers with `dask worker ADDRESS`, or fit without --scheduler"
        ) from exc
    try:
        threads = sum(client.nthreads().values())  # type: ignore[no-untyped-call]
        window = max(8, _JOBS_PER_THREAD * threads)
        logger.info("fitting on the Dask cluster at %s: %d worker thread(s)", address, threads)
        tag = uuid.uuid4().hex[:12]
        pending: deque[Any] = deque()
        source = enumerate(jobs)
        exhausted = False
        while True:
            while not exhausted and len(pending) < window:
                try:
                    i, job = next(source)
                except StopIteration:
                    exhausted = True
                    break
                pending.append(client.submit(fit, job, key=f"costmap-fit-{tag}-{i}", pure=False))
            if not pending:
                return
            future = pending.popleft()
            try:
                result: R = _wait(client, future, address)
            except CostmapLearningError:
                raise
            except Exception as exc:
                raise SchedulerError(
                    f"a group fit failed on the Dask cluster at {address!r}: {type(exc).__name__}: {exc}"
                ) from exc
            future.release()
            yield result
    finally:
        client.close()  # type: ignore[no-untyped-call]
