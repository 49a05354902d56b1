"""Progress: a bar on a terminal, a few plain lines in a log file."""

import io

import pytest

from shelfpick.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_one_line_per_interval_and_one_at_the_end():
    log = io.StringIO()
    with Progress(120.0, "pick", "sim s", stream=log, log_interval_s=3600.0) as progress:
        for step in range(1, 2401):
            progress.set(step * 0.05)
    lines = log.getvalue().splitlines()
    assert lines == ["pick: 0.1/120 sim s", "pick: 120.0/120 sim s"]
    assert "\r" not in log.getvalue()


def test_a_terminal_gets_a_redrawn_bar():
    terminal = Terminal()
    with Progress(10, "dataset", "image", stream=terminal) as progress:
        for _ in range(10):
            progress.update()
    assert "\r" in terminal.getvalue() and "dataset" in terminal.getvalue()


def test_disabled_progress_writes_nothing_and_a_bad_interval_is_refused():
    log = io.StringIO()
    with Progress(5, "eval", enabled=False, stream=log) as progress:
        progress.update(5)
    assert log.getvalue() == ""
    with pytest.raises(ValueError, match="log_interval_s must be > 0, got 0"):
        Progress(5, "eval", stream=log, log_interval_s=0)
