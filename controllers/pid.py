"""Discrete PID controller for the rig's loops (ratio servo, primary speed, slip).

Parallel form, one fixed step ``dt`` [s] given at construction (no clock here)::

    e = r - y
    p = kp * e
    i[k] = i[k-1] + ki * dt * e[k]                 backward Euler, i is in OUTPUT units
    d[k] = a * d[k-1] + kd * (1 - a) * dy[k] / dt   first-order filter, a = tau/(tau+dt)
    u = limit_rate(clamp(p + i + d + ff))

Why these choices:

* Backward Euler for the integrator and for the derivative filter: both stay stable and
  free of ringing for every filter time constant, including tau = 0 (a plain difference),
  which Tustin does not (it rings for tau < dt/2).
* The integrator holds the integral TERM (ki already applied), so a change of ki leaves
  the output unchanged; a change of kp or kd is made bumpless by moving the integrator
  by the opposite amount (``set_gains``).
* The derivative acts on the measurement by default (no kick on reference steps) or on
  the error; a measured rate (e.g. an encoder velocity) may be passed instead of
  differencing the position, then ``dy = rate_ref - rate_meas``.
* Anti-windup, ``"conditional"`` (default): the integrator may run up to the limit but
  not beyond it (the clamp or the rate-limit window) while the error pushes into it;
  so after a long saturation the output leaves the limit as soon as p + i is back inside,
  with no stored excess to unwind. ``"back_calculation"``: i += kt * dt * (u - u_unsat)
  with tracking rate kt [1/s] (default 1/dt, i.e. one step); it also absorbs limits applied
  downstream when the applied value is given to ``track``.
* Bumpless transfer: ``reset(u0, y)`` (on enable) and manual mode set the integrator so
  that the output continues from the actuator value ``u0``; the rate limiter and the
  derivative start from there too.
"""
from __future__ import annotations

import math

__all__ = ["PID", "PIDGains"]

_INF = math.inf


class PIDGains:
    """Gains and limits of one PID, plain floats (units are those of the loop)."""

    __slots__ = ("kp", "ki", "kd", "tau_d", "u_min", "u_max", "rate_max",
                 "d_on_measurement", "anti_windup", "kt")

    def __init__(self, kp: float = 0.0, ki: float = 0.0, kd: float = 0.0,
                 tau_d: float = 0.0, u_min: float = -_INF, u_max: float = _INF,
                 rate_max: float = _INF, d_on_measurement: bool = True,
                 anti_windup: str = "conditional", kt: float | None = None):
        if anti_windup not in ("conditional", "back_calculation"):
            raise ValueError(f"anti_windup must be conditional or back_calculation, "
                             f"got {anti_windup!r}")
        if not u_min <= u_max:
            raise ValueError(f"u_min {u_min} > u_max {u_max}")
        if tau_d < 0 or rate_max <= 0:
            raise ValueError("tau_d must be >= 0 and rate_max > 0")
        self.kp, self.ki, self.kd, self.tau_d = float(kp), float(ki), float(kd), float(tau_d)
        self.u_min, self.u_max, self.rate_max = float(u_min), float(u_max), float(rate_max)
        self.d_on_measurement = bool(d_on_measurement)
        self.anti_windup = anti_windup
        self.kt = None if kt is None else float(kt)

    def copy(self, **changes) -> "PIDGains":
        values = {name: getattr(self, name) for name in self.__slots__}
        values.update(changes)
        return PIDGains(**values)


class PID:
    """One discrete PID loop; ``update`` once per step of ``dt`` seconds.

    Modes: auto (the control law) and manual (the output follows ``set_manual``'s value,
    the integrator tracks it, so the return to auto is bumpless).
    """

    __slots__ = ("dt", "g", "_a", "_b", "_kt", "i", "d", "u", "e", "p", "ff", "u_unsat",
                 "saturated", "auto", "u_manual", "_y_prev", "_have_prev")

    def __init__(self, gains: PIDGains, dt: float):
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.i = self.d = self.u = self.e = self.p = self.ff = self.u_unsat = 0.0
        self.saturated = False
        self.auto = True
        self.u_manual = 0.0
        self._y_prev = 0.0
        self._have_prev = False
        self._apply_gains(gains.copy())   # own copy: set_limits must not touch the config

    # -- configuration ---------------------------------------------------------------
    def _apply_gains(self, g: PIDGains) -> None:
        self.g = g
        self._a = g.tau_d / (g.tau_d + self.dt)          # derivative filter pole
        self._b = g.kd / (g.tau_d + self.dt)             # kd (1 - a) / dt
        self._kt = (1.0 / self.dt) if g.kt is None else g.kt

    def set_gains(self, gains: PIDGains) -> None:
        """New gains without a bump: the integrator absorbs the change of p and d.

        The sum p + i + d + ff (and so the output) is the same just after the change;
        the derivative state is rescaled by the ratio of the kd (cleared if kd was 0).
        """
        total = self.p + self.i + self.d + self.ff
        old_kd = self.g.kd
        self._apply_gains(gains.copy())
        self.d = self.d * (gains.kd / old_kd) if old_kd != 0.0 else 0.0
        self.p = gains.kp * self.e
        self.i = total - self.p - self.d - self.ff

    def set_limits(self, u_min: float, u_max: float) -> None:
        """Change the output limits (e.g. a floor that depends on the operating point)."""
        if not u_min <= u_max:
            raise ValueError(f"u_min {u_min} > u_max {u_max}")
        self.g.u_min, self.g.u_max = float(u_min), float(u_max)

    # -- modes -----------------------------------------------------------------------
    def reset(self, u0: float = 0.0, y: float | None = None, r: float | None = None,
              ff: float = 0.0) -> None:
        """Bumpless start: the next output continues from actuator value ``u0``.

        ``y`` (and ``r``) are the current measurement (and reference): the integrator is
        set to u0 - kp e - ff, the derivative state is cleared and starts from ``y``.
        """
        self.d = 0.0
        self.ff = ff
        if y is not None:
            self._y_prev = float(y)
            self._have_prev = True
            self.e = (float(r) - float(y)) if r is not None else 0.0
        else:
            self._have_prev = False
            self.e = 0.0
        self.p = self.g.kp * self.e
        self.i = u0 - self.p - ff
        self.u = self.u_unsat = float(u0)
        self.saturated = False

    def set_manual(self, u: float) -> None:
        """Manual mode: the output is ``u`` (limits still apply); auto resumes bumplessly."""
        self.auto = False
        self.u_manual = float(u)

    def set_auto(self) -> None:
        self.auto = True

    # -- the step --------------------------------------------------------------------
    def update(self, r: float, y: float, ff: float = 0.0, rate_ref: float | None = None,
               rate_meas: float | None = None) -> float:
        """One step: reference ``r``, measurement ``y``, feed-forward ``ff`` -> output.

        ``rate_meas`` (and ``rate_ref``, default 0) replace the differenced measurement in
        the derivative term when the loop has a measured rate.
        """
        g = self.g
        e = r - y
        # derivative input, per second
        if rate_meas is not None:
            dy = (0.0 if rate_ref is None else rate_ref) - rate_meas
        elif self._have_prev:
            if g.d_on_measurement:
                dy = -(y - self._y_prev) / self.dt
            else:
                dy = (e - self.e) / self.dt
        else:
            dy = 0.0
        self._y_prev = y
        self._have_prev = True
        a = self._a
        d = a * self.d + (1.0 - a) * g.kd * dy
        p = g.kp * e
        u_prev = self.u
        lo = g.u_min
        hi = g.u_max
        step = g.rate_max * self.dt
        if u_prev - step > lo:
            lo = u_prev - step
        if u_prev + step < hi:
            hi = u_prev + step
        if lo > hi:                      # limits moved past the rate window: limits win
            lo = hi = g.u_max if lo > g.u_max else g.u_min

        if not self.auto:
            u_unsat = self.u_manual
            u = hi if u_unsat > hi else (lo if u_unsat < lo else u_unsat)
            i = u - p - d - ff           # tracking: auto continues from u
        else:
            i_old = self.i
            i = i_old + g.ki * self.dt * e
            u_unsat = p + i + d + ff
            u = hi if u_unsat > hi else (lo if u_unsat < lo else u_unsat)
            if u != u_unsat:
                if g.anti_windup == "conditional":
                    # integrate only up to the limit, never beyond it (and never back)
                    if (u_unsat - u) * e * g.ki > 0.0:
                        rest = p + d + ff
                        if u_unsat > u:
                            i = max(i_old, u - rest)
                        else:
                            i = min(i_old, u - rest)
                        u_unsat = rest + i
                        u = hi if u_unsat > hi else (lo if u_unsat < lo else u_unsat)
                else:
                    i += self._kt * self.dt * (u - u_unsat)
        self.e, self.p, self.i, self.d, self.ff = e, p, i, d, ff
        self.u_unsat = u_unsat
        self.saturated = u != u_unsat
        self.u = u
        return u

    def track(self, u_applied: float) -> None:
        """The value actually applied downstream (after limits this PID does not know).

        Conditional mode: the integrator is set so that p + i + d + ff = u_applied, the
        output continues from there (no windup against the external limit).
        Back-calculation: i += kt dt (u_applied - (p + i + d + ff)).
        """
        total = self.p + self.i + self.d + self.ff
        if u_applied == total:
            return
        if self.g.anti_windup == "back_calculation":
            self.i += self._kt * self.dt * (u_applied - total)
        else:
            self.i = u_applied - (self.p + self.d + self.ff)
        self.u = u_applied
        self.saturated = True

    def internals(self, prefix: str, out: dict) -> None:
        """Write e, p, i, d, u and the saturation flag (0/1) into ``out`` under ``prefix``."""
        out[prefix + "e"] = self.e
        out[prefix + "p"] = self.p
        out[prefix + "i"] = self.i
        out[prefix + "d"] = self.d
        out[prefix + "u"] = self.u
        out[prefix + "sat"] = 1.0 if self.saturated else 0.0
