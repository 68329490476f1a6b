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

The split, per logged 1 ms cycle [us], one process: the reading (``read``: the reader's
pass over the four topics, decompression and CRC included; ``inflate`` alone), then the
parts of the replay's cycle (the rig's own: rig/cycle.py) timed where they run
(bench.split): ``device_layer`` (LogPlayer.read: the frames through the DBC endpoint,
ages, health), ``estimates``, ``supervisor`` (its update: watchdogs, limits, state
machine, the stop), ``sequence``, ``controllers``, ``commands`` (the supervisor's command
path: limits, enables), ``update`` (all of RigUpdate.update) and ``cycle`` (RigCycle.cycle
with its reading and comparison-free write).
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "sequences" / "smoke.yaml"


def _read_parts(log) -> tuple[float, float]:
    """(reader pass [s], decompression + CRC [s])."""
    from rig.log.reader import _inflate
    from rig.replay.feed import TOPICS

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
    return read, inflate


def _split(path) -> dict:
    """The replay's cycle in parts [us per cycle] (see the module docstring)."""
    from bench.split import per_cycle_us, timed
    from controllers.estimate import Estimator
    from controllers.rig_controllers import RigControllers
    from rig.cycle import RigCycle, RigUpdate
    from rig.hardware.player import LogPlayer
    from rig.replay import ReplayLog, replay_controllers
    from rig.safety.supervisor import Supervisor
    from rig.sequence import SequenceRunner

    parts = {"device_layer": (LogPlayer, "read"), "estimates": (Estimator, "update"),
             "supervisor": (Supervisor, "update"), "sequence": (SequenceRunner, "update"),
             "controllers": (RigControllers, "step"), "commands": (Supervisor, "commands"),
             "update": (RigUpdate, "update"), "cycle": (RigCycle, "cycle")}
    with timed(parts) as (acc, calls):
        rep = replay_controllers(ReplayLog(path), parallel=False)
    return per_cycle_us(acc, calls, rep["cycles"])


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
        parts = [_read_parts(log) for _ in range(repeats)]
        steps = [_split(path) for _ in range(repeats)]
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
        "replay_load_average": round(os.getloadavg()[0], 2),
    }
    for key in steps[0]:
        out[f"replay_{key}_us_per_cycle"] = statistics.median(s[key] for s in steps)
    print("replay split [us/cycle]: " + ", ".join(
        f"{k} {out[f'replay_{k}_us_per_cycle']}" for k in ("read", "inflate", *steps[0])),
        file=sys.stderr)
    return out
