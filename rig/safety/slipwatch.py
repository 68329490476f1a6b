"""Gross slip at its onset, before the slip reaches its hard limit: the slip estimate above
a floor and rising fast, or staying above the floor.

Why: a pushbelt in macro-slip under load is damaged within tenths of a second, and once
traction is lost under load the slip grows by about a percentage point every 5-15 ms
(the gross-slip traces of docs/faults.md), so a fixed 5 % threshold leaves the stop too
little time: the slip goes on rising for 5-13 ms after the stop starts. In normal
operation the slip stays under the 3 % floor (the paper run peaks at 1.44 %, slip
control at 2 % at 2.75 %: tests/test_paper_validation.py). A slip above ``floor`` that
rises by more than ``rate`` per second over ``window``, or that stays above ``floor`` for
``hold``, is therefore no working point but gross slip. The estimate is judged as the median of its last ``n``
samples (a single noisy speed sample moves the estimate by points in one cycle, which
no belt does; the median drops it where a mean would spread it over ``n`` cycles), and
only above ``omega_min``, where the slip of a turning belt carries power and the speed
sensors' noise over omega_p stays small.

Pure and deterministic: ``update(t, nu, omega_p)`` once per cycle.
"""
from __future__ import annotations

import math
from collections import deque

__all__ = ["SlipWatch"]


class SlipWatch:
    def __init__(self, floor: float, rate_per_s: float, window_s: float, omega_min: float,
                 hold_s: float = 0.02, n: int = 3):
        self.floor, self.rate, self.window = floor, rate_per_s, window_s
        self.omega_min, self.hold, self.n = omega_min, hold_s, max(1, int(n))
        self._samples: deque = deque(maxlen=self.n)   # the newest |nu| samples
        self._means: deque = deque()                  # (t, median |nu|) over the window
        self._above: float | None = None              # since when the median is over floor

    def reset(self) -> None:
        self._samples.clear()
        self._means.clear()
        self._above = None

    def update(self, t: float, nu, omega_p) -> str | None:
        """The finding's text when the slip is gross now, else None."""
        if (nu is None or omega_p is None or not math.isfinite(nu)
                or not abs(omega_p) >= self.omega_min):
            self.reset()
            return None
        samples, means = self._samples, self._means
        samples.append(abs(nu))
        if len(samples) < self.n:
            return None
        m = sorted(samples)[self.n // 2]
        means.append((t, m))
        start = t - self.window - 1e-9
        while len(means) > 1 and means[1][0] <= start:
            means.popleft()
        if m <= self.floor:
            self._above = None
            return None
        if self._above is None:
            self._above = t
        if t - self._above >= self.hold - 1e-9:
            return (f"slip |nu| = {m:.4g} over {self.floor:g} for {1e3 * (t - self._above):.0f}"
                    f" ms (gross slip)")
        t0, m0 = means[0]
        if t - t0 < self.window - 1e-9:
            return None
        rate = (m - m0) / (t - t0)
        if rate <= self.rate:
            return None
        return (f"slip |nu| = {m:.4g} rising at {rate:.3g} /s over {1e3 * (t - t0):.0f} ms "
                f"(above {self.floor:g} and faster than {self.rate:g} /s: gross slip)")
