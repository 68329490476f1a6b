"""The live view's process: the Foxglove SDK's WebSocket server, fed with the run.

Started (rig/log/live.py, LiveProcess) as

    python -m rig.log.liveserver FEED_FD REPLY_FD STOP_FD OPTIONS_JSON [--replay LOG]

by the log writer, which forwards it the frames of its own pipe protocol (channel
declarations and message batches, rig/log/writer.py; each after one byte, b"m" for a
message batch, skipped unread while no client is connected), or by ``rig replay --bus``, which
sends ("start", start_ns, first_log_time_ns, speed) when its first frame goes and this
process then reads LOG itself, each message due at the same deadline as the replay's
frames. It serves:

- each chosen topic of the log as a channel with the log's topic, schema name and JSON
  schema, its messages the log's (the same JSON, at the rig's log time), decimated
  (rig/log/decimate.py) with ``<topic>/minmax`` beside;
- the service ``/rig/stop`` (JSON; request {"reason": text}, optional): a stop request,
  the one thing a client can ask. It reaches the rig through the StopFlag, naming the
  client's address.

Clients connect through the per-client queues of rig/log/liveproxy.py. At the end of its
input it replies ("done", summary): the address, each client's messages sent and
dropped, the messages served per topic, the stop request.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time

from rig.log import wire
from rig.log.decimate import MINMAX_SUFFIX, ChannelDecimator, decimated, minmax_fields
from rig.log.live import STOP_SERVICE, LiveOptions, StopFlag, is_loopback
from rig.log.liveproxy import ClientQueueProxy, listen_socket
from rig.log.schema import (CAN_SCHEMA_NAME, Field, fields_of_schema, formatter,
                            json_schema)

__all__ = ["LiveServer", "main"]

MINMAX_DIGITS = 10      # significant digits of the extremes (%.10g formats 2x faster than 14)
NICE = 10               # the live view yields the CPU to the rig and the log writer
SUBSCRIBE_WAIT_S = 5.0  # s a client that connected during --live-wait has to subscribe
STOP_REQUEST_SCHEMA = {"title": "rig.StopRequest", "type": "object",
                       "properties": {"reason": {"type": "string",
                                                 "description": "why (optional, logged)"}}}
STOP_RESPONSE_SCHEMA = {"title": "rig.StopResponse", "type": "object",
                        "properties": {"ok": {"type": "boolean"},
                                       "message": {"type": "string"}}}


def served(topic: str, schema_name: str, topics) -> bool:
    """Is ``topic`` served: an event topic always; else the chosen ones (None: every topic
    but the raw CAN frames; "all" among them: every one)."""
    if topic.endswith("/events"):
        return True
    if topics is None:
        return schema_name != CAN_SCHEMA_NAME
    return "all" in topics or topic in topics


class _Out:
    """One served channel: its SDK channel, its decimator, its /minmax companion."""
    __slots__ = ("topic", "channel", "dec", "fmt", "mm_channel", "mm_fmt", "count")

    def __init__(self, topic, channel, dec, fmt, mm_channel, mm_fmt):
        self.topic, self.channel, self.dec, self.fmt = topic, channel, dec, fmt
        self.mm_channel, self.mm_fmt = mm_channel, mm_fmt
        self.count = 0

    def serve(self, outputs) -> None:
        for kind, t, v in outputs:
            if kind == "sample":
                self.channel.log(self.fmt(v), log_time=t)
                self.count += 1
            elif self.mm_channel is not None:
                self.mm_channel.log(self.mm_fmt(v), log_time=t)


class LiveServer:
    """The SDK's server on a loopback port of its own, the proxy on the operator's
    address (OSError with a one-line reason when it cannot listen there)."""

    def __init__(self, opts: LiveOptions, stop: StopFlag):
        import foxglove
        from foxglove import MessageSchema, Schema, Service, ServiceSchema
        from foxglove.websocket import Capability

        self.opts, self.stop = opts, stop
        self.stop_text: str | None = None
        sock = listen_socket(opts.host, opts.port)
        self._fg, self._Schema = foxglove, Schema
        self.ctx = foxglove.Context()

        def schema(d):
            return MessageSchema(encoding="json", schema=Schema(
                name=d["title"], encoding="jsonschema", data=json.dumps(d).encode()))
        service = Service(STOP_SERVICE, schema=ServiceSchema(
            "rig.Stop", request=schema(STOP_REQUEST_SCHEMA), response=schema(STOP_RESPONSE_SCHEMA)),
            handler=self._service)
        try:
            self.sdk = foxglove.start_server(
                name="empact-rig", host="127.0.0.1", port=0, context=self.ctx,
                capabilities=[Capability.Services], supported_encodings=["json"],
                services=[service], message_backlog_size=max(4 * opts.queue, 1024))
        except Exception as exc:  # noqa: BLE001 - the SDK's own failure, as one line
            sock.close()
            raise OSError(f"--live {opts.address}: the Foxglove server did not start: {exc}") from None
        self.proxy = ClientQueueProxy(sock, self.sdk.port, opts.queue, STOP_SERVICE,
                                      self._proxy_stop)
        self.proxy.start()
        host = opts.host
        shown = f"[{host}]" if ":" in host else host
        self.url = f"ws://{shown}:{self.proxy.port}"
        self.loopback = is_loopback(host)
        self.outs: dict[int, _Out | None] = {}
        self.by_topic: dict[str, _Out] = {}
        self._lists: list = []                       # by channel id: a served channel's rows
        self.unwatched = 0                           # batches skipped: no client connected

    # -- channels and messages --------------------------------------------------------
    def declare(self, cid: int, topic: str, fields: tuple[Field, ...], schema_name: str,
                digits: int = 14, metadata: dict | None = None, schema: bytes | None = None,
                fmt=None) -> None:
        """A channel of the run (the writer's declaration, or a replayed log's channel:
        ``schema`` its bytes, ``fmt`` its formatter)."""
        if not served(topic, schema_name, self.opts.topics):
            self.outs[cid] = None
            return
        data = schema if schema is not None else json_schema(schema_name, fields)
        ch = self._fg.Channel(topic, schema=self._Schema(name=schema_name, encoding="jsonschema",
                                                         data=data),
                              message_encoding="json", context=self.ctx,
                              metadata={str(k): str(v) for k, v in (metadata or {}).items()})
        dec = decimated(topic, schema_name)
        mm_ch = mm_fmt = None
        if dec:
            mm = minmax_fields(fields)
            mm_name = schema_name + ".minmax"
            mm_ch = self._fg.Channel(topic + MINMAX_SUFFIX, schema=self._Schema(
                name=mm_name, encoding="jsonschema", data=json_schema(mm_name, mm)),
                message_encoding="json", context=self.ctx)
            mm_fmt = formatter(mm, MINMAX_DIGITS)
        out = _Out(topic, ch, ChannelDecimator(fields, self.opts.rate_hz, every=not dec),
                   fmt or formatter(fields, digits), mm_ch, mm_fmt)
        self.outs[cid] = out
        self.by_topic[topic] = out
        while len(self._lists) <= cid:
            self._lists.append(None)
        self._lists[cid] = []

    def feed(self, batch) -> None:
        """A batch of (channel id, log time ns, values) in log order."""
        outs = self.outs
        lists = self._lists
        n = len(lists)
        for item in batch:
            cid = item[0]
            if cid < n:
                rows = lists[cid]
                if rows is not None:
                    rows.append(item)
        for cid, rows in enumerate(lists):
            if rows:
                out = outs[cid]
                out.serve(out.dec.add(rows))
                rows.clear()

    def watched(self) -> bool:
        """Is a client connected (else batches are skipped: the live view costs nothing
        while nobody watches; a client that connects gets the run from then on)."""
        return any(c.t1 is None for c in self.proxy.clients)

    def flush(self) -> None:
        for out in self.by_topic.values():
            out.serve(out.dec.flush())

    # -- the stop request ---------------------------------------------------------------
    def _request(self, origin: str) -> None:
        if self.stop.request(origin):
            self.stop_text = origin
            print(f"rig: {origin}", file=sys.stderr, flush=True)

    def _proxy_stop(self, peer: str, payload: bytes) -> None:
        reason = ""
        try:
            r = json.loads(payload).get("reason")
            if isinstance(r, str):
                reason = "".join(c if c.isprintable() else " " for c in r)[:200].strip()
        except (ValueError, AttributeError, UnicodeDecodeError, RecursionError):
            pass
        self._request(f"live view: stop requested by {peer} (service {STOP_SERVICE}"
                      + (f": {reason})" if reason else ")"))

    def _service(self, request) -> bytes:
        self._request(f"live view: stop requested by Foxglove client {request.client_id} "
                      f"(service {STOP_SERVICE})")
        return json.dumps({"ok": True, "message": "stop requested: the rig runs its safe "
                                                  "stop"}).encode()

    # -- the end ----------------------------------------------------------------------------
    def summary(self) -> dict:
        return {"url": self.url, "clients": self.proxy.summary(), "stop": self.stop_text,
                "served": {t: o.count for t, o in self.by_topic.items()},
                "rate_hz": self.opts.rate_hz, "batches_unwatched": self.unwatched,
                "cpu_s": round(time.process_time(), 3)}     # this process's CPU time

    def close(self) -> None:
        """Stop the SDK's server (its close frames go to the clients after all it sent),
        then the proxy (rig/log/liveproxy.py: a client gets DRAIN_S to take the rest)."""
        self.proxy.ending()
        try:
            self.sdk.stop()
        except Exception:  # noqa: BLE001 - stopping anyway
            pass
        self.proxy.close()


def _hold_for_client(server: LiveServer) -> None:
    """With --live-wait: the client that connected during the wait gets the run from its
    first message (its subscription is in before the first batch is served)."""
    proxy = server.proxy
    if server.opts.wait_s > 0 and proxy.connected.is_set() and not proxy.subscribed.is_set():
        if proxy.subscribed.wait(SUBSCRIBE_WAIT_S):
            time.sleep(0.1)                          # the SDK takes the subscription in


def _feed_writer(feed, server: LiveServer) -> None:
    """The writer's frames until it closes the pipe."""
    held = False
    while True:
        try:
            data = feed.recv_bytes()
        except (EOFError, OSError):
            break
        if data[:1] == b"m" and not server.watched():
            server.unwatched += 1                    # nobody to serve: not even decoded
            continue
        try:
            msg = wire.loads(memoryview(data)[1:])
        except Exception:  # noqa: BLE001 - a damaged frame: the next one
            continue
        if msg[0] == "m":
            if not held:
                _hold_for_client(server)
                held = True
            server.feed(msg[1])
        elif msg[0] == "c":
            _, cid, topic, fields, schema_name, digits, metadata = msg
            server.declare(cid, topic, tuple(Field(*f) for f in fields), schema_name,
                           digits, metadata)
    server.flush()


def _declare_log(server: LiveServer, path: str) -> dict:
    """The channels of a log to be replayed, declared before its first message: {topic:
    (channel id, field names)} of the served ones."""
    from rig.log.reader import LogReader
    scan = LogReader(path)
    for _ in scan.messages(topics=()):
        pass
    served_topics = {}
    for topic, sch in scan.topic_schemas.items():
        fields = fields_of_schema(sch.data)
        if fields is None or not served(topic, sch.name, server.opts.topics):
            continue
        cid = len(served_topics) + 1
        names = tuple(f.name for f in fields)
        server.declare(cid, topic, fields, sch.name, schema=sch.data,
                       fmt=lambda v, _n=names: json.dumps(dict(zip(_n, v)),
                                                          separators=(",", ":")).encode())
        served_topics[topic] = (cid, names)
    return served_topics


def _feed_replay(feed, server: LiveServer, path: str, topics: dict) -> None:
    """The log's messages, each served when the replay's frames of the same log time are
    due (start_ns + (t - t_first) / speed on CLOCK_MONOTONIC); a replay that ends (or is
    stopped) ends this too."""
    from rig.log.reader import LogReader
    try:
        start = wire.loads(memoryview(feed.recv_bytes())[1:])
    except (EOFError, OSError):
        return                                      # the replay ended before its first frame
    _, start_ns, t_first, speed = start
    inv = 1.0 / speed if speed > 0 else 0.0
    _hold_for_client(server)
    batch: list = []
    clock = time.monotonic_ns
    for topic, t, m in LogReader(path).messages(list(topics)):
        due = start_ns + round((t - t_first) * inv)
        if due > clock() + 10_000_000:              # later than 10 ms from now: serve, wait
            server.feed(batch)
            batch = []
            while due > clock():
                if feed.poll(min(0.05, (due - clock()) / 1e9)):
                    try:
                        feed.recv_bytes()
                    except (EOFError, OSError):
                        server.flush()
                        return                      # the replay is over (stopped)
        cid, names = topics[topic]
        batch.append((cid, t, tuple(m.get(n) for n in names)))
    server.feed(batch)
    server.flush()
    try:                                            # serve until the replay ends
        while True:
            feed.recv_bytes()
    except (EOFError, OSError):
        pass


def main(argv=None) -> int:
    from multiprocessing.connection import Connection
    argv = sys.argv[1:] if argv is None else argv
    feed_fd, reply_fd, stop_fd, opts = int(argv[0]), int(argv[1]), int(argv[2]), argv[3]
    replay = argv[argv.index("--replay") + 1] if "--replay" in argv else None
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the rig decides when the view ends
    try:
        os.nice(NICE)
    except OSError:
        pass
    feed = Connection(feed_fd, writable=False)
    reply = Connection(reply_fd, readable=False)
    options = LiveOptions.from_json(opts)
    stop = StopFlag.attach(stop_fd)
    try:
        server = LiveServer(options, stop)
    except OSError as exc:
        reply.send(("error", str(exc)))
        return 0
    except ImportError as exc:
        reply.send(("error", f"--live: the Foxglove SDK does not import ({exc}): "
                             f"pip install foxglove-sdk"))
        return 0
    replay_topics = _declare_log(server, replay) if replay is not None else None
    which = ("every topic but /can/rx, /can/tx" if options.topics is None
             else ", ".join(options.topics))
    print(f"rig: live view on {server.url} ({which}; decimated to {options.rate_hz:g} Hz "
          f"with <topic>/minmax; stop: service {STOP_SERVICE}); open it in Foxglove: Open "
          f"connection, Foxglove WebSocket, layout configs/foxglove/empact.json",
          file=sys.stderr, flush=True)
    if not server.loopback:
        print(f"rig: live view: warning: listening on {options.address}, not only this "
              f"machine: anyone who can reach it on TCP port {server.proxy.port} can watch "
              f"the run and request its stop", file=sys.stderr, flush=True)
    end = time.monotonic() + options.wait_s
    while not server.proxy.connected.is_set() and time.monotonic() < end:
        if feed.poll(0.1):                           # nothing comes before "ready": the
            server.close()                           # feeder has gone (Ctrl-C in the wait)
            return 0
    if options.wait_s > 0 and not server.proxy.connected.is_set():
        print(f"rig: live view: no client within {options.wait_s:g} s; starting",
              file=sys.stderr, flush=True)
    try:
        reply.send(("ready", {"url": server.url, "host": options.host,
                              "port": server.proxy.port}))
    except OSError:                                  # the feeder has gone
        server.close()
        return 0
    try:
        if replay is None:
            _feed_writer(feed, server)
        else:
            _feed_replay(feed, server, replay, replay_topics)
    finally:
        server.close()                               # the clients get the rest first
        summary = server.summary()
        try:
            reply.send(("done", summary))
        except OSError:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
