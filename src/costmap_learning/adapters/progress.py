"""Show a fit's progress: a tqdm bar on a terminal, a log line every few seconds otherwise.

The core reports progress through a plain callback, ``(group key, groups done, groups in all) -> None``
(:data:`costmap_learning.model.cache.Progress`); this adapter turns it into something a person sees. The CLI
and the ROS node use it for every fit, so a long fit is never silent.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TextIO

__all__ = ["LOG_INTERVAL_S", "fit_progress"]

LOG_INTERVAL_S = 5.0
"""Off a terminal, at most one progress line per this many seconds (and one at the end)."""

_logger = logging.getLogger(__name__)

GroupKey = tuple[str, str, str, str]


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(int(seconds + 0.5), 60)
    if minutes < 60:
        return f"{minutes} min {rest:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


@contextmanager
def fit_progress(
    stream: TextIO | None = None,
    *,
    quiet: bool = False,
    logger: logging.Logger | None = None,
    interval: float = LOG_INTERVAL_S,
    clock: Callable[[], float] = time.monotonic,
) -> Iterator[Callable[[GroupKey, int, int], None]]:
    """A progress callback for a fit, valid inside the ``with`` block.

    Parameters
    ----------
    stream : text stream, optional
        Where a bar is drawn; default ``sys.stderr``. When it is a terminal, a tqdm bar is drawn on it
        (for fits of more than one group); otherwise lines are logged.
    quiet : bool
        Show nothing.
    logger : logging.Logger, optional
        Where the lines go when the stream is not a terminal; default this module's logger. The lines are
        logged at INFO, at most one per ``interval`` seconds, plus one when the last group is done.
    interval : float
        Seconds between two log lines.
    clock : callable
        Monotonic seconds; tests pass a fake one.

    Yields
    ------
    callable
        ``progress(key, done, total)``, to pass as ``progress=`` to ``fit_and_cache``, ``load_or_fit``
        or ``fit_from_file``.

    Examples
    --------
    >>> with fit_progress(quiet=True) as progress:
    ...     progress(("KITCHEN", "THOMAS", "table", "TABLE-SETTING"), 1, 1)
    """
    log = logger or _logger
    out = sys.stderr if stream is None else stream
    terminal = _is_terminal(out)
    bar: Any = None
    start = clock()
    last_line = start

    def show_bar(done: int, total: int) -> None:
        nonlocal bar
        if total <= 1:
            return
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(total=total, desc="fitting", unit="group", file=out, dynamic_ncols=True)
        bar.n = done
        bar.refresh()

    def log_line(key: GroupKey, done: int, total: int) -> None:
        nonlocal last_line
        now = clock()
        if done == 0:  # a parallel fit announces itself before its workers start
            log.info("fitting %d group(s) ...", total)
            return
        if done < total and now - last_line < interval:
            return
        last_line = now
        elapsed = now - start
        if done >= total:
            log.info("fitted %d of %d group(s) in %s", done, total, _duration(elapsed))
            return
        left = elapsed / done * (total - done) if done else 0.0
        log.info(
            "fitting: %d of %d groups (%.0f%%), %s elapsed, about %s left; last %s",
            done,
            total,
            100.0 * done / total,
            _duration(elapsed),
            _duration(left),
            "/".join(key),
        )

    def progress(key: GroupKey, done: int, total: int) -> None:
        if quiet:
            return
        if terminal:
            show_bar(done, total)
        else:
            log_line(key, done, total)

    try:
        yield progress
    finally:
        if bar is not None:
            bar.close()
