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
from dataclasses import dataclass, field

from rig.sequence.conditions import Condition

__all__ = ["Step", "AbortRule", "Sequence", "KINDS", "record_event", "parse_record_event"]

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

    @property
    def end(self) -> dict:
        out = dict(self.start)
        out.update(self.targets)
        return out

    @property
    def estimate(self) -> float:
        """Duration for the progress bar: a wait's timeout (upper bound), else duration."""
        return self.timeout if self.kind == "wait" else self.duration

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
            return f"ramp {vals(self.targets)} over {self.duration:.3g} s"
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
        """Estimated duration [s]: exact parts, shift expectations, wait timeouts."""
        return sum(s.estimate for s in self.steps)

    @property
    def longest(self) -> float:
        """Upper bound [s]: every wait and shift taking its full timeout."""
        return sum(s.longest for s in self.steps)
