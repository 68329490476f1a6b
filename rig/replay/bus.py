"""Put a log's raw frames back on a bus with their original timing.

Frames: /can/tx (what the rig sent: drive the real devices or another tool as the rig
did), or /can/rx and /can/tx together (``all_frames``: the whole bus as the rig saw
it), in the logged order. Timing: each frame is due at start + (log time - first log
time) / speed on CLOCK_MONOTONIC, an absolute deadline (rig.rt.sleep_until_ns), so a
late frame does not delay the ones after it; the frames a cycle logged share its log
time and go back to back. Log time is the rig's one clock for received and sent frames
(a frame's own ``timestamp`` is its interface's clock). ``speed`` 0 sends as fast as
the bus takes them.

A reader thread decodes ahead into a bounded queue (memory stays bounded on any log),
so decompressing a chunk does not hold back a frame.

``live`` (rig.log.live.LiveOptions): the live view serves the log to Foxglove as it is
replayed, from a process of its own that reads the log and serves each message when the
frames of its log time are due (rig/log/liveserver.py); a stop requested from it ends
the replay (``stopped`` in the report says who asked).
"""
from __future__ import annotations

import queue
import threading
import time

from rig.can.bus import BusSpec, open_bus, parse_bus_spec
from rig.replay.logfile import ReplayLog, message_of
from rig.replay.progress import NoProgress
from rig.rt import sleep_until_ns

__all__ = ["replay_bus"]

_BATCH = 256
_LATE_NS = 1_000_000          # a frame more than 1 ms after its deadline counts as late


def replay_bus(log: ReplayLog | str, bus, speed: float = 1.0, all_frames: bool = False,
               progress=None, lead_s: float = 0.01, live=None) -> dict:
    """Send the frames; ``bus``: a --bus SPEC text or a rig.can.bus.BusSpec. Returns
    {"frames", "log_seconds", "wall_seconds", "late_frames", "late_max_ms", "start_ns",
    "speed", "problems", ...} (docs/replay.md)."""
    if not isinstance(log, ReplayLog):
        log = ReplayLog(log)
    if not speed >= 0:
        raise ValueError(f"speed must be >= 0, got {speed!r}")
    spec = bus if isinstance(bus, BusSpec) else parse_bus_spec(bus)
    progress = progress or NoProgress()
    topics = ("/can/rx", "/can/tx") if all_frames else ("/can/tx",)
    log.require(topics, "put its frames on a bus")
    view = stop = None
    if live is not None:                 # refused (a port in use, ...) before any frame
        from rig.log.live import LiveProcess, StopFlag
        stop = StopFlag.create()
        view = LiveProcess(live, stop, replay=log.path)
    try:
        cbus = open_bus(spec, log.rig.can.bus)
    except BaseException:
        if view is not None:
            view.close(1.0)
        raise
    stop_map = stop.map if stop is not None else None
    stopped = None
    reader = log.reader()
    q: queue.Queue = queue.Queue(maxsize=64)
    halt = threading.Event()
    failure: list = []

    def put(item) -> bool:
        while not halt.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        batch = []
        try:
            for topic, t_ns, m in reader.messages(topics):
                batch.append((t_ns, message_of(m, is_rx=topic == "/can/rx")))
                if len(batch) >= _BATCH:
                    if not put(batch):
                        return
                    batch = []
        except BaseException as exc:       # handed to the sending thread, raised there
            failure.append(exc)
        finally:
            if batch:
                put(batch)
            put(None)

    thread = threading.Thread(target=produce, name="replay-reader", daemon=True)
    thread.start()
    sent = failed = late = 0
    late_max = 0
    t_first = start = None
    last_t = None
    wall0 = time.perf_counter()
    inv = 1.0 / speed if speed > 0 else 0.0
    try:
        while True:
            batch = q.get()
            if batch is None:
                break
            for t_ns, msg in batch:
                if t_first is None:
                    t_first = t_ns
                    start = time.monotonic_ns() + round(lead_s * 1e9)
                    if view is not None:
                        view.send(("start", start, t_first, speed))
                if stop_map is not None and stop_map[0]:
                    stopped = stop.get()
                    break
                deadline = start + round((t_ns - t_first) * inv)
                if deadline > time.monotonic_ns():
                    sleep_until_ns(deadline)
                if cbus.send(msg):
                    sent += 1
                else:
                    failed += 1
                lateness = time.monotonic_ns() - deadline
                if lateness > _LATE_NS:
                    late += 1
                if lateness > late_max:
                    late_max = lateness
                last_t = t_ns
                if not (sent + failed) & 255:
                    progress.update((t_ns - t_first) * 1e-9)
            if stopped:
                break
    finally:
        halt.set()
        cbus.close()
        thread.join(timeout=2.0)
        progress.close()
        live_summary = view.close() if view is not None else None
        if stop is not None:
            stop.close()
    if failure:
        raise failure[0]
    log.take_problems(reader)
    return {
        "frames": sent,
        "failed": failed,
        "topics": list(topics),
        "speed": speed,
        "bus": spec.text,
        "log_seconds": (last_t - t_first) * 1e-9 if sent or failed else 0.0,
        "wall_seconds": time.perf_counter() - wall0,
        "late_frames": late,
        "late_max_ms": late_max / 1e6,
        "start_ns": start,
        "bus_events": cbus.events(),
        "problems": list(log.problems),
        "notes": list(log.notes),
        "live": live_summary,
        "stopped": stopped,
    }
