"""The log writer process: reads batches from the rig through a pipe, formats JSON,
compresses and writes the MCAP file, off the real-time loop's GIL.

Started by LogTap as ``python -m rig.log.writer IN_FD REPLY_FD PATH OPTIONS_JSON`` in
a session of its own (a fresh interpreter: nothing of the rig's process, its
__main__ or its real-time settings comes along; Ctrl-C at the terminal does not
reach it).

Frames on the pipe are multiprocessing's length-prefixed bytes, each a tuple (message
batches in msgpack, the rest pickled: rig/log/wire.py):

    ("c", id, topic, fields, schema_name, digits, metadata)   declare a channel
    ("m", [(id, log_time_ns, values), ...])                    messages
    ("a", name, media_type, data, log_time_ns)                 attachment
    ("d", name, {key: text})                                   metadata record
    ("s", token)                                               sync: chunk closed, flushed, reply

With a live view (OPTIONS_JSON "live", "stop_fd"), the live view's process is started
first (rig/log/liveserver.py; a refusal, such as its address in use, is the writer's
error before any file exists) and every channel declaration and message batch is
forwarded to it as the very bytes that came, without waiting (rig/log/live.py,
LiveProcess.forward). Its summary joins the writer's as "live". An empty PATH (with a
live view only) writes no file.

A chunk is closed when it holds ``chunk_bytes``, spans ``chunk_s`` of log time, or
has been open ``chunk_s`` of wall time, so a SIGKILL of this process loses at most
about that much. End of file on the pipe (the rig closed it, or died) finishes the
file: summary, indexes, footer. SIGINT is ignored (Ctrl-C reaches the whole process
group; the rig decides when logging ends); SIGTERM finishes with what has arrived.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from multiprocessing.connection import Connection

from rig.log import wire
from rig.log.mcapfile import McapFile
from rig.log.schema import Field, json_schema, make_formatter

__all__ = ["writer_main", "main"]


def _leave_realtime(avoid_cpu: int) -> None:
    """A writer started from a real-time thread inherits SCHED_FIFO and the pinning:
    drop both, and keep off the loop's CPU when there is another one."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        cpus = set(range(os.cpu_count() or 1))
        if avoid_cpu in cpus and len(cpus) > 1:
            cpus.discard(avoid_cpu)
        os.sched_setaffinity(0, cpus)
    except (OSError, AttributeError):
        pass


class _Session:
    def __init__(self, f: McapFile, opts: dict):
        self.f = f
        self.fast: list = [None]
        self.safe: list = [None]
        self.chunk_s = float(opts["chunk_s"])
        self.chunk_ns = int(self.chunk_s * 1e9)
        self.bad_values = 0
        self.dropped = 0
        self.bad_frames = 0
        self.cpu_s = 0.0

    def handle(self, msg, reply) -> None:
        kind = msg[0]
        f = self.f
        if kind == "m":
            batch = msg[1]
            bad, dropped = f.add_formatted(batch, self.fast, self.safe)
            self.bad_values += bad
            self.dropped += dropped
            if batch and f.chunk_t0 is not None and (
                    f.chunk_size >= f.chunk_bytes
                    or abs(batch[-1][1] - f.chunk_t0) >= self.chunk_ns
                    or time.monotonic() - f.chunk_wall0 >= self.chunk_s):
                f.close_chunk()
        elif kind == "c":
            _, cid, topic, fields, schema_name, digits, metadata = msg
            fields = tuple(Field(*x) for x in fields)
            sid = f.add_schema(schema_name, json_schema(schema_name, fields))
            fast, safe = make_formatter(fields, digits)
            f.add_channel(cid, topic, sid, "json", metadata)
            self.fast.append(fast)
            self.safe.append(safe)
        elif kind == "a":
            _, name, media_type, data, log_time = msg
            f.add_attachment(name, media_type, data, log_time=log_time)
        elif kind == "d":
            f.add_metadata(msg[1], msg[2])
        elif kind == "s":
            f.close_chunk()
            reply.send(("synced", msg[1]))
        else:
            self.bad_frames += 1

    def due(self) -> bool:
        f = self.f
        return f.chunk_t0 is not None and time.monotonic() - f.chunk_wall0 >= self.chunk_s


class _NoFile:
    """The McapFile calls of a writer that serves a live view only (no PATH)."""
    chunk_t0 = None
    chunk_wall0 = 0.0
    chunk_size = 0
    chunk_bytes = 1 << 20

    def add_schema(self, *a, **k) -> int:
        return 0

    def add_formatted(self, batch, fast, safe) -> tuple[int, int]:
        return 0, 0

    def add_channel(self, *a, **k) -> None:
        pass

    add_attachment = add_metadata = close_chunk = abort = add_channel

    def finish(self) -> dict:
        return {"messages": 0, "chunks": 0, "channels": 0, "attachments": 0, "metadata": 0,
                "bytes": 0, "file": None}


def _start_live(opts: dict, reply):
    """The live view's process when asked for (None when not); False after a refusal
    (sent as the writer's error)."""
    if not opts.get("live"):
        return None
    from rig.errors import UserError
    from rig.log.live import LiveOptions, LiveProcess, StopFlag
    try:
        return LiveProcess(LiveOptions.from_json(opts["live"]), StopFlag.attach(opts["stop_fd"]))
    except UserError as exc:
        reply.send(("error", str(exc)))
        return False


def writer_main(conn, reply, path: str, opts: dict) -> None:
    """The writer's work: ``conn`` and ``reply`` are multiprocessing Connections."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    _leave_realtime(int(opts.get("avoid_cpu", -1)))
    live = _start_live(opts, reply)
    if live is False:
        return
    try:
        f = McapFile(path, chunk_bytes=opts["chunk_bytes"], zstd_level=opts["zstd_level"],
                     profile=opts.get("profile", ""),
                     library=opts.get("library", "empact-rig")) if path else _NoFile()
    except OSError as exc:
        reply.send(("error", f"cannot write log {path}: {exc.strerror or exc}"))
        if live is not None:
            live.close(1.0)
        return
    reply.send(("ready", os.getpid(), live.info if live is not None else None))
    s = _Session(f, opts)
    cpu0 = time.process_time()
    truncated = False

    def take(data: bytes) -> None:
        msg = wire.loads(data)
        s.handle(msg, reply)
        if live is not None and msg[0] in ("m", "c"):
            live.forward(data, len(msg[1]) if msg[0] == "m" else 0, droppable=msg[0] == "m")
    try:
        while True:
            if stop:                               # SIGTERM: take what is there, finish
                while conn.poll(0):
                    try:
                        take(conn.recv_bytes())
                    except (EOFError, *wire.DAMAGED):
                        break
                break
            if f.chunk_t0 is not None:
                timeout = max(0.0, f.chunk_wall0 + s.chunk_s - time.monotonic())
            else:
                timeout = 1.0
            if live is not None and live.pending:
                timeout = min(timeout, 0.02)       # the live view's bytes go when they can
            if not conn.poll(timeout):
                if s.due():
                    f.close_chunk()
                if live is not None:
                    live.pump()
                continue
            try:
                data = conn.recv_bytes()
            except EOFError:
                break
            except OSError:                        # the rig died in the middle of a frame
                truncated = True
                break
            try:
                take(data)
            except OSError:
                raise
            except Exception:                      # noqa: BLE001 - a damaged frame or
                s.bad_frames += 1                  # a declaration that makes no sense
        summary = f.finish()
    except OSError as exc:                         # disk full, file removed, ...
        f.abort()
        try:
            reply.send(("error", f"log {path}: write failed: {exc.strerror or exc}; "
                                 f"the file has what was written before (reads as a stream)"))
        except OSError:
            pass
        os._exit(1)
    summary.update(bad_values=s.bad_values, dropped=s.dropped, bad_frames=s.bad_frames,
                   last_frame_incomplete=truncated, writer_cpu_s=time.process_time() - cpu0)
    if live is not None:                           # after the file is whole
        summary["live"] = live.close()
    try:
        reply.send(("done", summary))
    except OSError:                                # nobody listens: the rig is gone
        pass


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    in_fd, reply_fd, path, opts = int(argv[0]), int(argv[1]), argv[2], json.loads(argv[3])
    writer_main(Connection(in_fd, writable=False), Connection(reply_fd, readable=False),
                path, opts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
