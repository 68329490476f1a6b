"""Progress of a pass over a log, on stderr: a redrawn bar on a terminal, plain lines
every few seconds otherwise (CI, a pipe).

Why its own: rig/progress.py samples a running rig from a thread; a replay is one
loop over messages that reports how far into the log it is (log seconds), so the
caller calls ``update`` every few hundred cycles and the clock is read only then.
"""
from __future__ import annotations

import sys
import time

from rig.progress import CLEAR_EOL, fit, terminal_columns

__all__ = ["Progress", "NoProgress"]


class NoProgress:
    """The silent one (--json output to a pipe, tests, benchmarks)."""

    def update(self, done_s: float) -> None:
        pass

    def close(self) -> None:
        pass


class Progress:
    """``update(done_s)`` with the log seconds done so far; ``total_s`` from the log's
    summary (None for a truncated log: no bar, only the figures)."""

    def __init__(self, label: str, total_s: float | None = None, stream=None,
                 period_s: float = 0.25, plain_period_s: float = 5.0):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.label, self.total = label, total_s if total_s and total_s > 0 else None
        self.period = period_s if self.tty else plain_period_s
        self._t0 = time.monotonic()
        self._next = self._t0 + self.period
        self._done = 0.0
        self._drawn = False

    def update(self, done_s: float) -> None:
        self._done = done_s
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.period
            self._draw(now)

    def _text(self, now: float) -> str:
        wall = now - self._t0
        rate = f"{self._done / wall:.1f}x" if wall > 0 else "-"
        if self.total:
            frac = min(1.0, self._done / self.total)
            fill = int(round(frac * 24))
            return (f"{self.label} [{'#' * fill}{'-' * (24 - fill)}] {self._done:8.1f}/"
                    f"{self.total:.1f} s of log  {rate} real time")
        return f"{self.label} {self._done:8.1f} s of log  {rate} real time"

    def _draw(self, now: float) -> None:
        text = self._text(now)
        if self.tty:   # fitted to the terminal, its tail cleared (rig/progress.py)
            room = max(10, terminal_columns(self.stream) - 1)
            self.stream.write("\r" + fit(text, room) + CLEAR_EOL)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """The last state (a terminal's line is ended); nothing if nothing was drawn."""
        if not self._drawn:
            return
        self._draw(time.monotonic())
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
