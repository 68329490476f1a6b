"""Progress of a campaign on stderr: points done and failed, rate, time left.

The display of rig/replay/progress.py (a redrawn bar on a terminal, plain lines every
few seconds otherwise: CI, a pipe) with points in place of log seconds: ``update(passed)``
after each row. The rate counts this invocation's points only (a resumed campaign's
earlier rows are in ``done``, not in the rate).
"""
from __future__ import annotations

import time

from rig.replay.progress import NoProgress as _NoProgress
from rig.replay.progress import Progress as _LogProgress

__all__ = ["Progress", "NoProgress"]


class NoProgress(_NoProgress):
    pass


class Progress(_LogProgress):
    def __init__(self, label: str, total: int, done: int = 0, failed: int = 0, stream=None,
                 plain_period_s: float = 10.0, unit: str = "points"):
        super().__init__(label, None, stream, plain_period_s=plain_period_s)
        self.total_points, self.done, self.failed, self.new = total, done, failed, 0
        self.unit = unit

    def update(self, passed: bool) -> None:
        self.done += 1
        self.new += 1
        self.failed += 0 if passed else 1
        now = time.monotonic()
        if now >= self._next or self.done == self.total_points:
            self._next = now + self.period
            self._draw(now)

    def _text(self, now: float) -> str:
        wall = now - self._t0
        rate = self.new / wall * 60.0 if wall > 0 and self.new else 0.0
        left = self.total_points - self.done
        eta = _dur(left / rate * 60.0) if rate > 0 else "-"
        frac = self.done / self.total_points if self.total_points else 1.0
        fill = int(round(frac * 24))
        return (f"{self.label} [{'#' * fill}{'-' * (24 - fill)}] {self.done}/"
                f"{self.total_points} {self.unit}, {self.failed} failed, {rate:.1f} "
                f"{self.unit}/min, {eta} left")

    def close(self) -> None:
        """A terminal's line ended (the last state is drawn by the last update)."""
        if self._drawn and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _dur(s: float) -> str:
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"
