"""Small discrete blocks the controllers share: rate limiter, first-order low-pass, notch.

All run at the fixed step ``dt`` [s] given at construction; plain floats, no numpy,
because they run every millisecond inside the loop's budget.
"""
from __future__ import annotations

import math

__all__ = ["RateLimiter", "LowPass", "Notch"]


class RateLimiter:
    """Output follows the input with at most ``rise`` per second up and ``fall`` down.

    Asymmetric on purpose: the clamping force may rise fast (safety) but falls slowly.
    ``rise``/``fall`` are magnitudes in input units per second (inf = no limit).
    """

    __slots__ = ("dt", "rise", "fall", "y", "limited")

    def __init__(self, rise: float, fall: float | None, dt: float, y0: float = 0.0):
        self.dt = float(dt)
        self.rise = float(rise)
        self.fall = float(rise if fall is None else fall)
        if not (self.rise > 0 and self.fall > 0):
            raise ValueError("rate limits must be > 0")
        self.y = float(y0)
        self.limited = False

    def reset(self, y0: float) -> None:
        self.y = float(y0)
        self.limited = False

    def update(self, x: float, rise: float | None = None, fall: float | None = None) -> float:
        """One step towards ``x``; ``rise``/``fall`` override the rates for this step."""
        y = self.y
        up = (self.rise if rise is None else rise) * self.dt
        down = (self.fall if fall is None else fall) * self.dt
        if x > y + up:
            y += up
            self.limited = True
        elif x < y - down:
            y -= down
            self.limited = True
        else:
            y = x
            self.limited = False
        self.y = y
        return y


class LowPass:
    """First-order low-pass, y' = (x - y)/tau, discretised exactly for x held over dt.

    tau = 0 passes the input through. Used on the slip estimate (noise) where a phase lag
    well above the slip loop's crossover is acceptable.
    """

    __slots__ = ("a", "y")

    def __init__(self, tau: float, dt: float, y0: float = 0.0):
        if tau < 0:
            raise ValueError("tau must be >= 0")
        self.a = math.exp(-dt / tau) if tau > 0 else 0.0
        self.y = float(y0)

    def reset(self, y0: float) -> None:
        self.y = float(y0)

    def update(self, x: float) -> float:
        self.y = x + self.a * (self.y - x)
        return self.y


class Notch:
    """Second-order notch at ``f0`` [Hz] with width set by ``q`` (bilinear, pre-warped).

    H(s) = (s^2 + w0^2) / (s^2 + (w0/q) s + w0^2): unit gain at DC and at high frequency,
    zero at f0. Placed on the slip correction it keeps the loop from exciting the 6.9 Hz
    actuation resonance (paper 3.3). f0 = 0 disables it (pass-through).
    """

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "x1", "x2", "y1", "y2", "on")

    def __init__(self, f0: float, q: float, dt: float):
        self.on = f0 > 0
        self.x1 = self.x2 = self.y1 = self.y2 = 0.0
        if not self.on:
            self.b0, self.b1, self.b2, self.a1, self.a2 = 1.0, 0.0, 0.0, 0.0, 0.0
            return
        if not 0 < f0 < 0.5 / dt or q <= 0:
            raise ValueError("notch needs 0 < f0 < Nyquist and q > 0")
        w0 = 2.0 * math.pi * f0
        k = w0 / math.tan(w0 * dt / 2.0)             # pre-warped bilinear constant
        a0 = k * k + k * w0 / q + w0 * w0
        self.b0 = (k * k + w0 * w0) / a0
        self.b1 = 2.0 * (w0 * w0 - k * k) / a0
        self.b2 = self.b0
        self.a1 = self.b1
        self.a2 = (k * k - k * w0 / q + w0 * w0) / a0

    def reset(self, y0: float) -> None:
        """Steady state at ``y0`` (DC gain 1)."""
        self.x1 = self.x2 = self.y1 = self.y2 = float(y0)

    def update(self, x: float) -> float:
        if not self.on:
            return x
        y = (self.b0 * x + self.b1 * self.x1 + self.b2 * self.x2
             - self.a1 * self.y1 - self.a2 * self.y2)
        self.x2, self.x1 = self.x1, x
        self.y2, self.y1 = self.y1, y
        return y
