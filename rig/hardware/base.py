"""What every hardware interface gives the rig's cycle and takes from it.

The cycle (rig/cycle.py) is ros2_control's read -> update -> write: a hardware interface
``read``s the devices (measurements under the DBC's signal names, the age of every
watched frame, the health of the link), the update computes the commands, and the
interface ``write``s them. The rig on a real bus, the simulated rig and the replay of a
log differ only in the interface they are given; the update is one piece of code.

Lifecycle (ros2_control's, reduced to what a rig needs): ``activate()`` just before the
first cycle (a bus drops its start-up backlog there), ``close()`` after the last one.

``Reading`` is one object per interface, refilled in place every cycle (the cycle keeps
no reference to its contents beyond the cycle):

    meas     {signal: value}, every signal the devices send to the rig (SI units)
    ages     {frame: (age_s, limit_s)} for the frames whose staleness the watchdogs judge
    health   {"rejected": {reason: n}, "unknown_ids": n, "bus_errors": n, "bus_off": bool}
             (cumulative counts; rig.safety.watchdogs documents the keys; the cycle adds
             the loop's own "overruns" and "stall_s")
    frames   the frames received this cycle, in arrival order (the log's /can/rx)
    events   [(level, text)] that the interface reports this cycle (before the update's)
    bus_events  [(kind, class, detail)] of the bus interfaces this cycle (rig.can.bus:
             error frames by class, refused sends, kernel drops, a second master, ...;
             the log's /can/events)
The health also carries "second_master" (frames with one of the rig's own IDs from
another sender) and "kernel_drops" (frames the kernel dropped for the rig's socket).
"""
from __future__ import annotations

__all__ = ["HardwareInterface", "Reading", "REJECT_REASONS"]

REJECT_REASONS = ("length", "checksum", "counter", "decode")


class Reading:
    __slots__ = ("meas", "ages", "health", "frames", "events", "bus_events")

    def __init__(self, meas: dict):
        self.meas = meas
        self.ages: dict = {}
        self.health: dict = {"rejected": dict.fromkeys(REJECT_REASONS, 0), "unknown_ids": 0,
                             "bus_errors": 0, "bus_off": False, "second_master": 0,
                             "kernel_drops": 0, "overruns": 0, "stall_s": 0.0}
        self.frames: list = []
        self.events: list = []
        self.bus_events: list = []


class HardwareInterface:
    """Base of the rig's hardware interfaces (see the module docstring).

    ``read(t)`` -> Reading; ``write(commands, cycle, t)`` sends the frames due on loop
    cycle ``cycle`` and returns them (the log's /can/tx: what went to the bus);
    ``write_now(commands, t)`` sends every command frame at once (the run's last word);
    ``fresh(signal, t)`` says whether the frame carrying ``signal`` is within its
    staleness limit. ``stall(seconds)`` blocks the rig's loop (fault injection: on a
    real loop a sleep, in lockstep the scheduler's missed cycles)."""

    name = "hardware"
    reading: Reading          # refilled by every read
    keys: object              # rig.can.dbc.SignalKeys: the measurements and commands by name

    def activate(self) -> None:
        """Just before the first cycle."""

    def read(self, t: float) -> Reading:
        raise NotImplementedError

    def write(self, commands: dict, cycle: int, t: float) -> list:
        raise NotImplementedError

    def write_now(self, commands: dict, t: float) -> list:
        raise NotImplementedError

    def fresh(self, signal: str, t: float) -> bool:
        raise NotImplementedError

    def stall(self, seconds: float) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """After the last cycle."""
