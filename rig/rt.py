"""Real-time setup of the loop thread, and the absolute sleep the loop waits with.

Each setting is applied when the OS permits it; when it does not, the rig still runs
and the operator gets one line saying what was not applied and why (see
../shared/reference/platform.md for what each setting buys on a VM: the multi-ms
maxima are the host preempting the VM and no setting removes them).

    cfg = LoopConfig.from_section(Section.load("configs/rig.yaml").section("loop"))
    state = apply_realtime(cfg)          # SCHED_FIFO, affinity, mlockall, slack, gc
    for line in state.messages: print(line)
    ...                                  # run the loop
    state.restore()                      # back to SCHED_OTHER, gc on, memory unlocked

``sleep_until_ns(t)`` sleeps until CLOCK_MONOTONIC reaches ``t`` [ns] with
clock_nanosleep(TIMER_ABSTIME) through ctypes (Python 3.11 has no
time.clock_nanosleep); absolute deadlines cannot drift. Without it, a relative
time.sleep is the fallback.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time
from dataclasses import dataclass, field

__all__ = ["LoopConfig", "RealtimeState", "apply_realtime", "sleep_until_ns",
           "ABSOLUTE_SLEEP"]

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
MCL_CURRENT = 1
MCL_FUTURE = 2
EINTR = 4


@dataclass(frozen=True)
class LoopConfig:
    """The ``loop:`` section of rig.yaml (read by rig/loop.py and this module)."""
    dt: float = 1e-3                 # s, fixed step
    spin_us: float = 200.0           # us, sleep until deadline - spin_us, then spin
    sched_fifo_priority: int = 80    # 0: do not ask for SCHED_FIFO
    cpu: int = 1                     # CPU to pin the loop thread to; -1: no pinning
    mlockall: bool = True
    freeze_gc: bool = True           # gc.freeze() + gc.disable() for the run
    stall_resync_ms: float = 5.0     # ms late: skip missed deadlines, do not catch up

    @property
    def dt_ns(self) -> int:
        return round(self.dt * 1e9)

    @classmethod
    def from_section(cls, sec) -> "LoopConfig":
        """Read a plant.config.Section of the ``loop:`` mapping; unknown keys refused."""
        d = cls()
        cfg = cls(
            dt=sec.number("dt", unit="s", min=1e-5, max=0.1, default=d.dt),
            spin_us=sec.number("spin_us", unit="us", min=0, max=10_000, default=d.spin_us),
            sched_fifo_priority=sec.integer("sched_fifo_priority", min=0, max=99,
                                            default=d.sched_fifo_priority),
            cpu=sec.integer("cpu", min=-1, max=4095, default=d.cpu),
            mlockall=sec.boolean("mlockall", default=d.mlockall),
            freeze_gc=sec.boolean("freeze_gc", default=d.freeze_gc),
            stall_resync_ms=sec.number("stall_resync_ms", unit="ms", min=0.0, max=10_000,
                                       default=d.stall_resync_ms),
        )
        if cfg.spin_us * 1e-6 >= cfg.dt:
            raise sec.error("spin_us", f"must be shorter than dt ({cfg.dt * 1e6:g} us), "
                            f"got {cfg.spin_us:g}")
        if cfg.stall_resync_ms * 1e-3 < cfg.dt:
            raise sec.error("stall_resync_ms", f"must be at least dt ({cfg.dt * 1e3:g} ms), "
                            f"got {cfg.stall_resync_ms:g}")
        sec.done()
        return cfg


# -- libc through ctypes ----------------------------------------------------------------

class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


_LIBC = _libc()
_clock_nanosleep = getattr(_LIBC, "clock_nanosleep", None) if _LIBC is not None else None
if _clock_nanosleep is not None:
    _clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                                 ctypes.POINTER(_Timespec)]
    _clock_nanosleep.restype = ctypes.c_int

#: True when sleep_until_ns uses clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME).
ABSOLUTE_SLEEP = _clock_nanosleep is not None
_ts = _Timespec()
_ts_ref = ctypes.byref(_ts)


def sleep_until_ns(deadline_ns: int) -> None:
    """Sleep until CLOCK_MONOTONIC (time.monotonic_ns) reaches ``deadline_ns`` [ns].

    Absolute: a late wake-up does not move later deadlines. Returns at once when the
    deadline has passed. ctypes releases the GIL during the call.
    """
    if _clock_nanosleep is not None:
        _ts.tv_sec, _ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _ts_ref, None) == EINTR:
            pass
        return
    rest = deadline_ns - time.monotonic_ns()
    if rest > 0:
        time.sleep(rest * 1e-9)


# -- real-time settings -----------------------------------------------------------------

@dataclass
class RealtimeState:
    """What apply_realtime changed (to undo it) and one line per setting not applied."""
    messages: list[str] = field(default_factory=list)
    applied: list[str] = field(default_factory=list)
    _sched: tuple | None = None
    _affinity: set | None = None
    _mlocked: bool = False
    _slack: int | None = None
    _gc: bool | None = None

    def restore(self) -> None:
        """Undo the settings (after the run: closing files and plotting need no RT)."""
        if self._gc is not None:
            gc.unfreeze()
            if self._gc:
                gc.enable()
            self._gc = None
        if self._sched is not None:
            try:
                os.sched_setscheduler(0, self._sched[0], os.sched_param(self._sched[1]))
            except OSError:
                pass
            self._sched = None
        if self._affinity is not None:
            try:
                os.sched_setaffinity(0, self._affinity)
            except OSError:
                pass
            self._affinity = None
        if self._mlocked and _LIBC is not None:
            _LIBC.munlockall()
            self._mlocked = False
        if self._slack is not None:
            _prctl(PR_SET_TIMERSLACK, self._slack)
            self._slack = None


def _prctl(option: int, value: int) -> int:
    if _LIBC is None:
        return -1
    return _LIBC.prctl(ctypes.c_int(option), ctypes.c_ulong(value), ctypes.c_ulong(0),
                       ctypes.c_ulong(0), ctypes.c_ulong(0))


def _why(exc: BaseException) -> str:
    if isinstance(exc, PermissionError):
        return "not permitted (needs root or CAP_SYS_NICE / a memlock limit)"
    return getattr(exc, "strerror", None) or str(exc)


def apply_realtime(cfg: LoopConfig) -> RealtimeState:
    """Apply the configured real-time settings to the calling thread / process.

    Call it from the loop's thread just before the loop, after the logger process has
    started (a child started later would inherit SCHED_FIFO and the pinning). Never
    raises for a refused setting: each refusal is one line in ``state.messages``.
    """
    st = RealtimeState()
    if not ABSOLUTE_SLEEP:
        st.messages.append("rt: clock_nanosleep not available: relative sleep, "
                           "deadlines stay absolute but wake-ups are later")
    if cfg.sched_fifo_priority > 0:
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            # children (a log writer started later, helpers) start as SCHED_OTHER
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(cfg.sched_fifo_priority))
            st._sched = old
            st.applied.append(f"SCHED_FIFO {cfg.sched_fifo_priority}")
        except (OSError, AttributeError) as exc:
            st.messages.append(f"rt: SCHED_FIFO priority {cfg.sched_fifo_priority} not "
                               f"applied: {_why(exc)}")
    if cfg.cpu >= 0:
        try:
            old_aff = os.sched_getaffinity(0)
            if cfg.cpu not in old_aff:
                raise OSError(0, f"CPU {cfg.cpu} is not available here "
                                 f"(allowed: {sorted(old_aff)})")
            os.sched_setaffinity(0, {cfg.cpu})
            st._affinity = old_aff
            st.applied.append(f"CPU {cfg.cpu}")
        except (OSError, AttributeError) as exc:
            st.messages.append(f"rt: pinning to CPU {cfg.cpu} not applied: {_why(exc)}")
    if cfg.mlockall:
        if _LIBC is None:
            st.messages.append("rt: mlockall not applied: libc not found")
        elif _LIBC.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            st.messages.append(f"rt: mlockall not applied: {os.strerror(err)}")
        else:
            st._mlocked = True
            st.applied.append("mlockall")
    old_slack = _prctl(PR_GET_TIMERSLACK, 0)
    if old_slack >= 0 and _prctl(PR_SET_TIMERSLACK, 1) == 0:
        st._slack = old_slack
        st.applied.append("timer slack 1 ns")
    else:
        st.messages.append("rt: timer slack 1 ns not applied: prctl(PR_SET_TIMERSLACK) failed")
    if cfg.freeze_gc:
        st._gc = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        st.applied.append("gc frozen and disabled")
    return st
