"""What a loaded sequence is: a flat list of steps with every setpoint value known.

Why flat and precomputed: setpoints change only by the sequence's own steps (waits and
shifts wait for signals but change nothing while they wait), so the setpoints at the
start of every step are known at load time. The limit check runs over them before any
frame is sent, `rig check` prints the durations, and the executor only interpolates.
`repeat` is unrolled here: step i/N counts what actually runs; a `drive_cycle` becomes
the `set` of its vehicle and modes and the `profile` of its schedule (rig/procedures).

Measurement windows (`record`) are marked on /rig/events by two events whose text is
``record start {JSON}`` and ``record end {JSON}`` (record_event / parse_record_event, the
one format the executor writes and `rig analyze` reads): the window's name, its start,
planned duration and end in sequence time [s], whether the `steady` step before it found
the rig steady (null: no steady step since the last window), and ``cut`` (why) when the
sequence ended inside the window.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from rig.sequence.conditions import Condition

__all__ = ["Step", "AbortRule", "Sequence", "KINDS", "record_event", "parse_record_event",
           "ramp_fraction"]

KINDS = ("set", "ramp", "hold", "wait", "shift", "steady", "record", "profile", "drive_cycle",
         "repeat")
RECORD_START, RECORD_END = "record start ", "record end "


def record_event(which: str, payload: dict) -> str:
    """The /rig/events text of a measurement window's start or end (``which``)."""
    head = RECORD_START if which == "start" else RECORD_END
    return head + json.dumps(payload, sort_keys=True, allow_nan=False)


def parse_record_event(text: str) -> tuple[str, dict] | None:
    """("start" | "end", payload) of a record event's text, None for any other text."""
    for which, head in (("start", RECORD_START), ("end", RECORD_END)):
        if text.startswith(head + "{"):
            try:
                payload = json.loads(text[len(head):])
            except ValueError:
                return None
            return (which, payload) if isinstance(payload, dict) else None
    return None


def ramp_fraction(elapsed: float, duration: float, rounded: float) -> float:
    """How far (0..1) a ramp of ``duration`` [s] is after ``elapsed`` [s]: linear, or with
    its corners rounded over ``rounded`` [s] (at most half the ramp) by a raised-cosine
    blend of the rate, w(s) = (1 - cos(pi s / rounded)) / 2 at each end and 1 between
    (the rate fades in at the start and out at the end, so the setpoint's slope and its
    change are continuous: a speed ramp ends with no acceleration and so no inertia
    torque left). The rate's peak is the ramp's mean over ``duration - rounded``."""
    if elapsed <= 0.0:
        return 0.0
    if elapsed >= duration:
        return 1.0
    tr = min(rounded, 0.5 * duration)
    if tr <= 0.0:
        return elapsed / duration

    def area(s: float) -> float:          # the integral of w from 0 to s (s <= ramp end)
        if s <= tr:
            return 0.5 * s - tr / (2.0 * math.pi) * math.sin(math.pi * s / tr)
        return 0.5 * tr + (s - tr)
    whole = duration - tr
    if elapsed <= duration - tr:
        return area(elapsed) / whole
    return 1.0 - area(duration - elapsed) / whole


@dataclass(frozen=True)
class Step:
    """One step as it runs. Times in s; setpoint values in the units of SETPOINTS."""
    index: int                    # 0-based position in Sequence.steps
    name: str                     # display name ("cycle 2/3: up" inside a repeat)
    kind: str                     # set | ramp | hold | wait | shift | steady | record | profile
    label: str                    # where it is written: "steps[2].repeat.steps[0] 'up'"
    line: int                     # line of the step in the file
    start: dict                   # every setpoint at the step start
    targets: dict                 # setpoint -> value at the end (set, ramp, shift)
    duration: float = 0.0         # set 0, ramp/hold exact, shift kinematic expectation
    timeout: float | None = None  # wait and shift: longest wait
    until: Condition | None = None  # wait: the condition; shift: r_g within tolerance
    on_timeout: str = "abort"     # abort | continue
    tolerance: float = 0.0        # shift: |r_g - target| that counts as arrived
    steady: tuple = ()            # steady: ((signal, largest spread), ...) [signal's unit]
    record: str = ""              # record: the window's name
    series: object = None         # profile: rig.sequence.profile.Series (times from 0)
    rounded: float = 0.0          # ramp: its corners rounded over this [s] (ramp_fraction)

    @property
    def end(self) -> dict:
        out = dict(self.start)
        out.update(self.targets)
        return out

    @property
    def nominal(self) -> float:
        """The step's nominal duration [s]: a time-bound step's own, a shift's kinematic
        expectation, a steady step's window; a wait none (it ends when its condition
        holds, as planned at once)."""
        return 0.0 if self.kind == "wait" else self.duration

    @property
    def longest(self) -> float:
        """Upper bound of the step's duration (a wait or shift may take its timeout)."""
        return self.timeout if self.timeout is not None else self.duration

    def describe(self) -> str:
        """One line for `rig check` and logs."""
        def vals(d: dict) -> str:
            return ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in d.items())
        if self.kind == "set":
            return f"set {vals(self.targets)}"
        if self.kind == "ramp":
            rounded = f", corners rounded over {self.rounded:.3g} s" if self.rounded else ""
            return f"ramp {vals(self.targets)} over {self.duration:.3g} s{rounded}"
        if self.kind == "hold":
            return f"hold {self.duration:.3g} s"
        if self.kind == "wait":
            return f"wait until {self.until.text} (timeout {self.timeout:.3g} s, then {self.on_timeout})"
        if self.kind == "steady":
            within = ", ".join(f"{k} within {v:g}" for k, v in self.steady)
            return (f"steady: {within} for {self.duration:.3g} s (timeout {self.timeout:.3g} s, "
                    f"then {self.on_timeout})")
        if self.kind == "record":
            return f"record '{self.record}' for {self.duration:.3g} s"
        if self.kind == "profile":
            cols = ", ".join(self.series.columns)
            return (f"profile {cols}: {len(self.series.times)} samples over "
                    f"{self.duration:.3g} s")
        return (f"shift r_g {self.start['r_g']:g} -> {self.targets['r_g']:g} at "
                f"{self.targets['shift_rate'] * 1e3:g} mm/s, about {self.duration:.3g} s "
                f"(timeout {self.timeout:.3g} s)")


@dataclass(frozen=True)
class AbortRule:
    """Abort the sequence when ``condition`` holds; ``reason`` is what the operator reads."""
    condition: Condition
    reason: str
    line: int


@dataclass(frozen=True)
class Sequence:
    name: str
    description: str
    file: str
    initial: dict                 # every setpoint before the first step
    aborts: tuple[AbortRule, ...]
    steps: tuple[Step, ...]
    text: str = field(default="", repr=False, compare=False)   # the file as read (logs)

    @property
    def total(self) -> float:
        """The nominal duration [s], the sum of the steps' nominal durations (Step.nominal).
        The one total `rig check`, the progress bar and the run's summary show; ``longest``
        is the worst case beside it."""
        return sum(s.nominal for s in self.steps)

    @property
    def longest(self) -> float:
        """The worst case [s]: every wait, shift and steady step taking its full timeout."""
        return sum(s.longest for s in self.steps)

    @property
    def schedule(self) -> tuple[float, ...]:
        """The nominal start of every step [s from the sequence's start]."""
        out, t = [], 0.0
        for s in self.steps:
            out.append(t)
            t += s.nominal
        return tuple(out)
