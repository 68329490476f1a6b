"""The lockstep scheduler: the simulated devices and the rig in one process, one tick at
a time, on one simulated clock.

One tick of dt: the devices publish their feedback (the frames due at this tick, from
the plant's state), the rig runs its cycle (read -> update -> write: rig/cycle.py), the
devices take the commands and the plant steps. Deterministic: two runs of the same
sequence log the same messages. A rig loop stall (fault injection) makes the rig miss
ticks while the plant goes on: the rig's next cycle sees the stall as a real loop would
(its lateness, ``stall_us``, the missed count).
"""
from __future__ import annotations

from rig.loop import CycleInfo

__all__ = ["LockstepScheduler"]


class LockstepScheduler:
    """``tick(info)`` for rig.loop.Loop; ``devices`` has publish / receive(t) / advance
    (rig.sim.node.SimNode, or the same wrapped in its faults), ``rig`` a RigCycle whose
    hardware blocks through ``stall`` (DbcHardware(stall=scheduler.stall))."""

    def __init__(self, dt: float, devices=None, rig=None):
        self.dt = dt
        self.devices, self.rig = devices, rig
        self.rig_info = CycleInfo(round(dt * 1e9))
        self.rig_cycles = 0
        self.missed = 0
        self._stall_ticks = 0
        self._stall_us = 0.0

    def stall(self, seconds: float) -> None:
        """The rig misses cycles, the plant does not."""
        self._stall_ticks += max(1, round(seconds / self.dt))

    def tick(self, info: CycleInfo) -> bool:
        dev = self.devices
        dev.publish()
        if self._stall_ticks > 0:
            self._stall_ticks -= 1
            self.missed += 1
            if self._stall_ticks == 0:
                self.rig_info.stall_us = self._stall_us
                self._stall_us = 0.0
            go = True
        else:
            ri = self.rig_info           # the rig's view: its own cycle count, missed ticks
            ri.cycle = self.rig_cycles
            ri.t_ns, ri.t = info.t_ns, info.t
            ri.lateness_us = ri.stall_us + info.lateness_us   # (paced: the wall's lateness)
            ri.compute_us, ri.overrun, ri.overruns = info.compute_us, info.overrun, info.overruns
            ri.missed = self.missed
            go = self.rig.cycle(ri)
            ri.stall_us = 0.0
            self.rig_cycles += 1
            if self._stall_ticks > 0:
                self._stall_us = (self._stall_ticks + 1) * self.dt * 1e6
        dev.receive(dev.t)
        dev.advance()
        return go
