"""The loop side of the logger: ``put`` appends a tuple, ``tick`` hands the batch to the
writer process every ``batch_cycles`` cycles as one frame (rig/log/wire.py: msgpack;
`rig bench log`: ``tap_put_us`` per put, ``tap_handover_us_per_msg`` for the encoding).

    tap = LogTap("logs/run.mcap", blocking=lockstep)
    rx = tap.channel("/can/rx", CAN_FIELDS)
    sensors = tap.channel("/rig/sensors", ("theta_mp", "omega_p", "r_g", "nu"))
    tap.attach("rig.yaml", text, "application/yaml")
    tap.metadata("run", {"sequence": "smoke", "version": __version__})
    ...                                        # in the cycle:
    sensors.put(info.t_ns, (theta_mp, omega_p, r_g, nu))
    tap.tick()                                 # once per cycle
    ...
    tap.close()                                # everything put is in the file

Values are fixed-order tuples matching the channel's fields; keep no reference to a
mutable object you change later (the tuple is encoded at the next handover, up to
``batch_cycles`` cycles later). Log time is the rig's clock in ns (CycleInfo.t_ns).

``blocking=True`` (lockstep): a handover waits for the pipe, so a fast run cannot
outrun the writer (back-pressure, nothing lost). ``blocking=False`` (real time): the
handover never blocks the loop; bytes the pipe cannot take wait in memory and go at
the next handover; beyond ``max_pending_bytes`` batches are dropped and counted in
``dropped`` (the writer sustains >= 200 000 messages/s, 15x a 1 kHz rig's rate).

The writer is a separate process (a fresh interpreter, rig/log/writer.py, talking
multiprocessing's framed pipe protocol), so JSON formatting and compression never
take the loop's GIL; it does not re-import the caller's __main__ as multiprocessing's
spawn would. If the rig dies, the writer sees the pipe
close and still finishes its file; a normal exit, Ctrl-C or close() loses nothing
that was put. Start the tap before apply_realtime (the writer drops SCHED_FIFO and
the pinning it would inherit anyway).

``live=LiveOptions(...)`` (rig/log/live.py) serves the run to Foxglove as well: the
writer starts the live view's process and forwards it what it receives, never waiting
for it. ``path=None`` with ``live``: the live view alone, no file. The one request the
live view can make of the rig, a stop, the cycle reads with ``stop_requested()``:

    why = tap.stop_requested()                 # once per cycle: None, or the origin text
    if why:
        rig.request(estop=why)                 # the same safe stop as Ctrl-C
"""
from __future__ import annotations

import atexit
import json
import os
import select
import struct
import subprocess
from pathlib import Path

from rig import __version__
from rig.errors import UserError
from rig.log.live import LiveOptions, StopFlag, spawn, started, wait_reply
from rig.log.schema import CAN_FIELDS, CAN_SCHEMA_NAME, parse_fields
from rig.log.wire import batch_frame, frame

__all__ = ["LogTap", "LogChannel"]

_HDR = struct.Struct("!i")        # multiprocessing.Connection's frame header


class LogChannel:
    """Handle of one topic: ``ch.put(t_ns, values)``. A cycle that logs many rows may
    instead call ``ch.append((ch.id, t_ns, values))`` (the same, one call less)."""
    __slots__ = ("id", "topic", "fields", "put", "append")

    def __init__(self, cid: int, topic: str, fields: tuple, append):
        self.id = cid
        self.topic = topic
        self.fields = fields
        self.append = append        # the tap's batch list's append
        # put(t_ns, values): one tuple appended to the tap's batch list
        self.put = lambda t_ns, values, _a=append, _c=cid: _a((_c, t_ns, values))

    def __repr__(self) -> str:
        return f"LogChannel({self.topic!r}, {len(self.fields)} fields)"


class LogTap:
    def __init__(self, path, *, batch_cycles: int = 50, max_batch: int = 20_000,
                 blocking: bool = True, chunk_s: float = 0.5, chunk_bytes: int = 1 << 20,
                 zstd_level: int = 1, digits: int = 14, avoid_cpu: int = -1,
                 max_pending_bytes: int = 256 << 20, start_timeout: float = 60.0,
                 live: LiveOptions | None = None):
        if path is None and live is None:
            raise ValueError("LogTap needs a path, or live options for a live view alone")
        self.path = Path(path) if path is not None else None
        if self.path is not None and not self.path.parent.is_dir():
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                # (a file where a directory should be: mkdir says "File exists")
                why = next((f"{d} is not a directory" for d in self.path.parents
                            if d.exists() and not d.is_dir()), exc.strerror)
                raise UserError(f"cannot write log {self.path}: {why}") from None
        self.batch_cycles = max(1, int(batch_cycles))
        self.max_batch = int(max_batch)
        self.blocking = bool(blocking)
        self.digits = int(digits)
        self.max_pending = int(max_pending_bytes)
        self._buf: list = []
        self._append = self._buf.append
        self._n = 0
        self._pending = bytearray()
        self._channels: dict[str, LogChannel] = {}
        self.dropped = 0                 # messages dropped (writer gone or far behind)
        self.problem: str | None = None  # one line, set when the writer failed
        self.summary: dict | None = None
        self._closed = False
        self._sync_token = 0
        opts = {"chunk_s": float(chunk_s), "chunk_bytes": int(chunk_bytes),
                "zstd_level": int(zstd_level), "avoid_cpu": int(avoid_cpu),
                "library": f"empact-rig {__version__}"}
        self._stop = StopFlag.create() if live is not None else None
        self._stop_map = self._stop.map if self._stop is not None else None
        fds = ()
        if live is not None:
            opts.update(live=live.to_json(), stop_fd=self._stop.fd)
            fds = (self._stop.fd,)
            start_timeout += live.wait_s
        self._proc, self._fd, self._replies = spawn(
            "rig.log.writer", ["" if self.path is None else str(self.path), json.dumps(opts)], fds)
        os.set_blocking(self._fd, self.blocking)
        try:
            reply = self._wait_reply(("ready", "error"), start_timeout)
        except BaseException:               # Ctrl-C before the writer was ready (--live-wait):
            self._proc.kill()               # no run, so no file
            self._proc.wait()
            raise
        self._closed = reply is None or reply[0] != "ready"
        try:
            started(reply, self._fd, self._join, lambda: (
                f"cannot write log {self.path}: the writer process did not start (exit code "
                f"{self._proc.poll()})"))
        except UserError:
            if self._stop is not None:
                self._stop.close()
            raise
        self.writer_pid = reply[1]
        self.live_url = reply[2]["url"] if reply[2] else None    # ws://HOST:PORT
        atexit.register(self.close)

    # -- declarations ---------------------------------------------------------------
    def channel(self, topic: str, fields, *, schema_name: str | None = None,
                digits: int | None = None, metadata: dict | None = None) -> LogChannel:
        """Declare a topic once; returns the handle whose ``put`` the cycle calls."""
        if topic in self._channels:
            ch = self._channels[topic]
            if ch.fields != parse_fields(fields):
                raise ValueError(f"channel {topic} declared again with other fields")
            return ch
        flds = parse_fields(fields)
        if schema_name is None:
            schema_name = (CAN_SCHEMA_NAME if flds == parse_fields(CAN_FIELDS)
                           else topic.strip("/").replace("/", "."))
        cid = len(self._channels) + 1
        ch = LogChannel(cid, topic, flds, self._append)
        self.flush()
        self._send(("c", cid, topic, tuple((f.name, f.type, f.description) for f in flds),
                    schema_name, self.digits if digits is None else int(digits),
                    {str(k): str(v) for k, v in (metadata or {}).items()}))
        self._channels[topic] = ch
        return ch

    def attach(self, name: str, text, media_type: str = "text/plain",
               log_time_ns: int = 0) -> None:
        """A file inside the log (config, gains, sequence, DBC ...); text or bytes."""
        data = text.encode() if isinstance(text, str) else bytes(text)
        self.flush()
        self._send(("a", str(name), str(media_type), data, int(log_time_ns)))

    def metadata(self, name: str, mapping: dict) -> None:
        """A metadata record; values that are not text are written as JSON."""
        import json
        data = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in mapping.items()}
        self.flush()
        self._send(("d", str(name), data))

    # -- the cycle ------------------------------------------------------------------
    def put(self, channel, t_ns: int, values) -> None:
        """``tap.put(handle_or_topic, t_ns, values)``; ``handle.put`` is faster."""
        try:
            cid = channel.id
        except AttributeError:
            cid = self._channels[channel].id
        self._append((cid, t_ns, values))

    def tick(self) -> None:
        """Once per cycle: hands the batch over every ``batch_cycles`` cycles (or when
        it holds ``max_batch`` messages)."""
        self._n += 1
        if self._n >= self.batch_cycles or len(self._buf) >= self.max_batch:
            self.flush()
        elif self._pending:
            self._pump(False)

    def flush(self) -> None:
        """Hand everything put so far to the writer now."""
        self._n = 0
        if not self._buf:
            return
        if self._pending and len(self._pending) > self.max_pending or self.problem:
            self.dropped += len(self._buf)
            self._buf.clear()
            return
        data = batch_frame(self._buf)
        self._buf.clear()
        self._queue(data)

    def stop_requested(self) -> str | None:
        """A stop the live view asked for: None (one shared byte read, ~0.1 us: call it
        once per cycle), or where it came from, one line ("live view: stop requested by
        127.0.0.1:50312 (service /rig/stop)"), for ``rig.request(estop=...)``."""
        m = self._stop_map
        if m is None or not m[0]:
            return None
        return self._stop.get()

    def lost(self) -> str | None:
        """Why the record is losing data now (the writer died, the disk is full, or it fell
        so far behind that batches were dropped), or None (cheap: read every cycle)."""
        if self.problem:
            return f"log lost: {self.problem}"
        if self.dropped:
            return f"log lost: {self.dropped} messages dropped (the writer fell behind)"
        return None

    # -- transport ------------------------------------------------------------------
    def _send(self, msg) -> None:
        self._queue(frame(msg))

    def _queue(self, payload: bytes) -> None:
        if self._closed or self.problem:
            return
        self._pending += _HDR.pack(len(payload))
        self._pending += payload
        self._pump(self.blocking)

    def _pump(self, block: bool) -> None:
        p = self._pending
        while p:
            try:
                n = os.write(self._fd, p)
                del p[:n]
            except BlockingIOError:
                if not block:
                    return
                select.select([], [self._fd], [], 1.0)
            except OSError:                      # the writer is gone
                self.dropped += 1
                p.clear()
                self._writer_failed()
                return

    def _wait_reply(self, kinds, timeout):
        def seen(msg):
            if msg[0] == "error":                # the writer's one line, whatever was awaited
                self.problem = msg[1]
        return wait_reply(self._replies, kinds, timeout, seen)

    def _writer_failed(self) -> None:
        if self.problem:
            return
        reply = self._wait_reply(("error",), 1.0)
        if reply is None:
            self._join(1.0)
            self.problem = (f"log {self.path}: the writer process exited "
                            f"(code {self._proc.poll()}); later data is lost")

    # -- synchronisation and the end -------------------------------------------------
    def sync(self, timeout: float = 30.0) -> bool:
        """Block until everything put so far is in the file (its chunk closed, flushed
        to the OS). Not for the cycle: it waits for the writer."""
        self.flush()
        self._sync_token += 1
        self._send(("s", self._sync_token))
        was = self.blocking
        os.set_blocking(self._fd, True)
        try:
            self._pump(True)
        finally:
            os.set_blocking(self._fd, was)
        reply = self._wait_reply(("synced",), timeout)
        return reply is not None and reply[1] == self._sync_token

    def close(self, timeout: float = 60.0) -> dict | None:
        """Hand over the rest, close the pipe and wait for the writer's footer.
        Returns the writer's summary (messages, chunks, bytes, ...)."""
        if self._closed:
            return self.summary
        try:
            atexit.unregister(self.close)
            self.flush()
            if not self.problem:
                os.set_blocking(self._fd, True)
                self._pump(True)
        finally:
            self._closed = True
            os.close(self._fd)                    # EOF: the writer finishes the file
        reply = self._wait_reply(("done",), timeout)
        self._join(timeout)
        if reply is not None:
            self.summary = reply[1]
            self.summary["dropped_by_tap"] = self.dropped
        elif not self.problem:
            self.problem = f"log {self.path}: the writer did not finish within {timeout:g} s"
        self._replies.close()
        if self._stop is not None:
            self._stop_map = None
            self._stop.close()
        return self.summary

    def _join(self, timeout: float) -> None:
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass

    def __enter__(self) -> "LogTap":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
