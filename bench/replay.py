"""`rig bench --json replay`: how fast a log replays, and where the time goes.

One log of the simulated rig (configs/sequences/smoke.yaml, lockstep, ~14 s of log) is
made in a temporary directory, then ``rig replay --controllers`` runs on it ``repeats``
times (the whole path: open the log, rebuild the configuration, one pass): the median
is ``replay_rt_factor`` (logged seconds per wall second). That path uses both cores of
this machine when one is free (``replay_processes``: 2 when rig.replay.feed read the
log in a child process, its decompression on a thread of its own; 1 when the load
average said the machine was busy); ``replay_rt_factor_two_processes`` forces two;
``replay_rt_factor_one_process`` is the same pass in one process (``parallel=False``).
``replay_cpu_*_us_per_cycle``: CPU time per logged cycle of the parent (frames, device
layer, estimates, sequence, controllers, supervisor, comparison) and of the child
(reading), which a busy machine inflates less than the wall times.

The breakdown, per logged 1 ms cycle [us], times the same work in parts on the same
log, one process: the reader (``read``: decompression and CRC, ``inflate``, the chunk
indexes and JSON of the three topics used), the raw frames into objects (``frames``)
and through the device layer (``ingest``), then on cycles held in memory each step of
the loop (estimates, sequence re-run, controllers, supervisor command path), with the
cyclic GC off (those cycles held in memory would make it walk millions of objects; the
replay itself holds one chunk's worth).
"""
from __future__ import annotations

import gc
import os
import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "sequences" / "smoke.yaml"


def _read_parts(log) -> tuple[float, float, float, float, list]:
    """(reader pass [s], decompression + CRC [s], frames into objects [s], device layer
    ingest [s], the cycles as (t, frames, commands) for the step timing)."""
    from rig.can.endpoint import Endpoint
    from rig.log.reader import _inflate
    from rig.replay.feed import TOPICS, _frames
    from rig.replay.logfile import Frame

    pc = time.perf_counter
    t0 = pc()
    for _ in log.reader().batches(TOPICS):
        pass
    read = pc() - t0
    r = log.reader()
    inflate = 0.0
    for item in r._top(set(TOPICS)):
        if item[0] == "chunk":
            a = pc()
            _inflate(r._zstd, item[2])
            inflate += pc() - a
    ep = Endpoint.rig(log.rig.can, log.dt)
    cycles, raw = [], []
    frames_s = ingest_s = 0.0
    t_first = None
    for topic, t_ns, m in log.reader().messages(TOPICS):
        if topic == "/can/rx":
            raw.append(m)
        elif topic == "/rig/commands":
            if t_first is None:
                t_first = t_ns
            t = (t_ns - t_first) / 1e9
            args: list = []
            a = pc()
            _frames(args, raw)
            rx = [Frame(*f) for f in args]
            b = pc()
            ep.ingest(rx, t)
            c = pc()
            frames_s += b - a
            ingest_s += c - b
            cycles.append((t, rx, m))
            raw = []
    return read, inflate, frames_s, ingest_s, cycles


def _steps(log, cycles) -> dict:
    """Seconds spent in each step of the loop over ``cycles`` (as replay_controllers)."""
    from controllers.rig_controllers import RigControllers
    from rig.can.endpoint import Endpoint
    from rig.safety.supervisor import Decision, State, Supervisor
    from rig.sequence import SequenceRunner

    rc, dt = log.rig, log.dt
    ep = Endpoint.rig(rc.can, dt)
    ctl = RigControllers(log.gains, log.params, dt)
    sup = Supervisor(rc.limits, rc.watchdogs, rc.safe_stop, dt)
    dec = Decision(State.RUNNING, True, True, True, True, passthrough=True)
    seq = SequenceRunner(log.sequence()[0], dt)
    est, meas = ctl.est, ep.values
    T = dict.fromkeys(("estimates", "sequence", "controllers", "commands"), 0.0)
    pc = time.perf_counter
    t_run = None
    signals: dict = {}
    for t, rx, m in cycles:
        ep.ingest(rx, t)
        a = pc()
        est.update(meas)
        T["estimates"] += pc() - a
        if m.get("state") != "RUNNING":
            continue
        if t_run is None:
            t_run = t
            ctl.reset(meas)
        a = pc()
        signals.update(meas)
        signals.update(r_g=est.r_g, nu=est.nu, F_s_est=est.F_s, F_s=est.F_s,
                       T_p_est=est.T_p, T_s_est=est.T_s)
        sp = seq.update(t - t_run, signals)[0]
        b = pc()
        ctrl = ctl.step(meas, sp, estimated=True)
        c = pc()
        sup.commands(dec, ctrl, meas)
        dec.events.clear()
        d = pc()
        T["sequence"] += b - a
        T["controllers"] += c - b
        T["commands"] += d - c
    return T


def _timed(path, parallel):
    """(wall [s], parent CPU [s], child CPU [s], report) of one whole replay."""
    from rig.replay import ReplayLog, replay_controllers
    t0, c0, k0 = time.perf_counter(), time.process_time(), os.times()
    rep = replay_controllers(ReplayLog(path), parallel=parallel)
    k1 = os.times()
    child = (k1.children_user + k1.children_system) - (k0.children_user + k0.children_system)
    return time.perf_counter() - t0, time.process_time() - c0, child, rep


def run(repeats: int = 3) -> dict:
    from rig.replay import ReplayLog
    from rig.session import Session

    with tempfile.TemporaryDirectory(prefix="rig-bench-replay-") as tmp:
        path = str(Path(tmp) / "smoke.mcap")
        made = Session(str(SMOKE), fast=True, log=path).run()
        auto = [_timed(path, None) for _ in range(repeats)]
        two = [_timed(path, True) for _ in range(repeats)]
        one = [_timed(path, False) for _ in range(repeats)]
        log = ReplayLog(path)
        gc.disable()       # the parts hold every cycle: the GC would walk them all
        try:
            parts = [_read_parts(log)[:-1] for _ in range(repeats)]
            cycles = _read_parts(log)[-1]
            steps = [_steps(log, cycles) for _ in range(repeats)]
        finally:
            gc.enable()
    rep = auto[-1][3]
    n = rep["cycles"]

    def us(seconds: float) -> float:
        return round(seconds / n * 1e6, 1)

    def med(rows, i):
        return statistics.median(r[i] for r in rows)

    out = {
        "replay_rt_factor": round(rep["log_seconds"] / med(auto, 0), 2),
        "replay_processes": rep["processes"],
        "replay_rt_factor_two_processes": round(rep["log_seconds"] / med(two, 0), 2),
        "replay_rt_factor_one_process": round(rep["log_seconds"] / med(one, 0), 2),
        "replay_identical": rep["identical"] and one[-1][3]["identical"] \
            and two[-1][3]["identical"],
        "replay_log_s": round(rep["log_seconds"], 3),
        "replay_made_log_wall_s": round(made.wall_time, 2),
        "replay_us_per_cycle": us(med(auto, 0)),
        "replay_one_process_us_per_cycle": us(med(one, 0)),
        "replay_cpu_parent_us_per_cycle": us(med(two, 1)),
        "replay_cpu_child_us_per_cycle": us(med(two, 2)),
        "replay_cpu_one_process_us_per_cycle": us(med(one, 1)),
        "replay_read_us_per_cycle": us(med(parts, 0)),
        "replay_inflate_us_per_cycle": us(med(parts, 1)),
        "replay_frames_us_per_cycle": us(med(parts, 2)),
        "replay_ingest_us_per_cycle": us(med(parts, 3)),
        "replay_load_average": round(os.getloadavg()[0], 2),
    }
    for key in steps[0]:
        out[f"replay_{key}_us_per_cycle"] = us(statistics.median(s[key] for s in steps))
    return out
