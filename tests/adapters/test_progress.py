"""Fit progress: a tqdm bar on a terminal, rate-limited log lines elsewhere, nothing when quiet."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest

from costmap_learning.adapters.progress import fit_progress
from costmap_learning.model.cache import fit_and_cache

KEY = ("KITCHEN", "THOMAS", "rectangular_table", "TABLE-SETTING")
LOGGER = "costmap_learning.adapters.progress"


class Terminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


class Clock:
    """A fake monotonic clock that tests move by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_terminal_gets_a_bar_and_no_log_lines(caplog: pytest.LogCaptureFixture) -> None:
    stream = Terminal()
    with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(stream) as progress:
        for done in range(1, 5):
            progress(KEY, done, 4)
    text = stream.getvalue()
    assert "fitting" in text
    assert "4/4" in text
    assert caplog.records == []


def test_single_group_on_a_terminal_draws_no_bar() -> None:
    stream = Terminal()
    with fit_progress(stream) as progress:
        progress(KEY, 1, 1)
    assert stream.getvalue() == ""


def test_not_a_terminal_logs_at_most_every_interval_and_at_the_end(caplog: pytest.LogCaptureFixture) -> None:
    stream = io.StringIO()
    clock = Clock()
    with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(stream, interval=5.0, clock=clock) as progress:
        for done in range(1, 11):
            clock.now += 2.0  # a group every 2 s: a line at 6 s (group 3), 12 s (group 6), 18 s (group 9), end
            progress(KEY, done, 10)
    assert stream.getvalue() == ""
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 4
    assert messages[0].startswith("fitting: 3 of 10 groups (30%), 6.0 s elapsed, about 14 s left; last KITCHEN/")
    assert messages[1].startswith("fitting: 6 of 10 groups (60%)")
    assert messages[-1] == "fitted 10 of 10 group(s) in 20 s"


def test_lines_go_to_the_given_logger(caplog: pytest.LogCaptureFixture) -> None:
    node_logger = logging.getLogger("test.node")
    with caplog.at_level(logging.INFO, logger="test.node"), fit_progress(io.StringIO(), logger=node_logger) as p:
        p(KEY, 1, 1)
    assert [(r.name, r.getMessage()) for r in caplog.records] == [("test.node", "fitted 1 of 1 group(s) in 0.0 s")]


def test_long_fits_report_minutes_and_hours(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(io.StringIO(), clock=clock) as progress:
        clock.now += 455.0
        progress(KEY, 1, 100)
    assert "7 min 35 s elapsed, about 12 h 30 min left" in caplog.records[0].getMessage()


def test_quiet_shows_nothing(caplog: pytest.LogCaptureFixture) -> None:
    for stream in (Terminal(), io.StringIO()):
        with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(stream, quiet=True) as progress:
            progress(KEY, 1, 2)
            progress(KEY, 2, 2)
        assert stream.getvalue() == ""
    assert caplog.records == []


def test_a_stream_without_isatty_is_not_a_terminal(caplog: pytest.LogCaptureFixture) -> None:
    class Sink:
        def write(self, text: str) -> int:
            raise AssertionError("nothing is drawn")

    with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(Sink()) as progress:  # type: ignore[arg-type]
        progress(KEY, 2, 2)
    assert len(caplog.records) == 1


def test_a_real_fit_reports_every_group(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    seen: list[tuple[int, int]] = []
    with caplog.at_level(logging.INFO, logger=LOGGER), fit_progress(io.StringIO()) as progress:

        def both(key: tuple[str, str, str, str], done: int, total: int) -> None:
            seen.append((done, total))
            progress(key, done, total)

        fit_and_cache(None, cache_dir=tmp_path, progress=both)
    assert seen == [(0, 4), (1, 4), (2, 4), (3, 4), (4, 4)]  # (0, 4): announced before the workers start
    assert caplog.records[-1].getMessage().startswith("fitted 4 of 4 group(s) in ")
