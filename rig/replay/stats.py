"""Statistics accumulated online, one sample at a time: the memory of a comparison does
not grow with the log (an hour at 1 kHz is 3.6 M samples per channel).

``Diff``: max |e| and RMS of an error e (controller replay). ``Compare``: a simulated
signal x against a logged one y: RMS and max |x - y|, the range of y (for the
normalised RMS) and the Pearson correlation of x and y by Welford's co-moment update
(numerically stable over millions of samples). ``Decimator``: at most ``2 n`` evenly
spaced samples of a series, for a plot.
"""
from __future__ import annotations

import math

__all__ = ["Diff", "Compare", "Decimator"]


def _num(x):
    """JSON-friendly: None for NaN/inf."""
    return float(x) if x is not None and math.isfinite(x) else None


class Diff:
    __slots__ = ("n", "sq", "max_abs", "t_max", "mismatches", "t_first")

    def __init__(self):
        self.n, self.sq, self.max_abs, self.t_max = 0, 0.0, 0.0, None
        self.mismatches, self.t_first = 0, None

    def add(self, e: float, t: float) -> None:
        """One difference e (0 for identical) at log time t [s]."""
        self.n += 1
        if e != 0.0:
            self.mismatches += 1
            if self.t_first is None:
                self.t_first = t
            a = abs(e)
            if not a <= self.max_abs:           # NaN/inf too: a difference that matters
                self.max_abs, self.t_max = a, t
            if math.isfinite(e):
                self.sq += e * e

    def result(self) -> dict:
        return {"max_abs": _num(self.max_abs) if math.isfinite(self.max_abs) else None,
                "rms": math.sqrt(self.sq / self.n) if self.n else 0.0,
                "mismatches": self.mismatches, "first_mismatch_t": self.t_first,
                "max_abs_t": self.t_max, "cycles": self.n}


class Compare:
    __slots__ = ("n", "mx", "my", "cxx", "cyy", "cxy", "sq", "max_abs", "t_max", "lo", "hi")

    def __init__(self):
        self.n = 0
        self.mx = self.my = self.cxx = self.cyy = self.cxy = self.sq = 0.0
        self.max_abs, self.t_max = 0.0, None
        self.lo, self.hi = math.inf, -math.inf

    def add(self, x: float, y: float, t: float) -> None:
        """Simulated x, logged y at log time t [s] (skip non-finite before calling)."""
        n = self.n = self.n + 1
        dx = x - self.mx
        self.mx += dx / n
        dy = y - self.my
        self.my += dy / n
        self.cxx += dx * (x - self.mx)
        self.cyy += dy * (y - self.my)
        self.cxy += dx * (y - self.my)
        e = x - y
        self.sq += e * e
        a = abs(e)
        if a > self.max_abs:
            self.max_abs, self.t_max = a, t
        if y < self.lo:
            self.lo = y
        if y > self.hi:
            self.hi = y

    def result(self) -> dict:
        """rms, max_abs, nrms (rms / range of the logged signal; None for a constant one),
        corr (Pearson; None when either signal is constant), and the samples used."""
        if not self.n:
            return {"rms": None, "max_abs": None, "nrms": None, "corr": None, "samples": 0}
        rms = math.sqrt(self.sq / self.n)
        span = self.hi - self.lo
        den = math.sqrt(self.cxx * self.cyy)
        return {"rms": rms, "max_abs": self.max_abs,
                "nrms": rms / span if span > 0 else None,
                "corr": _num(self.cxy / den) if den > 0 else None,
                "range": span, "max_abs_t": self.t_max, "samples": self.n}


class Decimator:
    """Keeps every ``stride``-th sample; when 2 n are kept, every other one is dropped and
    the stride doubles: bounded memory, evenly spaced over the whole log."""

    def __init__(self, n: int = 4000):
        self.n, self.stride, self.k = int(n), 1, 0
        self.rows: list = []

    def add(self, row) -> None:
        k = self.k
        self.k = k + 1
        if k % self.stride:
            return
        rows = self.rows
        rows.append(row)
        if len(rows) >= 2 * self.n:
            del rows[1::2]
            self.stride *= 2
