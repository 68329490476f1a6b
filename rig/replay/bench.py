"""`rig bench --json replay`: how fast a log replays, and where the time goes.

One log of the simulated rig (configs/sequences/smoke.yaml, lockstep, ~14 s of log) is
made in a temporary directory, then ``rig replay --controllers`` runs on it ``repeats``
times (the whole path: open the log, rebuild the configuration, one pass): the median
is ``replay_rt_factor`` (logged seconds per wall second). The breakdown, per logged
1 ms cycle [us], times the same work in parts on the same log: the reader alone
(decompression, the walk over every record, JSON of the three topics used), the raw
frames into objects and through the device layer, then on cycles held in memory each
step of the loop (estimates, sequence re-run, controllers, supervisor command path).
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SMOKE = Path(__file__).resolve().parents[2] / "configs" / "sequences" / "smoke.yaml"


def _read_parts(log) -> tuple[float, float, list]:
    """(reader pass [s], frames + ingest [s], the cycles as (t_ns, frames, setpoints,
    commands) for the step timing)."""
    from rig.devices import Endpoint
    from rig.replay.controllers import TOPICS
    from rig.replay.logfile import Frame

    t0 = time.perf_counter()
    for _ in log.reader().messages(TOPICS):
        pass
    read = time.perf_counter() - t0
    ep = Endpoint.rig(log.rig.can, log.dt)
    cycles, rx, sp = [], [], {}
    fromhex = bytes.fromhex
    frames_s = 0.0
    pc = time.perf_counter
    for topic, t_ns, m in log.reader().messages(TOPICS):
        if topic == "/can/rx":
            a = pc()
            rx.append(Frame(m["timestamp"], m["arbitration_id"], m["is_extended_id"],
                            m["is_fd"], m["dlc"], fromhex(m["data"])))
            frames_s += pc() - a
        elif topic == "/rig/setpoints":
            sp = m
        else:
            a = pc()
            ep.ingest(rx, t_ns * 1e-9)
            frames_s += pc() - a
            cycles.append((t_ns, rx, sp, m))
            rx = []
    return read, frames_s, cycles


def _steps(log, cycles) -> dict:
    """Seconds spent in each step of the loop over ``cycles`` (as replay_controllers)."""
    from controllers.rig_controllers import RigControllers
    from rig.devices import Endpoint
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
    for t_ns, rx, _, m in cycles:
        t = t_ns * 1e-9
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
        signals = dict(meas)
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


def run(repeats: int = 3) -> dict:
    from rig.replay import ReplayLog, replay_controllers
    from rig.session import Session

    with tempfile.TemporaryDirectory(prefix="rig-bench-replay-") as tmp:
        path = str(Path(tmp) / "smoke.mcap")
        made = Session(str(SMOKE), fast=True, log=path).run()
        walls, rep = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            rep = replay_controllers(ReplayLog(path))
            walls.append(time.perf_counter() - t0)
        log = ReplayLog(path)
        parts = [_read_parts(log) for _ in range(repeats)]
        cycles = parts[-1][2]
        steps = [_steps(log, cycles) for _ in range(repeats)]
    wall = statistics.median(walls)
    n = rep["cycles"]

    def us(seconds: float) -> float:
        return round(seconds / n * 1e6, 1)

    out = {
        "replay_rt_factor": round(rep["log_seconds"] / wall, 2),
        "replay_identical": rep["identical"],
        "replay_log_s": round(rep["log_seconds"], 3),
        "replay_made_log_wall_s": round(made.wall_time, 2),
        "replay_us_per_cycle": us(wall),
        "replay_read_us_per_cycle": us(statistics.median(p[0] for p in parts)),
        "replay_frames_us_per_cycle": us(statistics.median(p[1] for p in parts)),
    }
    for key in steps[0]:
        out[f"replay_{key}_us_per_cycle"] = us(statistics.median(s[key] for s in steps))
    return out
