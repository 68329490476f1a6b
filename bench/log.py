"""`rig bench log`: writer throughput and the loop-side cost of the tap.

``log_msgs_per_s`` is end to end (first put to footer written, wall time): on a
shared 2-vCPU machine it falls when other processes take the writer's core;
``log_writer_msgs_per_cpu_s`` is the writer's own cost.

The message mix is one lockstep cycle of the rig as the issue describes it: about
13 messages per 1 ms cycle, seven raw CAN frames (CiA 402-style, platform.md), the /rig/* channels and a
/plant/truth of 40 fields. Values vary per cycle (full-precision floats, the worst
case for JSON number formatting).
"""
from __future__ import annotations

import math
import os
import statistics
import tempfile
import time

from rig.log.schema import CAN_FIELDS

SENSORS = ("theta_mp", "theta_ms", "theta_d", "theta_l", "omega_mp", "omega_ms", "omega_p",
           "omega_s", "omega_d", "omega_l", "T_in", "T_ds", "T_lm", "r_g", "nu")
SETPOINTS = ("r_g", "shift_rate", "omega_p", "T_load", "T_ms", "nu")
COMMANDS = ("T_mp", "T_ms", "T_d", "T_l", "en_mp:boolean", "en_ms:boolean", "en_d:boolean",
            "en_l:boolean")
CONTROLLERS = tuple(f"x{i}" for i in range(10))
TIMING = ("cycle:integer", "lateness_us", "compute_us", "overruns:integer")
TRUTH = tuple(f"truth_{i}" for i in range(40))


def _declare(tap):
    return {
        "rx": tap.channel("/can/rx", CAN_FIELDS), "tx": tap.channel("/can/tx", CAN_FIELDS),
        "sensors": tap.channel("/rig/sensors", SENSORS),
        "setpoints": tap.channel("/rig/setpoints", SETPOINTS),
        "commands": tap.channel("/rig/commands", COMMANDS),
        "controllers": tap.channel("/rig/controllers", CONTROLLERS),
        "timing": tap.channel("/rig/timing", TIMING),
        "truth": tap.channel("/plant/truth", TRUTH),
    }


def _cycle(ch, k: int) -> list:
    """One cycle's messages as (channel, t_ns, values)."""
    t = k * 1_000_000
    s = math.sin(k * 1e-3) + 1.2345678901234567
    frame = bytes(((k + i) & 0xFF for i in range(8)))
    out = [(ch["rx"], t, (t * 1e-9 + i * 1e-5, 0x181 + i, False, False, 8, frame))
           for i in range(4)]
    out += [(ch["tx"], t, (t * 1e-9 + i * 1e-5, 0x201 + i, False, False, 8, frame))
            for i in range(3)]
    out.append((ch["sensors"], t, tuple(s * (i + 1) for i in range(15))))
    out.append((ch["setpoints"], t, (0.5 + s, 0.002, 150.0, 20.0, 0.2, 0.01)))
    out.append((ch["commands"], t, (s * 0.1, 0.2, 20.0 * s, -20.0 * s, True, True, True, True)))
    out.append((ch["controllers"], t, tuple(s * i for i in range(10))))
    out.append((ch["timing"], t, (k, 12.5 + s, 40.0 + s, 0)))
    out.append((ch["truth"], t, tuple(s * (i + 0.5) for i in range(40))))
    return out


def _one_run(cycles: int) -> tuple[float, float]:
    """Writer-bound: the values are made before the clock starts, so the rig side
    only puts, ticks and encodes the batches."""
    from rig.log.tap import LogTap
    with tempfile.TemporaryDirectory() as d:
        tap = LogTap(os.path.join(d, "bench.mcap"), blocking=True)
        ch = _declare(tap)
        work = [_cycle(ch, k) for k in range(cycles)]
        n = sum(len(c) for c in work)
        tap.sync()
        t0 = time.perf_counter()
        tick = tap.tick
        for msgs in work:
            for c, t, v in msgs:
                c.put(t, v)
            tick()
        summary = tap.close()
        wall = time.perf_counter() - t0
        assert summary and summary["messages"] == n, summary
        return n / wall, summary["writer_cpu_s"] / n * 1e6


def _put_cost(n: int = 200_000) -> tuple[float, float]:
    """Loop-side cost without a writer: put (append a tuple) and the handover's
    encoding (rig.log.wire.batch_frame), per message."""
    from rig.log.tap import LogChannel
    from rig.log.wire import batch_frame
    buf: list = []
    ch = LogChannel(1, "/x", (), buf.append)
    v = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    put = ch.put
    t0 = time.perf_counter_ns()
    for k in range(n):
        put(k, v)
    put_us = (time.perf_counter_ns() - t0) / n / 1e3
    batch = buf[:650]                     # 50 cycles of 13 messages
    t0 = time.perf_counter_ns()
    for _ in range(200):
        batch_frame(batch)
    pickle_us = (time.perf_counter_ns() - t0) / 200 / 650 / 1e3
    return put_us, pickle_us


def bench_log(repeats: int = 3, cycles: int = 20_000) -> dict:
    runs = [_one_run(cycles) for _ in range(repeats)]
    puts = [_put_cost() for _ in range(repeats)]
    return {
        "log_msgs_per_s": round(statistics.median(r[0] for r in runs)),
        "log_writer_cpu_us_per_msg": round(statistics.median(r[1] for r in runs), 3),
        # what the writer sustains when it has a core to itself (CPU time, not wall)
        "log_writer_msgs_per_cpu_s": round(1e6 / statistics.median(r[1] for r in runs)),
        "tap_put_us": round(statistics.median(p[0] for p in puts), 3),
        "tap_handover_us_per_msg": round(statistics.median(p[1] for p in puts), 3),
    }
