"""Per-client queues in front of the Foxglove SDK's WebSocket server.

Why: the SDK (foxglove-sdk 0.30) keeps a bounded queue per client and drops its oldest
messages for a slow client, but it counts nothing the program can read (one log line per
30 s at most). The live view must say how many messages each client lost. So the SDK's
server listens on a loopback port of its own, and this proxy owns the operator's
address: each client's connection is relayed to the SDK through a connection of its
own, and the proxy reads the SDK's side as fast as it comes (the SDK's queue never
fills) into a queue per client of at most ``limit`` message-data frames. When a
client does not take them, the oldest message-data frame is dropped and counted; every
other frame (server info, advertisements, service responses) is kept, in order.

WebSocket framing (RFC 6455) is read, not rewritten: frames go on byte for byte. The
client's handshake loses its Sec-WebSocket-Extensions header (no per-message
compression is agreed), so each message is one frame that can be dropped on its own.

The proxy also sees who asks for a stop: a service call (foxglove.sdk.v1 / the
foxglove.websocket.v1 message layout: opcode 0x02, service id, call id, encoding,
payload) to the service named ``stop_service`` calls ``on_stop(peer, payload)`` before
it is passed on, with the client's address; the SDK's handler answers the call.
"""
from __future__ import annotations

import asyncio
import errno
import json
import socket
import threading
import time
from collections import deque

__all__ = ["ClientQueueProxy", "listen_socket"]

HANDSHAKE_LIMIT = 64 * 1024
SNDBUF = 128 * 1024             # per client socket: a client that does not read is seen soon
WRITE_HIGH = 64 * 1024          # bytes buffered by asyncio before the queue takes over
INSPECT_LIMIT = 64 * 1024       # client frames larger than this are passed on unread
DRAIN_S = 2.0                   # s a connection may take to send its last frames at the end


def listen_socket(host: str, port: int, option: str = "--live") -> socket.socket:
    """A listening TCP socket on host:port; OSError with a one-line reason otherwise."""
    where = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise OSError(f"{option} {where}: cannot resolve {host!r} ({exc.strerror})") from None
    family, stype, proto, _, addr = infos[0]
    s = socket.socket(family, stype, proto)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
        s.listen(16)
    except OSError as exc:
        s.close()
        why = {errno.EADDRINUSE: f"port {port} is in use (another live view or Foxglove "
                                 f"bridge?): give another with {option}=HOST:PORT",
               errno.EADDRNOTAVAIL: f"{host} is not an address of this machine",
               errno.EACCES: f"permission denied (ports below 1024 need privileges)"}.get(
                   exc.errno, exc.strerror or str(exc))
        raise OSError(f"{option} {where}: cannot listen: {why}") from None
    s.setblocking(False)
    return s


class TooSlow(Exception):
    """A client that has not taken CONTROL_LIMIT frames other than message data."""


CONTROL_LIMIT = 4096


class _Queue:
    """One client's outgoing frames; at most ``limit`` message-data frames (the oldest
    dropped) and CONTROL_LIMIT others (beyond: the client is disconnected, as the SDK
    does with a client whose control queue is full)."""
    __slots__ = ("q", "n_data", "limit", "dropped", "sent", "ready")

    def __init__(self, limit: int):
        self.q: deque = deque()
        self.n_data = 0
        self.limit = max(1, int(limit))
        self.dropped = 0
        self.sent = 0
        self.ready = asyncio.Event()

    def push(self, raw: bytes, data: bool) -> None:
        if data:
            if self.n_data >= self.limit:
                for i, (d, _) in enumerate(self.q):     # the oldest message-data frame
                    if d:
                        del self.q[i]
                        self.n_data -= 1
                        self.dropped += 1
                        break
            self.n_data += 1
        elif len(self.q) - self.n_data >= CONTROL_LIMIT:
            raise TooSlow
        self.q.append((data, raw))
        self.ready.set()

    def pop(self) -> bytes | None:
        if not self.q:
            self.ready.clear()
            return None
        data, raw = self.q.popleft()
        if data:
            self.n_data -= 1
            self.sent += 1
        return raw


async def _frame(reader: asyncio.StreamReader):
    """One WebSocket frame: (opcode, fin, payload, raw bytes); a client's (masked) payload
    is unmasked, or None when larger than INSPECT_LIMIT."""
    head = await reader.readexactly(2)
    n = head[1] & 0x7F
    ext = b""
    if n == 126:
        ext = await reader.readexactly(2)
        n = int.from_bytes(ext, "big")
    elif n == 127:
        ext = await reader.readexactly(8)
        n = int.from_bytes(ext, "big")
    mask = await reader.readexactly(4) if head[1] & 0x80 else b""
    body = await reader.readexactly(n)
    payload = body if not mask else None
    if mask and n <= INSPECT_LIMIT:           # a client's frame: unmasked to be read
        key = (mask * (n // 4 + 1))[:n]
        payload = (int.from_bytes(body, "little") ^ int.from_bytes(key, "little")
                   ).to_bytes(n, "little")
    return head[0] & 0x0F, bool(head[0] & 0x80), payload, head + ext + mask + body


def _strip_extensions(head: bytes) -> bytes:
    lines = head.split(b"\r\n")
    keep = [ln for ln in lines if not ln.lower().startswith(b"sec-websocket-extensions:")]
    return b"\r\n".join(keep)


class _Client:
    def __init__(self, peer: str, limit: int):
        self.peer = peer
        self.queue = _Queue(limit)
        self.t0 = time.monotonic()
        self.t1: float | None = None
        self.left = False                # the client ended the connection before the view did

    def summary(self) -> dict:
        end = self.t1 if self.t1 is not None else time.monotonic()
        return {"peer": self.peer, "sent": self.queue.sent, "dropped": self.queue.dropped,
                "connected_s": round(end - self.t0, 3), "left": self.left}


class ClientQueueProxy:
    """Relay clients on ``sock`` (listen_socket) to the SDK's server at 127.0.0.1:
    ``upstream_port``, with a queue of ``limit`` message-data frames per client."""

    def __init__(self, sock: socket.socket, upstream_port: int, limit: int,
                 stop_service: str | None = None, on_stop=None):
        self.sock = sock
        self.port = sock.getsockname()[1]
        self.upstream_port = upstream_port
        self.limit = limit
        self.stop_service = stop_service
        self.on_stop = on_stop
        self._stop_id: int | None = None            # the stop service's id (advertised)
        self._closing = False
        self.last_frame = time.monotonic()          # when the SDK's side last sent a frame
        self.clients: list[_Client] = []
        self.connected = threading.Event()          # set once a client's handshake is done
        self.subscribed = threading.Event()         # set once a client asked to subscribe
        self._loop = asyncio.new_event_loop()
        self._tasks: set = set()
        self._thread = threading.Thread(target=self._run, name="live-proxy", daemon=True)
        self._started = threading.Event()

    def start(self) -> None:
        self._thread.start()
        self._started.wait(10.0)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)

        async def serve():
            self._server = await asyncio.start_server(self._handle, sock=self.sock,
                                                      limit=HANDSHAKE_LIMIT)
            self._started.set()
        self._loop.run_until_complete(serve())
        self._loop.run_forever()

    def summary(self) -> list[dict]:
        return [c.summary() for c in list(self.clients)]

    def ending(self, quiet_s: float = 0.2, timeout: float = 2.0) -> None:
        """The view is ending: wait until the SDK's side has sent nothing for ``quiet_s``
        (what was logged last has reached the queues; at most ``timeout``), then a client
        whose connection ends did not leave on its own (the SDK's server stops next)."""
        end = time.monotonic() + timeout
        while self.clients and time.monotonic() < end:
            idle = time.monotonic() - self.last_frame
            if idle >= quiet_s:
                break
            time.sleep(quiet_s - idle)
        self._closing = True

    def close(self, timeout: float = 5.0) -> None:
        """Stop accepting; give each connection DRAIN_S to send what it has (the SDK's
        server is stopped first, so its close frames are the last), then end them."""
        self._closing = True
        if not self._thread.is_alive():
            return

        async def shut():
            self._server.close()
            tasks = list(self._tasks)
            if tasks:
                await asyncio.wait(tasks, timeout=DRAIN_S)
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        fut = asyncio.run_coroutine_threadsafe(shut(), self._loop)
        try:
            fut.result(timeout)
        except Exception:  # noqa: BLE001 - closing anyway
            pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout)

    # -- one client ---------------------------------------------------------------------
    async def _handle(self, reader, writer) -> None:
        task = asyncio.current_task()
        self._tasks.add(task)
        peer = writer.get_extra_info("peername")
        peer = f"[{peer[0]}]:{peer[1]}" if ":" in peer[0] else f"{peer[0]}:{peer[1]}"
        up_w = None
        client = None
        try:
            sock = writer.get_extra_info("socket")
            if sock is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
            writer.transport.set_write_buffer_limits(high=WRITE_HIGH)
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10.0)
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.upstream_port,
                                                       limit=HANDSHAKE_LIMIT)
            up_w.write(_strip_extensions(head))
            resp = await asyncio.wait_for(up_r.readuntil(b"\r\n\r\n"), 10.0)
            writer.write(resp)
            await writer.drain()
            if b" 101 " not in resp.split(b"\r\n", 1)[0] + b" ":
                return
            client = _Client(peer, self.limit)
            self.clients.append(client)
            self.connected.set()
            up, down, send = jobs = [
                asyncio.ensure_future(self._upward(reader, up_w, peer)),
                asyncio.ensure_future(self._downward(up_r, client.queue)),
                asyncio.ensure_future(self._send(writer, client.queue))]
            try:
                await asyncio.wait(jobs, return_when=asyncio.FIRST_COMPLETED)
                if down.done() and not send.done():   # the server closed: what it sent
                    await asyncio.wait([send], timeout=DRAIN_S)   # goes first
            finally:
                for j in jobs:
                    j.cancel()
                await asyncio.gather(*jobs, return_exceptions=True)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError,
                asyncio.TimeoutError, asyncio.CancelledError, TooSlow):
            pass
        finally:
            if client is not None:
                client.t1 = time.monotonic()
                client.left = not self._closing
            for w in (writer, up_w):
                if w is not None:
                    try:
                        w.close()
                    except Exception:  # noqa: BLE001 - already gone
                        pass
            self._tasks.discard(task)

    async def _upward(self, reader, up_w, peer: str) -> None:
        """Client -> SDK: every frame passed on as it came; a stop call is reported first."""
        while True:
            op, fin, payload, raw = await _frame(reader)
            if (op == 2 and payload and payload[0] == 0x02 and len(payload) >= 13
                    and self.on_stop is not None and self._stop_id is not None
                    and int.from_bytes(payload[1:5], "little") == self._stop_id):
                enc_len = int.from_bytes(payload[9:13], "little")
                self.on_stop(peer, payload[13 + enc_len:])
            up_w.write(raw)
            await up_w.drain()
            if op == 1 and payload and b'"subscribe"' in payload:
                self.subscribed.set()

    async def _downward(self, up_r, queue: _Queue) -> None:
        """SDK -> the client's queue, as fast as the SDK sends; its end ends the queue."""
        while True:
            try:
                op, fin, payload, raw = await _frame(up_r)
            except (asyncio.IncompleteReadError, OSError):
                queue.push(b"", False)              # the end: the sender stops there
                return
            self.last_frame = time.monotonic()
            data = op == 2 and fin and payload is not None and payload[:1] == b"\x01"
            if (op == 1 and payload is not None and self.stop_service is not None
                    and b"advertiseServices" in payload):
                self._learn_services(payload)
            queue.push(raw, data)

    def _learn_services(self, payload: bytes) -> None:
        try:
            msg = json.loads(payload)
            for s in msg.get("services", []):
                if s.get("name") == self.stop_service:
                    self._stop_id = int(s["id"])
        except (ValueError, TypeError, KeyError, AttributeError):
            pass

    @staticmethod
    async def _send(writer, queue: _Queue) -> None:
        while True:
            raw = queue.pop()
            if raw is None:
                await queue.ready.wait()
                continue
            if not raw:                              # the server's side has ended
                return
            writer.write(raw)
            await writer.drain()
