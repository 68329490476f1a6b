"""Replay the rig on a log: the logged frames in, the rig's own cycle, the logged
commands compared, cycle by cycle.

The replay runs the rig's cycle itself (rig.cycle.RigCycle and its RigUpdate: the
estimates, the supervisor with its watchdogs and safe stop, the sequence, the
controllers, the limits) on a hardware interface that plays the log
(rig.hardware.LogPlayer: each cycle's raw /can/rx frames, exact hex, through the rig's
own DBC device layer), so the replay cannot drift from the rig. The loop's timing of
each cycle (overruns, stalls) comes from /rig/timing, the start request from the way
the run was made (at once in lockstep, after REALTIME_WARMUP_S in real time), the
setpoints from the run's sequence (sequence.yaml attached) re-run on the replayed
measurements, or, where it cannot be re-run, from the logged /rig/setpoints.

Every cycle is compared, in every state: the four torque commands, and the state the
supervisor is in. Where the replayed state leaves the logged one, the run had an input
the log does not hold (an operator's Ctrl-C, a bus event of the interface) or the
candidate gains changed what the rig did: a note says where, and the comparison ends
there. A damaged part of the log ends the comparison too: the rig's state after
missing cycles is unknown.

The log is read ahead by rig.replay.feed (a child process on a log of a few MB and
more: the second core decompresses and decodes while this one computes; the report
is the same, bit for bit, with ``parallel=False``).

A command counts as identical when the replayed float64, written as the log writes
numbers (14 significant digits by default; with 17 every float round-trips), reads back
as the logged number: the differences reported are 0 then, else replayed - logged.
"""
from __future__ import annotations

import gc
import math
import time
from types import SimpleNamespace

from controllers.rig_controllers import COMMAND_KEYS
from rig.cycle import REALTIME_WARMUP_S, RigCycle
from rig.errors import describe
from rig.hardware.player import LogPlayer
from rig.loop import CycleInfo
from rig.replay.feed import TOPICS, Feed
from rig.replay.logfile import Frame, ReplayLog, fmt_t as _t
from rig.replay.progress import NoProgress
from rig.replay.stats import Diff
from rig.runfiles import RunFiles
from rig.safety.supervisor import State

__all__ = ["replay_controllers", "TOPICS", "LOG_DIGITS"]

LOG_DIGITS = 14          # rig.log.schema default: what "identical" is judged at
_FMT = f"%.{LOG_DIGITS}g"
_STATE_NAME = {st: st.name for st in State}


class LoggedSetpoints:
    """The sequence's place in the update when the run's sequence cannot be re-run: the
    logged /rig/setpoints of each cycle (``current``, set by the replay), never done."""

    def __init__(self):
        self.current: dict = {}
        self.status = SimpleNamespace(done=False, completed=False, abort_reason=None,
                                      index=0, count=0, name="", elapsed=0.0,
                                      step_elapsed=0.0, total=0.0, progress=0.0)

    def update(self, t: float, signals: dict):
        return self.current, (), self.status


def replay_controllers(log: ReplayLog | str, gains=None, gains_label: str | None = None,
                       progress=None, use_sequence: bool = True, params=None,
                       params_label: str | None = None, parallel: bool | None = None) -> dict:
    """Replay and compare; returns the report (docs/replay.md documents it).

    ``gains``: controllers.gains.Gains to try (default: the log's own); ``params``: the
    plant parameters the controllers' kinematics and estimates use (default: the
    log's); the labels name them in the report. ``use_sequence=False`` takes the logged
    setpoints instead of re-running the sequence. ``parallel``: read the log in a second
    process (rig.replay.feed.Feed; None: for logs of a few MB and more); the report is
    the same either way."""
    from rig.session import build_update
    if not isinstance(log, ReplayLog):
        log = ReplayLog(log)
    log.require(("/can/rx", "/rig/setpoints", "/rig/commands"), "replay the controllers")
    progress = progress or NoProgress()
    rc, dt = log.rig, log.dt
    own = gains is None
    g = log.gains if own else gains
    params = log.params if params is None else params
    notes: list[str] = list(log.notes)
    seq = None
    if use_sequence:
        seq, why = log.sequence()
        if seq is None:
            notes.append(f"setpoints: the run's sequence cannot be re-run ({why}): the "
                         f"logged setpoints ({LOG_DIGITS} digits) are used")
    logged_sp = LoggedSetpoints() if seq is None else None
    files = RunFiles(rc, params, g, seq)
    upd = build_update(files, dt, gains=g, params=params, sequence=logged_sp)
    player = LogPlayer(rc.can, dt)
    lockstep = log.metadata.get("run", {}).get("lockstep", "True") == "True"
    rig = RigCycle(hardware=player, update=upd, start_after_s=0.0 if lockstep
                   else REALTIME_WARMUP_S,
                   time_limit_s=2.0 * seq.longest + 60.0 if seq is not None else None)
    info = CycleInfo(round(dt * 1e9))

    diffs = {k: Diff() for k in COMMAND_KEYS}
    adds = tuple(diffs[k].add for k in COMMAND_KEYS)
    fmt = _FMT
    isfinite = math.isfinite
    load, cycle = player.load, rig.cycle

    feed = Feed(log, parallel)
    t = t_end = None
    cycles = compared = same = 0      # same: cycles whose four commands all match
    overruns = 0
    stop_reason = None
    finished = ctl_noted = False
    wall0 = time.perf_counter()
    gc.freeze()     # the objects that exist now are not walked by each full collection
    try:
        for batch in feed:
            for t, frames, new_sp, state, logged, timing, _ in batch:
                if finished:
                    notes.append(f"the replayed run is over at t = {_t(t_end)} s; the log "
                                 f"goes on to t = {_t(t)} s (not compared)")
                    raise _Stop
                if new_sp is not None and logged_sp is not None:
                    logged_sp.current = new_sp
                load([Frame(*f) for f in frames])
                if timing is not None:
                    overruns, stall_us = timing
                else:
                    stall_us = 0.0
                info.cycle, info.t, info.overruns, info.stall_us = cycles, t, overruns, stall_us
                cycles += 1
                if not cycles & 1023:
                    progress.update(t)
                try:
                    finished = not cycle(info)
                except Exception as exc:  # noqa: BLE001 - a finding of the replay
                    notes.append(f"the rig's cycle raises {describe(exc)} at t = {_t(t)} s: "
                                 "the comparison ends there")
                    raise _Stop from None
                if upd.ctl_error is not None and not ctl_noted:
                    ctl_noted = True
                    notes.append(f"the controllers raise {upd.ctl_exception} at t = {_t(t)} s "
                                 "(the rig held its last commands there and faulted)")
                if rig.internal_error is not None and compared == cycles - 1:
                    notes.append(f"{rig.internal_error} at t = {_t(t)} s (the rig stops "
                                 "there without its supervisor)")
                mine = _STATE_NAME[rig.decision.state] if rig.internal_error is None \
                    else "FAULT"
                if mine != state:
                    notes.append(f"at t = {_t(t)} s the replayed rig is {mine} where the log "
                                 f"has {state}: the run had an input the log does not hold "
                                 "(an operator's request, an event of the bus interface) or "
                                 "the replay's gains or parameters changed what the rig did; "
                                 "the comparison ends there")
                    raise _Stop
                compared += 1
                t_end = t
                out = rig.commands
                x0, x1, x2, x3 = out["T_mp"], out["T_ms"], out["T_d"], out["T_l"]
                if x0 == logged[0] and x1 == logged[1] and x2 == logged[2] \
                        and x3 == logged[3]:
                    same += 1                # all four identical: counted at the end
                    continue
                for add, x, y in zip(adds, (x0, x1, x2, x3), logged):
                    if x == y:
                        add(0.0, t)
                    elif y is None:
                        add(0.0 if not isfinite(x) else math.inf, t)
                    elif isfinite(x) and float(fmt % x) == y:
                        add(0.0, t)
                    else:
                        add(x - y if isfinite(x) else math.nan, t)
    except _Stop:
        pass
    finally:
        gc.unfreeze()
        feed.close()
    if feed.damaged is not None:
        stop_reason = (f"the log is damaged before t = {_t(t)} s ({feed.damaged}): the "
                       "rig's inputs after it are incomplete, the comparison ends there")
    for d in diffs.values():
        d.n += same
    wall = time.perf_counter() - wall0
    progress.close()
    log.take_problems(feed.problems)
    if stop_reason:
        notes.append(stop_reason)
    if compared == 0:
        notes.append("no cycle compared")
    channels = {k: d.result() for k, d in diffs.items()}
    log_s = cycles * dt
    return {
        "identical": compared > 0 and all(d.mismatches == 0 for d in diffs.values()),
        "channels": channels,
        "cycles": cycles,
        "cycles_compared": compared,
        "compared": "every cycle while the replayed state follows the logged one",
        "t_running": [upd.t_run, t_end],
        "gains": "log" if own else (gains_label or "given"),
        "params": "log" if params is log.params else (params_label or "given"),
        "setpoints": "sequence" if seq is not None else "log",
        "digits": LOG_DIGITS,
        "log_seconds": log_s,
        "wall_seconds": wall,
        "rt_factor": log_s / wall if wall > 0 else None,
        "processes": 2 if feed.parallel else 1,
        "problems": list(log.problems),
        "notes": notes,
    }


class _Stop(Exception):
    """The comparison ends before the log does."""
