"""Run a loaded Sequence, one loop cycle at a time: pure and deterministic.

Why no clock: the rig's loop owns time (simulated in lockstep, monotonic on the real
rig) and passes it in; the same t and signals always give the same setpoints, so two
lockstep runs log the same messages and tests need no sleeping.

A ramp is linear, or rounded at its corners (model.ramp_fraction). Time-bound steps
(set, ramp, hold, record, profile) end exactly at start + duration and
the next step starts there, even inside a cycle, so the schedule does not drift with dt.
Condition-bound steps (wait, shift, steady) end at the cycle that sees the condition.

`steady` keeps, per signal, the maximum and the minimum over the sliding window of its
last ``for`` seconds in two monotonic deques (each sample enters and leaves each deque
once: O(1) per cycle and signal, amortised); the window counts only from the step's
start and from the last cycle the signal was missing or not a number. `record` writes
its window's start and end as events (rig.sequence.model.record_event); `profile`
interpolates its samples linearly, walking an index forward (O(1) per cycle). Abort rules are
evaluated at every cycle before the steps advance. After the end (done or aborted) the
setpoints stay where they were: stopping the rig is the safety supervisor's job.
"""
from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

from rig.sequence.model import Sequence, Step, ramp_fraction, record_event

__all__ = ["SequenceRunner", "Status"]


class Status(NamedTuple):
    """Where the sequence is. Times in s from the first update."""
    index: int              # 0-based step index (== count when completed)
    count: int              # number of steps (repeat unrolled)
    name: str               # current step's name ('' when completed)
    elapsed: float          # since the sequence started (frozen at the end)
    step_elapsed: float     # since the current step started
    total: float            # the nominal total (Sequence.total: fixed for the whole run)
    done: bool              # completed or aborted
    abort_reason: str | None  # why it aborted; None while running or when completed
    position: float = 0.0   # where the run is in the nominal schedule [s] (0 .. total)

    @property
    def completed(self) -> bool:
        return self.done and self.abort_reason is None

    @property
    def progress(self) -> float:
        """Fraction 0..1 of the nominal schedule for a progress bar: the current step's
        nominal start plus its elapsed time up to its nominal duration (a wait that takes
        longer holds the bar where it is; the total never moves)."""
        if self.done:
            return 1.0
        return min(1.0, self.position / self.total) if self.total > 0 else 0.0


class SequenceRunner:
    """``update(t, signals) -> (setpoints, events, status)`` once per loop cycle.

    ``signals``: measurements and estimates by COMMON name (omega_p, nu, r_g, ...).
    ``setpoints``: a fresh dict of every setpoint (SETPOINTS names) for the controllers.
    ``events``: lines for /rig/events (empty on most cycles).
    ``dt`` [s] is the loop period: time comparisons allow dt/1000 of rounding, so a step
    of 5 s ends on cycle 5000 even when t is summed from float steps.
    """

    def __init__(self, seq: Sequence, dt: float):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.seq = seq
        self.dt = float(dt)
        self._eps = self.dt * 1e-3
        self._steps = seq.steps
        self._n = len(seq.steps)
        self._aborts = tuple((r.condition.test, r.reason, r.condition.text) for r in seq.aborts)
        self._total = seq.total
        self._schedule = seq.schedule        # nominal start of each step
        self._sp = dict(seq.initial)
        self._t0: float | None = None
        self._t = 0.0
        self._i = 0
        self._start = 0.0            # absolute start time of the current step
        self._started = False        # current step's start actions done
        self._ramp: tuple = ()       # (key, start, target, lo, hi) of the current ramp
        self._win: list = []         # steady: per signal [name, tol, maxq, minq, bad_t]
        self._steady: bool | None = None  # the last steady step: found steady (None: none)
        self._rec: dict | None = None     # the open record window's payload
        self._k = 0                  # profile: index of the segment's first sample
        self._done = False
        self._t_end = 0.0            # when it completed or aborted
        self._reason: str | None = None
        self._status: Status | None = None

    # -- the cycle ----------------------------------------------------------------------
    def update(self, t: float, signals: dict) -> tuple[dict, list[str], Status]:
        events: list[str] = []
        if self._t0 is None:
            self._t0 = self._start = t
            events.append(f"sequence '{self.seq.name}' started: {self._n} steps, nominal "
                          f"{self._total:.1f} s, at most {self.seq.longest:.1f} s")
        if t < self._t:
            t = self._t              # time never runs backwards here
        self._t = t
        if self._done:
            return dict(self._sp), events, self._make_status(t)
        sp = self._sp
        for test, reason, text in self._aborts:
            try:
                fired = test(signals, sp)
            except (TypeError, ValueError):
                fired = False        # a non-numeric signal: not judged (watchdogs are)
            if fired:
                self._abort(events, f"{reason} ({text})")
                return dict(sp), events, self._make_status(t)
        while not self._done:
            if not self._advance(t, signals, events):
                break
        return dict(sp), events, self._make_status(t)

    @property
    def status(self) -> Status | None:
        """The status of the last update (None before the first)."""
        return self._status

    @property
    def setpoints(self) -> dict:
        return dict(self._sp)

    # -- steps --------------------------------------------------------------------------
    def _label(self, step: Step) -> str:
        return f"step {step.index + 1}/{self._n} '{step.name}'"

    def _begin(self, step: Step, events: list[str]) -> None:
        self._started = True
        events.append(f"{self._label(step)} started")
        sp = self._sp
        kind = step.kind
        if kind in ("set", "shift"):
            sp.update(step.targets)
        elif kind == "ramp":
            self._ramp = tuple((k, float(step.start[k]), float(v),
                                min(step.start[k], v), max(step.start[k], v))
                               for k, v in step.targets.items())
        elif kind == "steady":
            self._win = [[name, tol, deque(), deque(), self._start]
                         for name, tol in step.steady]
        elif kind == "record":
            self._rec = {"name": step.record, "start": round(self._start - self._t0, 6),
                         "planned": step.duration, "steady": self._steady}
            self._steady = None
            events.append(record_event("start", self._rec))
        elif kind == "profile":
            self._k = 0
            sp.update(step.series.row(0))

    def _finish(self, step: Step, end: float, events: list[str], note: str = "") -> None:
        if step.kind in ("ramp", "profile"):
            self._sp.update(step.targets)          # exactly the target
        elif step.kind == "steady":
            self._steady = not note
            self._win = []
        elif step.kind == "record":
            rec, self._rec = self._rec, None
            rec.update(end=round(end - self._t0, 6), duration=round(end - self._start, 6))
            events.append(record_event("end", rec))
        if note:
            events.append(f"{self._label(step)} {note}")
        else:
            events.append(f"{self._label(step)} completed after {end - self._start:.3f} s")
        self._i += 1
        self._start = end
        self._started = False
        if self._i >= self._n:
            self._done = True
            self._t_end = end
            events.append(f"sequence '{self.seq.name}' completed in {end - self._t0:.3f} s")

    def _abort(self, events: list[str], reason: str) -> None:
        if self._rec is not None:                  # a window cut short: its end, so marked
            rec, self._rec = self._rec, None
            rec.update(end=round(self._t - self._t0, 6),
                       duration=round(self._t - self._start, 6), cut="aborted: " + reason)
            events.append(record_event("end", rec))
        self._done = True
        self._t_end = self._t
        self._reason = reason
        where = self._label(self._steps[self._i]) if self._i < self._n else "the end"
        events.append(f"sequence '{self.seq.name}' aborted in {where}: {reason}")

    def _advance(self, t: float, signals: dict, events: list[str]) -> bool:
        """Run the current step at time t; True when it ended and the next may start."""
        step = self._steps[self._i]
        if not self._started:
            self._begin(step, events)
        elapsed = t - self._start
        kind = step.kind
        if kind == "set":
            self._finish(step, self._start, events)
            return True
        if kind in ("ramp", "hold", "record", "profile"):
            if elapsed + self._eps >= step.duration:
                self._finish(step, self._start + step.duration, events)
                return True
            if kind == "ramp":
                frac = ramp_fraction(elapsed, step.duration, step.rounded)
                sp = self._sp
                for key, a, b, lo, hi in self._ramp:
                    v = a + (b - a) * frac
                    sp[key] = lo if v < lo else hi if v > hi else v
            elif kind == "profile":
                self._profile(step.series, elapsed)
            return False
        if kind == "steady":
            return self._steady_step(step, t, elapsed, signals, events)
        # wait, shift: a condition with a timeout
        try:
            ok = step.until.test(signals, self._sp)
        except (TypeError, ValueError):
            ok = False
        if ok:
            self._finish(step, t, events)
            return True
        if elapsed + self._eps >= step.timeout:
            what = (f"waiting for '{step.until.text}'" if kind == "wait"
                    else f"shifting to r_g {step.targets['r_g']:g} ({step.until.text})")
            if step.on_timeout == "continue":
                self._finish(step, t, events, f"timed out after {step.timeout:g} s {what}; continuing")
                return True
            self._abort(events, f"{self._label(step)} timed out after {step.timeout:g} s {what}")
            return False
        return False

    def _profile(self, series, elapsed: float) -> None:
        times = series.times
        k = self._k
        last = len(times) - 2
        while k < last and times[k + 1] <= elapsed:
            k += 1
        self._k = k
        t0, t1 = times[k], times[k + 1]
        f = (elapsed - t0) / (t1 - t0)
        f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)
        sp = self._sp
        for key, v in series.columns.items():
            a = v[k]
            sp[key] = a + (v[k + 1] - a) * f

    def _steady_step(self, step: Step, t: float, elapsed: float, signals: dict,
                     events: list[str]) -> bool:
        """One cycle of a steady step: True when every signal's spread over the last
        ``for`` seconds is within its tolerance."""
        window = step.duration
        edge = t - window - self._eps           # samples before this left the window
        ok = True
        for w in self._win:
            name, tol, hi, lo = w[0], w[1], w[2], w[3]
            v = signals.get(name)
            if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
                hi.clear()
                lo.clear()
                w[4] = t                         # a gap: the window starts again
                ok = False
                continue
            while hi and hi[-1][1] <= v:
                hi.pop()
            hi.append((t, v))
            while lo and lo[-1][1] >= v:
                lo.pop()
            lo.append((t, v))
            while hi[0][0] < edge:
                hi.popleft()
            while lo[0][0] < edge:
                lo.popleft()
            if hi[0][1] - lo[0][1] > tol:
                ok = False
            if t - w[4] + self._eps < window:
                ok = False
        if ok:
            self._finish(step, t, events)
            return True
        if elapsed + self._eps >= step.timeout:
            what = "; ".join(f"{w[0]} spread {w[2][0][1] - w[3][0][1]:.4g} within {w[1]:g}"
                             if w[2] else f"{w[0]} missing" for w in self._win)
            text = f"timed out after {step.timeout:g} s waiting for steady ({what})"
            if step.on_timeout == "continue":
                self._finish(step, t, events, f"{text}; continuing")
                return True
            self._abort(events, f"{self._label(step)} {text}")
        return False

    def _make_status(self, t: float) -> Status:
        i = self._i
        if self._done:
            elapsed = self._t_end - self._t0
            st = Status(i, self._n, self._steps[i].name if i < self._n else "", elapsed,
                        max(0.0, self._t_end - self._start), self._total, True, self._reason,
                        self._total)
        else:
            step = self._steps[i]
            step_el = max(0.0, t - self._start)
            at = self._schedule[i] + (step_el if step_el < step.nominal else step.nominal)
            st = Status(i, self._n, step.name, t - self._t0, step_el, self._total, False,
                        None, at)
        self._status = st
        return st
