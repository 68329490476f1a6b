"""A log played back as the rig's hardware: the devices' frames of each logged cycle,
through the same DBC device layer, for the replay of a run (rig/replay/controllers.py).

The player is the DBC hardware interface (rig.hardware.DbcHardware) on a bus that holds
one logged cycle's /can/rx frames at a time: the measurements, frame ages and health
the rig's update sees in a replay come out of the very code that made them in the run.
What the update commands is compared by the replay (the cycle's ``commands``) and never
encoded nor sent.
"""
from __future__ import annotations

from rig.hardware.dbc import DbcHardware

__all__ = ["LogPlayer", "LogBus"]

_COUNTS = ("rx", "tx", "echo", "tx_errors", "rx_errors", "error_frames", "bus_off", "backlog",
           "second_master", "kernel_drops")


class LogBus:
    """The frames of one logged cycle, as rig.can.bus.CanBus's recv_all gives them; what
    is sent is accepted and kept in ``sent`` for the cycle."""

    def __init__(self):
        self.frames: list = []
        self.sent: list = []
        self.counts = dict.fromkeys(_COUNTS, 0)

    def recv_all(self, limit=None) -> list:
        frames, self.frames = self.frames, []
        self.counts["rx"] += len(frames)
        return frames

    def send_all(self, msgs) -> list:
        self.sent = msgs
        return msgs

    def discard_pending(self) -> int:
        return 0

    def events(self) -> list:
        return []

    def bus_events(self) -> list:
        return []

    def close(self) -> None:
        pass


class LogPlayer(DbcHardware):
    """``LogPlayer(can_cfg, dt)``; before each cycle ``load(frames)`` with the cycle's
    logged frames (rig.replay.logfile.Frame objects)."""

    name = "log"

    def __init__(self, can_cfg, dt: float):
        super().__init__(can_cfg, LogBus(), dt, stall=_no_stall)

    def load(self, frames: list) -> None:
        self.bus.frames = frames

    def write(self, commands: dict, cycle: int, t: float) -> list:
        """The commands stay with the replay (RigCycle.commands): no frame is made."""
        return []

    def write_now(self, commands: dict, t: float) -> list:
        return []


def _no_stall(seconds: float) -> None:
    """A replayed loop has the logged timing: a stall is in the log already."""
