"""`rig bench --json replay`: how fast a log replays, and where the time goes.

One log of the simulated rig (configs/sequences/smoke.yaml, lockstep, ~14 s of log) is
made in a temporary directory, then ``rig replay --controllers`` runs on it ``repeats``
times (the whole command path: open the log, rebuild the configuration, one pass).
Figures are medians; the breakdown times the same pass in layers on the same log:
the reader alone (decompression, the record walk over every message of every topic,
JSON of the three topics used), + the raw frames through the device layer, + the rest
(estimates, sequence, controllers, supervisor command path, comparison).
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SMOKE = Path(__file__).resolve().parents[2] / "configs" / "sequences" / "smoke.yaml"


def _layers(path: str) -> dict:
    """Wall seconds of the reader pass alone and with the frames decoded (per log)."""
    from rig.devices import Endpoint
    from rig.replay.controllers import TOPICS
    from rig.replay.logfile import Frame, ReplayLog

    log = ReplayLog(path)
    ep = Endpoint.rig(log.rig.can, log.dt)
    out = {}
    for name, decode in (("read", False), ("decode", True)):
        reader = log.reader()
        rx: list = []
        fromhex = bytes.fromhex
        t0 = time.perf_counter()
        for topic, t_ns, m in reader.messages(TOPICS):
            if not decode:
                continue
            if topic == "/can/rx":
                rx.append(Frame(m["timestamp"], m["arbitration_id"], m["is_extended_id"],
                                m["is_fd"], m["dlc"], fromhex(m["data"])))
            elif topic == "/rig/commands":
                ep.ingest(rx, t_ns * 1e-9)
                rx.clear()
        out[name] = time.perf_counter() - t0
    return out


def run(repeats: int = 3) -> dict:
    from rig.replay import ReplayLog, replay_controllers
    from rig.session import Session

    with tempfile.TemporaryDirectory(prefix="rig-bench-replay-") as tmp:
        path = str(Path(tmp) / "smoke.mcap")
        res = Session(str(SMOKE), fast=True, log=path).run()
        walls, rep = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            rep = replay_controllers(ReplayLog(path))
            walls.append(time.perf_counter() - t0)
        layers = [_layers(path) for _ in range(repeats)]
    wall = statistics.median(walls)
    log_s = rep["log_seconds"]
    read = statistics.median(x["read"] for x in layers)
    decode = statistics.median(x["decode"] for x in layers)
    cycles = rep["cycles"]
    return {
        "replay_rt_factor": round(log_s / wall, 2),
        "replay_identical": rep["identical"],
        "replay_log_s": round(log_s, 3),
        "replay_made_log_wall_s": round(res.wall_time, 2),
        "replay_us_per_cycle": round(wall / cycles * 1e6, 1),
        "replay_read_us_per_cycle": round(read / cycles * 1e6, 1),
        "replay_frames_us_per_cycle": round((decode - read) / cycles * 1e6, 1),
        "replay_rest_us_per_cycle": round((wall - decode) / cycles * 1e6, 1),
    }
