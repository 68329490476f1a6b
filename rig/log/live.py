"""The live view's options, its stop request, and its process, as the rig's side sees them.

The live view serves a run to Foxglove (docs/live-view.md). Its server is a process of
its own (rig/log/liveserver.py), never the real-time loop's: the log writer starts it
and forwards it the batches it receives (``rig run``, ``rig sim``), or ``rig replay
--bus`` starts it on the log it replays. Nothing the live view does, or any client of
it does, can hold up the loop or the MCAP file: the writer hands a batch over without
waiting (a batch the live process cannot take is dropped for the live view, counted),
and a slow client loses live messages only (rig/log/liveproxy.py).

The one thing the live view can ask of the rig is a stop: the live process writes the
request (its origin as text) into a page of memory shared with the rig's process
(``StopFlag``), which the cycle reads once per cycle with ``LogTap.stop_requested()``
(one byte read when nothing was asked; about 0.1 us).
"""
from __future__ import annotations

import ipaddress
import json
import math
import mmap
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection
from pathlib import Path

from rig.errors import UserError
from rig.log import wire

__all__ = ["LiveOptions", "StopFlag", "LiveProcess", "DEFAULT_ADDRESS", "add_live_arguments",
           "live_from_args", "parse_address", "child_env", "is_loopback", "live_line",
           "wait_reply"]

DEFAULT_ADDRESS = "127.0.0.1:8765"
DEFAULT_RATE_HZ = 50.0
MAX_RATE_HZ = 1000.0
DEFAULT_QUEUE = 1024          # live messages per client (the SDK's own default backlog)
STOP_SERVICE = "/rig/stop"
_HDR = struct.Struct("!i")    # multiprocessing.Connection's frame header
F_SETPIPE_SZ = 1031


@dataclass(frozen=True)
class LiveOptions:
    """What ``--live`` asked for. ``topics`` None: every topic but the raw CAN frames;
    ("all",): every topic; the event topics (``*/events``) are always served."""
    host: str = "127.0.0.1"
    port: int = 8765
    topics: tuple[str, ...] | None = None
    rate_hz: float = DEFAULT_RATE_HZ
    queue: int = DEFAULT_QUEUE
    wait_s: float = 0.0

    @property
    def address(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "LiveOptions":
        d = json.loads(text)
        if d.get("topics") is not None:
            d["topics"] = tuple(d["topics"])
        return cls(**d)


def parse_address(text: str, option: str = "--live") -> tuple[str, int]:
    """HOST:PORT (IPv6 as [ADDR]:PORT) -> (host, port); a bad one is a one-line refusal.
    Port 0 asks the system for a free port (the live view prints the one it got)."""
    t = str(text).strip()
    host, sep, port = t.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    why = None
    if not sep or not host:
        why = "not HOST:PORT"
    elif not port.isdigit() or not 0 <= int(port) <= 65535:
        why = f"port {port!r} is not a number 0..65535"
    elif ":" in host and not _is_ip(host):
        why = "an IPv6 address goes in brackets, [ADDR]:PORT"
    elif any(c.isspace() or c in "/[]" for c in host):
        why = "not HOST:PORT"
    if why:
        hint = "" if sep else f" (give the address after the other arguments, or {option}=HOST:PORT)"
        raise UserError(f"{option} {t!r}: {why}, e.g. {DEFAULT_ADDRESS}{hint}")
    return host, int(port)


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback address (only this machine
    can connect)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback
                               for i in infos)


def add_live_arguments(p) -> None:
    """--live, --live-topics, --live-rate, --live-wait (rig run, rig sim, rig replay)."""
    g = p.add_argument_group("live view (Foxglove; docs/live-view.md)")
    g.add_argument("--live", nargs="?", const=DEFAULT_ADDRESS, default=None, metavar="HOST:PORT",
                   help=f"serve the run to Foxglove over its WebSocket protocol (default "
                        f"{DEFAULT_ADDRESS}, this machine only; another address lets others "
                        f"connect). Write --live=HOST:PORT or put --live after the other "
                        f"arguments")
    g.add_argument("--live-topics", metavar="T1,T2,...", default=None,
                   help="topics to serve (default: every topic but the raw CAN frames "
                        "/can/rx, /can/tx; 'all' for every one); event topics always")
    g.add_argument("--live-rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                   help=f"decimate each channel to HZ per second of log time, keeping each "
                        f"window's min and max in <topic>/minmax (default {DEFAULT_RATE_HZ:g})")
    g.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                   help="before the start, wait up to S s for a client to connect")


def live_from_args(args) -> LiveOptions | None:
    """The LiveOptions of the parsed ``--live*`` arguments (None without --live); a bad
    value is a one-line refusal, before anything starts."""
    used = [o for o, v in (("--live-topics", args.live_topics is not None),
                           ("--live-rate", args.live_rate != DEFAULT_RATE_HZ),
                           ("--live-wait", args.live_wait != 0.0)) if v]
    if args.live is None:
        if used:
            raise UserError(f"{used[0]} needs --live")
        return None
    host, port = parse_address(args.live)
    rate = args.live_rate
    if not (math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ):
        raise UserError(f"--live-rate {rate:g}: a rate in Hz, 0 < HZ <= {MAX_RATE_HZ:g}")
    wait = args.live_wait
    if not (math.isfinite(wait) and 0 <= wait <= 3600):
        raise UserError(f"--live-wait {wait:g}: seconds, 0..3600")
    topics = None
    if args.live_topics is not None:
        topics = tuple(t.strip() for t in args.live_topics.split(",") if t.strip())
        bad = [t for t in topics if t != "all" and not t.startswith("/")]
        if not topics or bad:
            raise UserError(f"--live-topics {args.live_topics!r}: a comma-separated list of "
                            f"topics such as /rig/sensors,/can/rx, or 'all'")
    return LiveOptions(host=host, port=port, topics=topics, rate_hz=float(rate),
                       wait_s=float(wait))


def live_line(summary: dict | None) -> str | None:
    """The run summary's line for the live view (from the live process's summary)."""
    if not summary:
        return None
    clients = summary.get("clients", [])
    dropped = sum(c.get("dropped", 0) for c in clients)
    parts = [f"live view {summary.get('url', '?')}: {len(clients)} client"
             f"{'' if len(clients) == 1 else 's'}, {sum(c.get('sent', 0) for c in clients)} "
             f"messages sent, {dropped} dropped for slow clients"]
    if summary.get("dropped_before_server"):
        parts.append(f"{summary['dropped_before_server']} not served (the live process "
                     f"fell behind)")
    if summary.get("stop"):
        parts.append(f"stop requested: {summary['stop']}")
    return "; ".join(parts)


def child_env() -> dict:
    """The environment of a child interpreter that imports this tree's rig package."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])          # the tree holding rig/
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


class StopFlag:
    """A page of memory shared by the rig and the live process: byte 0 is set once a stop
    was requested, bytes 1-2 the length of its origin text, 3... the text (UTF-8).
    The rig creates it (``create``) and passes ``fd`` to its children, which ``attach``."""
    SIZE = 4096

    def __init__(self, fd: int):
        self.fd = fd
        self.map = mmap.mmap(fd, self.SIZE)
        self._lock = threading.Lock()

    @classmethod
    def create(cls) -> "StopFlag":
        try:
            fd = os.memfd_create("rig-live-stop", 0)
        except (AttributeError, OSError):            # no memfd: an unlinked file is shared too
            f = tempfile.TemporaryFile()
            fd = os.dup(f.fileno())
            f.close()
        os.ftruncate(fd, cls.SIZE)
        return cls(fd)

    @classmethod
    def attach(cls, fd: int) -> "StopFlag":
        return cls(fd)

    def request(self, origin: str) -> bool:
        """Ask for the stop; the first request wins (False for a later one)."""
        with self._lock:
            m = self.map
            if m[0]:
                return False
            data = origin.encode("utf-8", errors="replace")[:self.SIZE - 3]
            m[3:3 + len(data)] = data
            m[1:3] = len(data).to_bytes(2, "little")
            m[0] = 1
            return True

    def get(self) -> str | None:
        """The stop request's origin text, or None when none was made."""
        m = self.map
        if not m[0]:
            return None
        n = int.from_bytes(m[1:3], "little")
        return m[3:3 + n].decode("utf-8", errors="replace")

    def close(self) -> None:
        try:
            self.map.close()
        except (BufferError, ValueError):
            pass
        try:
            os.close(self.fd)
        except OSError:
            pass


class LiveProcess:
    """The live server process (``python -m rig.log.liveserver``), seen from the process
    that feeds it (the log writer, or ``rig replay --bus``).

    ``forward(frame)`` hands it a frame of the writer's pipe protocol (rig/log/writer.py)
    without ever waiting: what the pipe cannot take waits in memory up to
    ``max_pending`` bytes, beyond that a message batch is dropped for the live view
    (counted; a channel declaration is never dropped). ``close()`` ends its input and
    returns its summary (clients, messages sent and dropped per client, the stop
    request). A bind that fails, or a process that does not start, is a UserError."""

    def __init__(self, options: LiveOptions, stop: StopFlag, replay: str | None = None,
                 start_timeout: float = 30.0, max_pending: int = 8 << 20):
        self.options = options
        self.max_pending = int(max_pending)
        self.dropped_batches = 0
        self.dropped_messages = 0
        self._pending = bytearray()
        self._closed = False
        args = [str(stop.fd), options.to_json()] + (["--replay", str(replay)] if replay else [])
        self._proc, self._fd, self._replies = spawn("rig.log.liveserver", args, (stop.fd,))
        os.set_blocking(self._fd, False)
        reply = wait_reply(self._replies, ("ready", "error"), start_timeout + options.wait_s)
        self._closed = reply is None or reply[0] != "ready"
        started(reply, self._fd, self._reap, lambda: (
            f"--live {options.address}: the live view's process did not start (exit code "
            f"{self._proc.poll()})"))
        self.info = reply[1]                     # {"url", "port", "host"}

    def forward(self, frame: bytes, messages: int = 0, droppable: bool = True) -> None:
        """One frame (a message of the writer's protocol, rig/log/wire.py) for the live view, after
        one byte that says whether it is a message batch (b"m": the live process skips it
        unread while nobody watches) or anything else (b"c")."""
        if self._closed:
            return
        if droppable and len(self._pending) > self.max_pending:
            self.dropped_batches += 1
            self.dropped_messages += messages
            return
        self._pending += _HDR.pack(len(frame) + 1)
        self._pending += b"m" if droppable else b"c"
        self._pending += frame
        self.pump()

    def send(self, obj) -> None:
        """A control message (replay: ("start", ...)), never dropped."""
        self.forward(wire.frame(obj), droppable=False)

    @property
    def pending(self) -> int:
        """Bytes waiting for the live process to take them."""
        return len(self._pending)

    def pump(self) -> None:
        p = self._pending
        while p:
            try:
                n = os.write(self._fd, p)
            except BlockingIOError:
                return
            except OSError:                      # the live process is gone
                p.clear()
                self._closed = True
                return
            del p[:n]

    def close(self, timeout: float = 5.0) -> dict:
        """End the live process's input (the rest of what is pending goes first, for at
        most ``timeout``) and return its summary."""
        if not self._closed:
            end = time.monotonic() + timeout
            while self._pending and time.monotonic() < end:
                self.pump()
                if self._pending:
                    select.select([], [self._fd], [], 0.05)
            self._closed = True
            os.close(self._fd)
        reply = wait_reply(self._replies, ("done",), timeout)
        self._reap(timeout)
        summary = dict(reply[1]) if reply else {"url": self.info.get("url"), "clients": [],
                                                "problem": "the live process did not report"}
        summary["dropped_before_server"] = self.dropped_messages
        self._replies.close()
        return summary

    def _reap(self, timeout: float) -> None:
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5.0)


def wait_reply(conn: Connection, kinds, timeout: float, seen=None):
    """The next message on ``conn`` whose kind (its first item) is one of ``kinds``, within
    ``timeout`` s; None when none comes (or the other side is gone). Every message read
    is shown to ``seen`` first."""
    end = time.monotonic() + timeout
    while True:
        left = end - time.monotonic()
        if left <= 0 or not conn.poll(left):
            return None
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return None
        if seen is not None:
            seen(msg)
        if msg[0] in kinds:
            return msg


def started(reply, fd: int, reap, why) -> None:
    """A child's first reply was ("ready", ...); else its input is closed, it is reaped,
    and its one line ("error", text), or ``why()``, is raised as a UserError."""
    if reply is not None and reply[0] == "ready":
        return
    os.close(fd)
    reap(5.0)
    raise UserError(reply[1] if reply else why())


def spawn(module: str, args: list[str], fds=()) -> tuple[subprocess.Popen, int, Connection]:
    """``python -m module IN_FD REPLY_FD *args`` in a session of its own (a fresh
    interpreter importing this tree's rig; Ctrl-C at the terminal does not reach it), with
    ``fds`` passed on: (the process, the fd to write its input to (a 1 MiB pipe where the
    system allows), the Connection its replies come on)."""
    import fcntl
    r, w = os.pipe()
    rr, rw = os.pipe()
    try:
        proc = subprocess.Popen([sys.executable, "-m", module, str(r), str(rw), *args],
                                pass_fds=(r, rw, *fds), env=child_env(),
                                stdin=subprocess.DEVNULL, start_new_session=True)
    except BaseException:
        for fd in (w, rr):
            os.close(fd)
        raise
    finally:
        os.close(r)
        os.close(rw)
    try:
        fcntl.fcntl(w, F_SETPIPE_SZ, 1 << 20)
    except OSError:
        pass
    return proc, w, Connection(rr, writable=False)

