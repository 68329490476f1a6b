"""A small client of the live view, speaking Foxglove's WebSocket protocol.

    python3 -m rig.log.liveclient [HOST:PORT] [--topics T1,T2] [--wait S] [--json]

connects (retrying for up to ``--wait`` s while the server is not up yet), subscribes to
the chosen topics as they are advertised (default: all), counts what arrives until the
server closes the connection, and prints per topic the messages, their log-time span
and rate. For an operator's check of the live view without Foxglove, for the tests and
for ``rig bench live``.

The protocol (foxglove.websocket.v1; foxglove-sdk 0.30 names its version of it
foxglove.sdk.v1, the same messages): the server sends text frames {"op":
"serverInfo"}, {"op": "advertise", "channels": [{id, topic, encoding, schemaName,
schema}]}, {"op": "advertiseServices", ...}; the client sends {"op": "subscribe",
"subscriptions": [{id, channelId}]}; messages arrive as binary frames: 0x01, the
subscription id (u32 LE), the log time (u64 LE), the payload. A service call is the
binary frame 0x02, service id, call id, encoding length (u32 LE each), encoding,
payload; its response 0x03 with the same layout.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time

__all__ = ["LiveClient", "SUBPROTOCOLS", "main"]

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_MSG = struct.Struct("<BIQ")


class LiveClient:
    """``LiveClient("ws://127.0.0.1:8765", topics=None)``: connect, subscribe to ``topics``
    (None: every advertised one), keep what arrives in ``messages`` (topic, log time ns,
    payload bytes) when ``keep``, else counts only. ``run()`` reads until the server
    closes; ``start()`` does that on a thread."""

    def __init__(self, url: str, topics=None, keep: bool = True, wait_s: float = 10.0,
                 sock=None):
        from websockets.sync.client import connect
        self.url = url
        self.topics = None if topics is None else set(topics)
        self.keep = keep
        self.channels: dict[int, dict] = {}          # channel id -> its advertisement
        self.services: dict[str, int] = {}
        self.subscribed: dict[int, str] = {}         # subscription id -> topic
        self.messages: list[tuple[str, int, bytes]] = []
        self.counts: dict[str, list] = {}            # topic -> [n, first t, last t]
        self.responses: dict[int, bytes] = {}
        self.server_info: dict | None = None
        self.closed = threading.Event()
        self._sub_id = 0
        self._call_id = 0
        self._lock = threading.Lock()
        self._thread = None
        end = time.monotonic() + wait_s
        while True:
            try:
                # entered as a context manager would be (websockets >= 17.1 warns otherwise);
                # close() ends it
                self.ws = connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=5,
                                  max_size=None, sock=sock).__enter__()
                break
            except (OSError, TimeoutError):
                if sock is not None or time.monotonic() > end:
                    raise
                time.sleep(0.1)
        self.subprotocol = self.ws.subprotocol

    # -- reading -------------------------------------------------------------------------
    def run(self, until=None) -> None:
        """Read until the server closes (or ``until()`` is true after a frame)."""
        from websockets.exceptions import ConnectionClosed
        try:
            while not (until is not None and until()):
                self.handle(self.ws.recv())
        except ConnectionClosed:
            self.closed.set()

    def start(self) -> "LiveClient":
        self._thread = threading.Thread(target=self.run, name="live-client", daemon=True)
        self._thread.start()
        return self

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def handle(self, frame) -> None:
        if isinstance(frame, str):
            self._text(json.loads(frame))
            return
        op = frame[0]
        if op == 0x01:
            _, sid, t = _MSG.unpack_from(frame, 0)
            topic = self.subscribed.get(sid)
            if topic is None:
                return
            c = self.counts.get(topic)
            if c is None:
                self.counts[topic] = [1, t, t]
            else:
                c[0] += 1
                c[2] = t
            if self.keep:
                self.messages.append((topic, t, bytes(frame[_MSG.size:])))
        elif op == 0x03:
            _, call_id, n = struct.unpack_from("<III", frame, 1)
            self.responses[call_id] = bytes(frame[13 + n:])

    def _text(self, msg: dict) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            schemas = {s["id"]: s for s in msg.get("schemas", [])}    # the sdk.v1.1 form
            subs = []
            for ch in msg.get("channels", []):
                if "schemaId" in ch and ch["schemaId"] in schemas:
                    s = schemas[ch["schemaId"]]
                    ch = dict(ch, schemaName=s["name"], schema=s["data"],
                              schemaEncoding=s.get("encoding"))
                self.channels[ch["id"]] = ch
                if self.topics is None or ch["topic"] in self.topics:
                    with self._lock:
                        self._sub_id += 1
                        self.subscribed[self._sub_id] = ch["topic"]
                        subs.append({"id": self._sub_id, "channelId": ch["id"]})
            if subs:
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        elif op == "advertiseServices":
            for s in msg.get("services", []):
                self.services[s["name"]] = s["id"]

    # -- asking ----------------------------------------------------------------------------
    def call(self, service: str, request: dict) -> int:
        """Call an advertised service with a JSON request; returns the call id (the
        response lands in ``responses``)."""
        sid = self.services[service]
        with self._lock:
            self._call_id += 1
            call_id = self._call_id
        enc = b"json"
        self.ws.send(struct.pack("<BIII", 0x02, sid, call_id, len(enc)) + enc
                     + json.dumps(request).encode())
        return call_id

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            self.join(5.0)

    def report(self) -> dict:
        """Per topic: messages, first and last log time [s], rate [1/s of log time]."""
        out = {}
        for topic, (n, t0, t1) in sorted(self.counts.items()):
            span = (t1 - t0) / 1e9
            out[topic] = {"messages": n, "t_first_s": t0 / 1e9, "t_last_s": t1 / 1e9,
                          "rate_hz": round((n - 1) / span, 2) if n > 1 and span > 0 else None}
        return {"url": self.url, "subprotocol": self.subprotocol, "topics": out}


def main(argv=None) -> int:
    from rig.log.live import DEFAULT_ADDRESS, parse_address
    p = argparse.ArgumentParser(prog="python3 -m rig.log.liveclient",
                                description="Watch the live view without Foxglove: subscribe "
                                            "and count messages per topic")
    p.add_argument("address", nargs="?", default=DEFAULT_ADDRESS, metavar="HOST:PORT")
    p.add_argument("--topics", default=None, help="comma-separated topics (default: all)")
    p.add_argument("--wait", type=float, default=10.0, metavar="S",
                   help="retry connecting for up to S s (default 10)")
    p.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    args = p.parse_args(argv)
    try:
        host, port = parse_address(args.address, "address")
    except Exception as exc:  # noqa: BLE001 - a UserError: one line
        print(f"liveclient: {exc}", file=sys.stderr)
        return 2
    shown = f"[{host}]" if ":" in host else host
    topics = None if args.topics is None else [t for t in args.topics.split(",") if t]
    try:
        client = LiveClient(f"ws://{shown}:{port}", topics=topics, keep=False, wait_s=args.wait)
    except (OSError, TimeoutError) as exc:
        print(f"liveclient: cannot connect to ws://{shown}:{port}: {exc}", file=sys.stderr)
        return 1
    try:
        client.run()
    except KeyboardInterrupt:
        pass
    rep = client.report()
    if args.json:
        print(json.dumps(rep))
    else:
        print(f"{rep['url']} ({rep['subprotocol']}):")
        for topic, c in rep["topics"].items():
            print(f"  {topic:28} {c['messages']:8} messages, {c['t_first_s']:.3f}.."
                  f"{c['t_last_s']:.3f} s, {c['rate_hz']} Hz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
