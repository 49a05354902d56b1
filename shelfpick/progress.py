"""Progress reporting that suits where it is shown.

On a terminal a tqdm bar redraws in place. In a log file (stderr not a terminal) tqdm's
carriage-return redraws would pile up into thousands of updates on one line, so there a plain
line is written instead, at most once every ``log_interval_s``, plus one at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm

DEFAULT_LOG_INTERVAL_S = 5.0


class Progress:
    """A progress counter toward ``total``: a tqdm bar on a terminal, sparse lines in a log.

    Use it as a context manager, or call :meth:`close` at the end.

    Args:
        total: The value at completion (items, or seconds of simulated time).
        desc: What is progressing (the line's prefix).
        unit: The unit of ``total``.
        enabled: False shows nothing at all.
        stream: Where to write (default: stderr).
        log_interval_s: Least wall time between two lines when ``stream`` is not a terminal.
    """

    def __init__(
        self,
        total: float,
        desc: str,
        unit: str = "it",
        enabled: bool = True,
        stream: TextIO | None = None,
        log_interval_s: float = DEFAULT_LOG_INTERVAL_S,
    ):
        if log_interval_s <= 0:
            raise ValueError(f"log_interval_s must be > 0, got {log_interval_s!r}")
        self._stream = stream if stream is not None else sys.stderr
        self._total = total
        self._desc = desc
        self._unit = unit
        self._n = 0.0
        self._interval_s = log_interval_s
        self._last_line_s = -float("inf")
        self._closed = not enabled
        self._bar = None
        isatty = getattr(self._stream, "isatty", None)
        self._terminal = bool(isatty and isatty())
        if enabled and self._terminal:
            self._bar = tqdm(
                total=total, desc=desc, unit=unit, leave=False, file=self._stream,
                dynamic_ncols=True,
            )

    def set(self, n: float) -> None:
        """Sets the progress to ``n`` (absolute)."""
        if self._closed:
            return
        self._n = n
        if self._bar is not None:
            self._bar.n = round(n, 2) if isinstance(n, float) else n
            self._bar.refresh()
            return
        now = time.monotonic()
        if now - self._last_line_s >= self._interval_s:
            self._last_line_s = now
            self._write_line()

    def update(self, increment: float = 1) -> None:
        """Advances the progress by ``increment``."""
        self.set(self._n + increment)

    def set_postfix(self, **values) -> None:
        """Shows ``values`` beside the bar (terminal only; logs keep their lines short)."""
        if self._bar is not None and not self._closed:
            self._bar.set_postfix(**values)

    def close(self) -> None:
        """Ends the bar (on a terminal) or writes the last line (in a log)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        else:
            self._write_line()

    def _write_line(self) -> None:
        n = f"{self._n:.1f}" if isinstance(self._n, float) else str(self._n)
        total = f"{self._total:g}" if self._total is not None else "?"
        self._stream.write(f"{self._desc}: {n}/{total} {self._unit}\n")
        self._stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
