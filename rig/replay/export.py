"""Export a log for other tools: raw frames to Vector's BLF and ASC (python-can's own
writers) or CSV, and any decoded topic to CSV with a header. One pass, streamed.

Raw frames (/can/rx and /can/tx, or the one given): BLF and ASC carry direction (Rx for
/can/rx, Tx for /can/tx) on channel 1, time = the run's start (metadata "run"
started_utc, else 0) + log time since the first frame: the rig's one clock for both
directions, in log order (a frame's own ``timestamp`` is its interface's clock; CSV
keeps it as a column). A decoded topic (/rig/sensors, /rig/commands, ...): one column
per field in the channel's schema order, after ``log_time_ns``; null is an empty cell.
"""
from __future__ import annotations

import csv
import datetime as _dt
from pathlib import Path

from plant.config import unknown
from rig.errors import UserError
from rig.replay.logfile import ReplayLog, message_of
from rig.replay.progress import NoProgress

__all__ = ["export", "FORMATS", "RAW_TOPICS", "RAW_CSV_HEADER"]

FORMATS = ("csv", "blf", "asc")
RAW_TOPICS = ("/can/rx", "/can/tx")
RAW_CSV_HEADER = ("log_time_ns", "direction", "timestamp_s", "arbitration_id",
                  "is_extended_id", "is_fd", "dlc", "data")


def _start_epoch(log: ReplayLog) -> float:
    text = log.metadata.get("run", {}).get("started_utc")
    if not text:
        return 0.0
    try:
        return _dt.datetime.fromisoformat(text).timestamp()
    except ValueError:
        return 0.0


def export(log: ReplayLog | str, fmt: str, out: str | Path, topics=None,
           progress=None) -> dict:
    """Write ``out``; returns {"format", "output", "topics", "messages", "log_seconds",
    "problems", "notes"}."""
    if not isinstance(log, ReplayLog):
        log = ReplayLog(log)
    if fmt not in FORMATS:
        raise UserError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")
    topics = tuple(topics) if topics else RAW_TOPICS
    raw = all(t in RAW_TOPICS for t in topics)
    if not raw:
        if fmt != "csv":
            raise UserError(f"--format {fmt}: raw frames only ({', '.join(RAW_TOPICS)}); a "
                            f"decoded topic goes to --format csv")
        if len(topics) != 1:
            raise UserError("--format csv: one decoded topic per file (--topic once)")
        if topics[0] not in log.channels:
            raise UserError(f"{log.path}: {unknown('topic', topics[0], sorted(log.channels))}")
    elif not any(t in log.channels for t in topics):
        known = ", ".join(sorted(log.channels)) or "none"
        raise UserError(f"{log.path}: no raw frames in the log (none of {', '.join(topics)}; "
                        f"topics: {known}): nothing to export as {fmt}")
    progress = progress or NoProgress()
    out = Path(out)
    try:
        if fmt == "csv":
            with open(out, "w", newline="", encoding="utf-8") as f:
                n, span = (_raw_csv if raw else _topic_csv)(log, topics, f, progress)
        else:
            n, span = _vector(log, fmt, topics, out, progress)
    except OSError as exc:
        raise UserError(f"-o {out}: cannot write: {exc.strerror or exc}") from None
    progress.close()
    return {"format": fmt, "output": str(out), "topics": list(topics), "messages": n,
            "log_seconds": span, "problems": list(log.problems), "notes": list(log.notes)}


def _pass(log: ReplayLog, topics, progress):
    """(topic, log_time_ns, msg) of ``topics``; problems kept on the log at the end."""
    reader = log.reader()
    n = 0
    try:
        for item in reader.messages(topics):
            yield item
            n += 1
            if not n & 4095:
                progress.update(item[1] * 1e-9)
    finally:
        log.take_problems(reader)


def _raw_csv(log, topics, f, progress) -> tuple[int, float]:
    w = csv.writer(f)
    w.writerow(RAW_CSV_HEADER)
    n, t0, t = 0, None, None
    for topic, t, m in _pass(log, topics, progress):
        if t0 is None:
            t0 = t
        w.writerow((t, "rx" if topic == "/can/rx" else "tx", repr(float(m["timestamp"] or 0.0)),
                    f"0x{m['arbitration_id']:03X}", int(bool(m["is_extended_id"])),
                    int(bool(m["is_fd"])), m["dlc"], m["data"]))
        n += 1
    return n, (t - t0) * 1e-9 if n else 0.0


def _cell(v):
    if v is None:
        return ""
    if v is True or v is False:
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return v


def _topic_csv(log, topics, f, progress) -> tuple[int, float]:
    w = csv.writer(f)
    fields = list(log.channels.get(topics[0]) or ())
    w.writerow(["log_time_ns"] + fields)
    n, t0, t = 0, None, None
    for _, t, m in _pass(log, topics, progress):
        if t0 is None:
            t0 = t
        w.writerow([t] + [_cell(m.get(k)) for k in fields])
        n += 1
    return n, (t - t0) * 1e-9 if n else 0.0


def _vector(log, fmt, topics, out: Path, progress) -> tuple[int, float]:
    import can
    writer = can.BLFWriter(out) if fmt == "blf" else can.ASCWriter(out)
    base = _start_epoch(log)
    n, t0, t = 0, None, None
    try:
        for topic, t, m in _pass(log, topics, progress):
            if t0 is None:
                t0 = t
            writer.on_message_received(message_of(m, timestamp=base + (t - t0) * 1e-9,
                                                  is_rx=topic == "/can/rx"))
            n += 1
    finally:
        writer.stop()
    return n, (t - t0) * 1e-9 if n else 0.0
