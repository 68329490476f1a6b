"""Replay the controllers on a log: the logged inputs in, the logged commands compared.

What the rig's controllers saw is rebuilt exactly, not from the 14-digit decoded
channels: the measurements from the raw frames of /can/rx (exact hex) through the rig's
own device layer (rig.devices.Endpoint.rig ingest, fed per cycle in the logged order:
this also checks the decoding), the estimates by the controllers' own Estimator every
cycle, and the setpoints by running the run's sequence (sequence.yaml attached) on
those measurements and estimates, which gives the float64 values /rig/setpoints rounds
(each one is checked against the logged value; on the first that differs the logged
setpoints are used from there and a note says so). Per cycle, as rig/runner.py does:
ingest, estimate; at the first RUNNING cycle ``ctl.reset(meas)``; sequence; controllers;
then the supervisor's command path (rig.safety.Supervisor.commands: non-finite values
held, Limits.clamp to the soft limits) and the comparison.

Only cycles whose logged state is RUNNING are compared: in the other states the
supervisor sends zeros or its stop profile, whose ratio controller runs on a hold
setpoint the log does not carry. For the same reason only the first RUNNING episode is
compared (a later one, after an operator reset, follows a stop the replay cannot
rebuild). A damaged part of the log ends the comparison there: the controllers' state
after missing cycles is unknown.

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

from controllers.rig_controllers import COMMAND_KEYS, RigControllers
from rig.devices import Endpoint
from rig.errors import describe
from rig.replay.feed import TOPICS, Feed
from rig.replay.logfile import Frame, ReplayLog, fmt_t as _t
from rig.replay.progress import NoProgress
from rig.replay.stats import Diff
from rig.safety.supervisor import Decision, State, Supervisor
from rig.sequence import SequenceRunner

__all__ = ["replay_controllers", "TOPICS", "LOG_DIGITS"]

LOG_DIGITS = 14          # rig.log.schema default: what "identical" is judged at
_FMT = f"%.{LOG_DIGITS}g"


class _Stop(Exception):
    """The comparison ends before the log does."""


def replay_controllers(log: ReplayLog | str, gains=None, gains_label: str | None = None,
                       progress=None, use_sequence: bool = True, params=None,
                       params_label: str | None = None, parallel: bool | None = None) -> dict:
    """Replay and compare; returns the report (README "Replay and export" documents it).

    ``gains``: controllers.gains.Gains to try (default: the log's own); ``params``: the
    plant parameters the controllers' kinematics and estimates use (default: the
    log's); the labels name them in the report. ``use_sequence=False`` takes the logged
    (rounded) setpoints instead of re-running the sequence. ``parallel``: read the log
    and run the device layer in a second process (rig.replay.feed.Feed; None: for
    logs of a few MB and more); the report is the same either way."""
    if not isinstance(log, ReplayLog):
        log = ReplayLog(log)
    log.require(("/can/rx", "/rig/setpoints", "/rig/commands"), "replay the controllers")
    progress = progress or NoProgress()
    rc, dt = log.rig, log.dt
    own = gains is None
    g = log.gains if own else gains
    params = log.params if params is None else params
    ctl = RigControllers(g, params, dt)
    sup = Supervisor(rc.limits, rc.watchdogs, rc.safe_stop, dt)
    dec = Decision(State.RUNNING, True, True, True, True, passthrough=True)
    notes: list[str] = list(log.notes)
    seq_update = None
    if use_sequence:
        seq, why = log.sequence()
        if seq is not None:
            seq_update = SequenceRunner(seq, dt).update
        else:
            notes.append(f"setpoints: the run's sequence cannot be re-run ({why}): the "
                         f"logged setpoints ({LOG_DIGITS} digits) are used")
    source = "sequence" if seq_update is not None else "log"

    diffs = {k: Diff() for k in COMMAND_KEYS}
    adds = tuple(diffs[k].add for k in COMMAND_KEYS)
    est = ctl.est
    ep = Endpoint.rig(rc.can, dt)
    ingest, meas = ep.ingest, ep.values
    est_update = est.update
    ctl_step, commands = ctl.step, sup.commands
    fmt = _FMT
    isfinite = math.isfinite

    feed = Feed(log, parallel)
    lsp: dict = {}
    signals: dict = {}
    t = t_run = t_end = None
    episode_over = False
    cycles = compared = same = 0      # same: cycles whose four commands all match
    stop_reason = None
    wall0 = time.perf_counter()
    gc.freeze()     # the objects that exist now are not walked by each full collection
    try:
        for batch in feed:
            for t, frames, new_sp, running, logged in batch:
                if new_sp is not None:
                    lsp = new_sp
                ingest([Frame(*f) for f in frames], t)
                est_update(meas)
                cycles += 1
                if not cycles & 1023:
                    progress.update(t)
                if not running:
                    if t_run is not None:
                        episode_over = True
                    continue
                if episode_over:
                    notes.append(f"a second RUNNING episode starts at t = {_t(t)} s: not "
                                 "compared (it follows a stop whose hold setpoints the log "
                                 "does not carry)")
                    raise _Stop
                if t_run is None:
                    t_run = t
                    ctl.reset(meas)
                if seq_update is not None:
                    signals.update(meas)     # one dict refilled each cycle, as the runner
                    signals.update(r_g=est.r_g, nu=est.nu, F_s_est=est.F_s, F_s=est.F_s,
                                   T_p_est=est.T_p, T_s_est=est.T_s)
                    sp = seq_update(t - t_run, signals)[0]
                    if sp != lsp:
                        for k, v in sp.items():
                            lv = lsp.get(k)
                            if v != lv and (type(v) is str or lv is None or not isfinite(v)
                                            or float(fmt % v) != lv):
                                notes.append(
                                    f"setpoints: the re-run sequence gives {k} = {v!r} at t "
                                    f"= {_t(t)} s where the log has {lv!r}: the logged "
                                    f"setpoints ({LOG_DIGITS} digits) are used from there")
                                seq_update, source, sp = None, "sequence, then log", lsp
                                break
                else:
                    sp = lsp
                try:
                    ctrl = ctl_step(meas, sp, True)                  # estimated above
                except Exception as exc:  # noqa: BLE001 - a finding of the replay
                    notes.append(f"the controllers raise {describe(exc)} at t = {_t(t)} s "
                                 "(the rig holds its last commands there and faults): the "
                                 "comparison ends there")
                    raise _Stop from None
                out = commands(dec, ctrl, meas)
                dec.events.clear()
                compared += 1
                t_end = t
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
    if feed.damaged is not None and not episode_over:
        stop_reason = (f"the log is damaged before t = {_t(t)} s ({feed.damaged}): the "
                       "controllers' inputs after it are incomplete, the comparison ends "
                       "there")
    for d in diffs.values():
        d.n += same
    wall = time.perf_counter() - wall0
    progress.close()
    log.take_problems(feed.problems)
    if stop_reason:
        notes.append(stop_reason)
    if compared == 0:
        notes.append("no cycle with the logged state RUNNING: nothing compared")
    channels = {k: d.result() for k, d in diffs.items()}
    log_s = cycles * dt
    return {
        "identical": compared > 0 and all(d.mismatches == 0 for d in diffs.values()),
        "channels": channels,
        "cycles": cycles,
        "cycles_compared": compared,
        "compared": "cycles whose logged state is RUNNING (first RUNNING episode)",
        "t_running": [t_run, t_end],
        "gains": "log" if own else (gains_label or "given"),
        "params": "log" if params is log.params else (params_label or "given"),
        "setpoints": source,
        "digits": LOG_DIGITS,
        "log_seconds": log_s,
        "wall_seconds": wall,
        "rt_factor": log_s / wall if wall > 0 else None,
        "processes": 2 if feed.parallel else 1,
        "problems": list(log.problems),
        "notes": notes,
    }
