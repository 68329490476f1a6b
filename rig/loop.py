"""The fixed-step loop driver: absolute deadlines, timing per cycle, stall resync.

It knows nothing of what a cycle does: ``Loop(clock, cfg).run(cycle)`` calls
``cycle(info) -> bool`` once per deadline until it returns False (or ``stop()``).
Two clocks share one interface:

- ``RealClock``: CLOCK_MONOTONIC, absolute deadlines t0 + k dt; it sleeps until
  deadline - spin_us (clock_nanosleep TIMER_ABSTIME) and spins the rest. Lateness is
  wake-up minus deadline.
- ``LockstepClock``: simulated time t = k dt (ns integers, exact). ``fast=True``
  never sleeps and its lateness and compute time are those of the simulated clock
  (zero), so two fast runs report identical CycleInfo (the wall compute time still goes
  into ``stats()``). Paced (``fast=False``) it sleeps to the wall clock, and the
  CycleInfo's lateness and compute time are the wall's (``paced``: what /rig/timing
  logs, so a paced run's timing channel is not deterministic, every other channel is);
  a paced run that cannot keep up re-anchors to the wall and counts how far it fell
  behind (``behind_ns``). Overruns and missed deadlines stay the simulated clock's (none):
  the supervisor judges them, and the run's course must not depend on the machine.

A cycle whose work runs past the next deadline is an overrun (counted). A wake-up
later than ``stall_resync_ms`` after its deadline (the VM was preempted, or a cycle
stalled) is a stall: every deadline that passed is skipped and counted as missed,
the grid restarts at the wake-up (no burst of catch-up cycles), and the cycle gets
``stall_us`` so the watchdogs can judge. Smaller lateness is caught up on the
original grid.

Nothing in the cycle path allocates beyond integers, does I/O or formats text:
timing goes into preallocated ring buffers; percentiles are computed by ``stats()``
after the run.
"""
from __future__ import annotations

import time
from array import array
from typing import Callable

from rig.rt import LoopConfig, sleep_until_ns

__all__ = ["CycleInfo", "Loop", "LockstepClock", "LoopConfig", "RealClock", "run"]


class CycleInfo:
    """Timing of the cycle being run. ONE object, updated in place every cycle: read
    the fields during the cycle, copy what must be kept."""
    __slots__ = ("cycle", "t_ns", "t", "dt_ns", "lateness_us", "compute_us", "overrun",
                 "overruns", "missed", "skipped", "stall_us", "stalls")

    def __init__(self, dt_ns: int):
        self.cycle = 0          # index of this cycle, 0-based, cycles actually run
        self.t_ns = 0           # rig clock at this cycle's deadline [ns] (log time)
        self.t = 0.0            # [s] since the first cycle's deadline
        self.dt_ns = dt_ns      # nominal step [ns]
        self.lateness_us = 0.0  # wake-up minus deadline [us] (this cycle)
        self.compute_us = 0.0   # work time of the PREVIOUS cycle [us]
        self.overrun = False    # the previous cycle's work ran past its next deadline
        self.overruns = 0       # running total of overruns
        self.missed = 0         # running total of deadlines skipped after stalls
        self.skipped = 0        # deadlines skipped just before this cycle (0 normally)
        self.stall_us = 0.0     # > 0 on the first cycle after a stall: how late it woke
        self.stalls = 0         # running total of stalls

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}


class RealClock:
    """CLOCK_MONOTONIC with absolute sleep then spin. ``now``/``sleep_until`` are
    injectable (tests use a fake clock; no test depends on real timing)."""
    deterministic = False

    def __init__(self, dt: float, spin_us: float = 200.0,
                 now: Callable[[], int] = time.monotonic_ns,
                 sleep_until: Callable[[int], None] = sleep_until_ns):
        self.dt_ns = round(dt * 1e9)
        self.spin_ns = round(spin_us * 1e3)
        self.now_ns = now
        self._sleep_until = sleep_until

    @classmethod
    def from_config(cls, cfg: LoopConfig) -> "RealClock":
        return cls(cfg.dt, cfg.spin_us)

    def start(self) -> int:
        """The first deadline: now (the grid is anchored at the start)."""
        return self.now_ns()

    def wait_until(self, deadline_ns: int) -> int:
        """Return the wake-up time [ns], never before ``deadline_ns``."""
        now = self.now_ns
        wake_at = deadline_ns - self.spin_ns
        if now() < wake_at:
            self._sleep_until(wake_at)
        t = now()
        while t < deadline_ns:
            t = now()
        return t

    def resync(self, wake_ns: int) -> int:
        """After a stall the grid restarts at the wake-up."""
        return wake_ns


class LockstepClock:
    """Simulated time t = k dt from 0. ``fast``: never sleeps; else paces to wall time
    (and, paced, re-anchors to the wall after a stall instead of racing to catch up;
    simulated time is never skipped, so the run stays deterministic). Paced, ``late_ns``
    is this cycle's wake-up minus its wall deadline and ``behind_ns`` the wall time lost
    to re-anchoring so far."""
    deterministic = True

    def __init__(self, dt: float, fast: bool = True, stall_resync_ms: float = 5.0,
                 wall_now: Callable[[], int] = time.monotonic_ns,
                 wall_sleep_until: Callable[[int], None] = sleep_until_ns):
        self.dt_ns = round(dt * 1e9)
        self.fast = fast
        self.paced = not fast
        self._t = 0
        self._resync_ns = round(stall_resync_ms * 1e6)
        self._wall_now = wall_now
        self._wall_sleep_until = wall_sleep_until
        self._wall0 = 0
        self.late_ns = 0
        self.behind_ns = 0

    def now_ns(self) -> int:
        return self._t

    def start(self) -> int:
        self._t = 0
        self._wall0 = self._wall_now()
        self.late_ns = self.behind_ns = 0
        return 0

    def wait_until(self, deadline_ns: int) -> int:
        if not self.fast:
            target = self._wall0 + deadline_ns
            wall = self._wall_now()
            if wall - target > self._resync_ns:
                self._wall0 += wall - target      # behind the wall: re-anchor, no burst
                self.behind_ns += wall - target
            elif wall < target:
                self._wall_sleep_until(target)
                wall = self._wall_now()
            self.late_ns = wall - target
        self._t = deadline_ns
        return deadline_ns

    def resync(self, wake_ns: int) -> int:  # pragma: no cover - lockstep is never late
        return wake_ns


class Loop:
    """Fixed-step driver. ``run(cycle)`` returns ``stats()``; ``stop()`` (e.g. from a
    signal handler) ends the run after the current cycle."""

    def __init__(self, clock, stall_resync_ms: float = 5.0, stats_capacity: int = 1 << 16,
                 wall_ns: Callable[[], int] = time.perf_counter_ns):
        self.clock = clock
        self.dt_ns = clock.dt_ns
        self.resync_ns = round(stall_resync_ms * 1e6)
        if self.resync_ns < self.dt_ns:
            raise ValueError("stall_resync_ms must be at least one step")
        self.info = CycleInfo(self.dt_ns)
        self._cap = int(stats_capacity)
        zeros = bytes(8 * self._cap)
        self._late = array("q", zeros)      # lateness [ns] per cycle (ring)
        self._comp = array("q", zeros)      # compute [ns] per cycle, on the loop's clock
        self._wall = array("q", zeros)      # compute [ns] per cycle, wall clock
        self._wall_ns = wall_ns
        self._stop = False
        self.max_lateness_ns = 0
        self.max_compute_ns = 0
        self.max_stall_ns = 0
        self.wall_total_ns = 0
        self.wall_start_ns = self.wall_end_ns = 0

    @classmethod
    def from_config(cls, cfg: LoopConfig, lockstep: bool = False, fast: bool = True,
                    **kw) -> "Loop":
        clock = (LockstepClock(cfg.dt, fast, cfg.stall_resync_ms) if lockstep
                 else RealClock(cfg.dt, cfg.spin_us))
        return cls(clock, cfg.stall_resync_ms, **kw)

    def stop(self) -> None:
        self._stop = True

    def run(self, cycle: Callable[[CycleInfo], bool], max_cycles: int | None = None) -> dict:
        clock, info = self.clock, self.info
        dt, resync_ns, cap = self.dt_ns, self.resync_ns, self._cap
        late_buf, comp_buf, wall_buf = self._late, self._comp, self._wall
        now, wall_ns, wait_until = clock.now_ns, self._wall_ns, clock.wait_until
        limit = -1 if max_cycles is None else int(max_cycles)
        paced = getattr(clock, "paced", False)    # the wall's lateness and compute (above)
        self._stop = False
        self.wall_start_ns = wall_ns()
        deadline = clock.start()
        t0 = deadline
        n = info.cycle = 0
        max_late = max_comp = max_stall = wall_total = 0
        overruns = missed = stalls = 0
        try:
            while n != limit and not self._stop:
                wake = wait_until(deadline)
                late = wake - deadline
                if late > resync_ns:
                    skipped = late // dt + 1      # every deadline <= wake
                    missed += skipped
                    stalls += 1
                    if late > max_stall:
                        max_stall = late
                    info.skipped = skipped
                    info.stall_us = late / 1e3
                    deadline = clock.resync(wake)
                elif info.skipped:
                    info.skipped = 0
                    info.stall_us = 0.0
                if late > max_late:
                    max_late = late
                if paced:
                    late = clock.late_ns
                    if late > max_late:
                        max_late = late
                info.cycle = n
                info.t_ns = deadline
                info.t = (deadline - t0) / 1e9
                info.lateness_us = late / 1e3
                info.missed = missed
                info.stalls = stalls
                w0 = wall_ns()
                go = cycle(info)
                end = now()
                w1 = wall_ns()
                comp = w1 - w0 if paced else end - wake
                i = n % cap
                late_buf[i] = late
                comp_buf[i] = comp
                wall_buf[i] = w1 - w0
                wall_total += w1 - w0
                if comp > max_comp:
                    max_comp = comp
                deadline += dt
                over = end > deadline        # on the loop's clock (paced lockstep: never)
                if over:
                    overruns += 1
                info.overrun = over
                info.overruns = overruns
                info.compute_us = comp / 1e3
                n += 1
                if go is False:
                    break
        finally:
            info.cycle = n                   # cycles run
            self.wall_end_ns = wall_ns()
            self.max_lateness_ns, self.max_compute_ns = max_late, max_comp
            self.max_stall_ns, self.wall_total_ns = max_stall, wall_total
        return self.stats()

    def stats(self) -> dict:
        """Timing figures of the run (numpy, outside the loop). Percentiles cover the
        last ``stats_capacity`` cycles; maxima and counts cover the whole run."""
        import numpy as np
        info = self.info
        n = min(info.cycle, self._cap)
        late = np.frombuffer(self._late, dtype=np.int64)[:n] / 1e3
        comp = np.frombuffer(self._comp, dtype=np.int64)[:n] / 1e3
        wall = np.frombuffer(self._wall, dtype=np.int64)[:n] / 1e3

        def pct(a, q):
            return float(np.percentile(a, q)) if len(a) else 0.0
        return {
            "cycles": info.cycle,
            "overruns": info.overruns,
            "missed": info.missed,
            "stalls": info.stalls,
            "stall_max_us": self.max_stall_ns / 1e3,
            "lateness_us_p50": pct(late, 50),
            "lateness_us_p99": pct(late, 99),
            "lateness_us_max": self.max_lateness_ns / 1e3,
            "compute_us_p50": pct(comp, 50),
            "compute_us_p99": pct(comp, 99),
            "compute_us_max": self.max_compute_ns / 1e3,
            "wall_compute_us_p50": pct(wall, 50),
            "wall_compute_us_p99": pct(wall, 99),
            "wall_compute_us_mean": self.wall_total_ns / 1e3 / info.cycle if info.cycle else 0.0,
            "wall_s": (self.wall_end_ns - self.wall_start_ns) / 1e9,
            "paced": bool(getattr(self.clock, "paced", False)),
            "behind_s": getattr(self.clock, "behind_ns", 0) / 1e9,
        }


def run(cycle: Callable[[CycleInfo], bool], clock, stall_resync_ms: float = 5.0,
        max_cycles: int | None = None) -> dict:
    """Shorthand: ``Loop(clock, stall_resync_ms).run(cycle, max_cycles)``."""
    return Loop(clock, stall_resync_ms).run(cycle, max_cycles)
