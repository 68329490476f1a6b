"""The device layer: one Endpoint per side of the bus, chosen by DBC node names.

The rig is ``Endpoint.rig(cfg)`` (node RIG: receives the device frames, sends the
commands and the heartbeat); the simulator node is ``Endpoint.devices(cfg)`` (every
device node: receives the commands, sends the feedback). Both share this code, so the
simulated rig and the hardware speak exactly the same protocol.

Receiving (``ingest``): each frame is checked (length, checksum, signal ranges), its
alive counter judged (the previous value + 1 mod 16 is expected; a repeat is refused as
stale data, a skip is counted as lost frames and accepted), then decoded straight into
``values`` (the shared Measurements / Commands keys) and stamped with the loop time
``now``. Wrapping angles (GenSigWrap) are unwrapped, so theta_d and friends are
continuous as in the plant. Nothing a frame carries can make ``ingest`` raise: every
refusal is counted by reason and kept as an event naming the frame.

Sending (``encode``): the frames due on this loop cycle, by cycle count (a 200 Hz frame
goes every 5th 1 ms cycle, on its phase from CanConfig.schedule), so lockstep runs are
deterministic. The e-stop frame (IfActive) goes at once when its value becomes true,
every period while it stays true and once more when it clears.

Ages: ``age(name, now)`` is the time since the last accepted frame (inf before the
first); ``stale(now)`` lists the frames older than their rig.yaml ``stale_ms``.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Iterable, Mapping

import can

from rig.can.codec import CHECKSUM, COUNTER, LENGTH, RANGE, REASONS
from rig.can.config import CanConfig

__all__ = ["Endpoint", "REJECT_REASONS", "new_message"]

REJECT_REASONS = ("length", "checksum", "counter", "decode")
_COUNTER = COUNTER
_REASON_NAME = {**REASONS, _COUNTER: "counter"}
_INF = math.inf
_EPS = 1e-9   # s: float loop clocks (k * dt) must not make a frame stale a cycle early


class _Wrap:
    """Unwrapping state of one wrapping signal (nearest turn to the previous value)."""
    __slots__ = ("key", "span", "half", "last", "offset")

    def __init__(self, key: str, span: float):
        self.key, self.span, self.half = key, span, span / 2
        self.last, self.offset = 0.0, 0.0


class _Rx:
    __slots__ = ("codec", "name", "take", "expect", "time", "stamp", "limit",
                 "wraps", "accepted", "rejected", "lost")

    def __init__(self, codec, limit: float):
        self.codec, self.name = codec, codec.name
        self.take = codec.take      # check, counter, decode in one compiled call
        self.expect = -1            # next alive counter; -1 = not synchronised yet
        self.time = -_INF           # loop time of the last accepted frame
        self.stamp = 0.0            # its bus timestamp (interface clock)
        self.limit = limit          # stale after this age [s]; 0 = not checked
        self.wraps = tuple(_Wrap(s.name, s.span) for s in codec.signals if s.wrap)
        self.accepted = self.lost = 0
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)


class _Tx:
    __slots__ = ("codec", "name", "encode", "frame_id", "period", "phase", "counter",
                 "if_active", "active", "next", "failing", "sent")

    def __init__(self, codec, period: int, phase: int):
        self.codec, self.name, self.encode = codec, codec.name, codec._encode
        self.frame_id = codec.frame_id
        self.period, self.phase, self.counter = period, phase, 0
        self.if_active = codec.send_type == "IfActive"
        self.active, self.next = False, 0
        self.failing = False
        self.sent = 0


class Endpoint:
    """One side of the protocol: decode what ``nodes`` receive, encode what they send."""

    def __init__(self, config: CanConfig, nodes: Iterable[str], dt: float = 1e-3):
        db = config.db
        self.nodes = tuple(nodes)
        unknown = [n for n in self.nodes if n not in db.nodes]
        if unknown:
            raise ValueError(f"unknown DBC node {unknown[0]!r} (nodes: {', '.join(db.nodes)})")
        self.config, self.dt = config, dt
        schedule = config.schedule(dt)
        self.rx_frames = tuple(f.name for f in db.received_by(self.nodes))
        self.tx_frames = tuple(f.name for f in db.sent_by(self.nodes))
        self.tx_ids = frozenset(db.frame(n).frame_id for n in self.tx_frames)
        self._rx: dict[int, _Rx] = {}
        self.values: dict = {}
        for name in self.rx_frames:
            codec = db.frame(name)
            self._rx[codec.frame_id] = _Rx(codec, config.timing[name].stale_s)
            for s in codec.signals:
                self.values[s.name] = False if s.is_bool else (0 if s.is_int else 0.0)
        self._rx_list = tuple(self._rx.values())
        self._rx_by_name = {st.name: st for st in self._rx_list}
        self._tx = tuple(_Tx(db.frame(n), *schedule[n]) for n in self.tx_frames)
        self._hyper, self._due = _due_table(self._tx)
        self._known_ids = frozenset(db.by_id)
        self.rx_time: dict[str, float] = dict.fromkeys(self.rx_frames, -_INF)
        self.rx_stamp: dict[str, float] = dict.fromkeys(self.rx_frames, 0.0)
        self.cycle = 0
        self.stats = {"accepted": 0, **dict.fromkeys(REJECT_REASONS, 0), "unknown_id": 0,
                      "ignored": 0, "counter_skip": 0, "lost": 0, "error_frames": 0,
                      "sent": 0, "encode_errors": 0}
        self._events: deque = deque(maxlen=128)

    @classmethod
    def rig(cls, config: CanConfig, dt: float = 1e-3) -> "Endpoint":
        """The controller's side (node RIG)."""
        return cls(config, (config.db.controller,), dt)

    @classmethod
    def devices(cls, config: CanConfig, dt: float = 1e-3,
                nodes: Iterable[str] | None = None) -> "Endpoint":
        """The simulator's side: every device node (or the ``nodes`` it plays)."""
        return cls(config, config.db.device_nodes if nodes is None else nodes, dt)

    def __repr__(self) -> str:
        return f"Endpoint({'+'.join(self.nodes)}: rx {len(self.rx_frames)}, tx {len(self.tx_frames)})"

    # -- receive ----------------------------------------------------------------------
    def ingest(self, frames: Iterable[can.Message], now: float) -> int:
        """Check, judge and decode ``frames`` into ``values``; returns how many were taken.
        Never raises: a bad frame is counted by reason and logged as an event."""
        rx_get, values = self._rx.get, self.values
        rx_time, rx_stamp = self.rx_time, self.rx_stamp
        taken = 0
        for msg in frames:
            try:
                st = rx_get(msg.arbitration_id)
                if st is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                    self._other(msg, now)
                    continue
                e = st.expect
                c = st.take(msg.data, values, e)     # decoded into values when c >= 0
                if c < 0:
                    self._reject(st, c, msg.data, now, (e - 1) & 15 if c == _COUNTER else None)
                    continue
                if c != e and e >= 0:
                    self._skip(st, (c - e) & 15, c, now)
                st.expect = (c + 1) & 15
                if st.wraps:
                    self._unwrap(st, e < 0)
                st.time = rx_time[st.name] = now
                st.stamp = rx_stamp[st.name] = msg.timestamp
                st.accepted += 1
                taken += 1
            except Exception as exc:  # never out of the receive path
                self.stats["decode"] += 1
                self._events.append((now, None, "error", repr(exc), None))
        self.stats["accepted"] += taken
        return taken

    def _skip(self, st: _Rx, lost: int, counter: int, now: float) -> None:
        """An alive counter jumped: frames were lost on the way (the frame is taken)."""
        st.lost += lost
        self.stats["counter_skip"] += 1
        self.stats["lost"] += lost
        self._events.append((now, st.codec, "skip", lost, counter))

    def _unwrap(self, st: _Rx, first: bool) -> None:
        """Wrapping angles continued from their previous value (nearest turn)."""
        values = self.values
        for w in st.wraps:
            v = values[w.key]
            if first:
                w.offset = 0.0
            else:
                d = v - w.last
                if d > w.half:
                    w.offset -= w.span
                elif d < -w.half:
                    w.offset += w.span
            w.last = v
            values[w.key] = v + w.offset

    def _reject(self, st: _Rx, code: int, data, now: float, counter: int | None = None) -> None:
        reason = _REASON_NAME.get(code, "decode")
        st.rejected[reason] += 1
        self.stats[reason] += 1
        self._events.append((now, st.codec, reason, bytes(data), counter))

    def _other(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            self.stats["error_frames"] += 1
            what = "error"
        elif msg.is_extended_id or msg.arbitration_id not in self._known_ids:
            self.stats["unknown_id"] += 1
            what = "unknown"
        elif msg.is_remote_frame and msg.arbitration_id in self._rx:
            st = self._rx[msg.arbitration_id]
            self._reject(st, LENGTH, b"", now)
            return
        else:
            self.stats["ignored"] += 1   # a DBC frame this side does not receive
            what = "ignored"
        self._events.append((now, None, what, msg.arbitration_id,
                             (msg.is_extended_id, len(msg.data))))

    # -- ages -------------------------------------------------------------------------
    def age(self, name: str, now: float) -> float:
        """Seconds since the last accepted ``name`` frame (inf before the first)."""
        return now - self._rx_by_name[name].time

    def limit(self, name: str) -> float:
        """The staleness limit of an rx frame [s] (0 = not checked)."""
        return self._rx_by_name[name].limit

    def stale(self, now: float) -> list[str]:
        """The rx frames older than their limit (frames never received included); with
        ``now`` = cycle x dt, a 5 ms limit at 1 kHz is exceeded on the 6th cycle without a
        frame."""
        return [st.name for st in self._rx_list
                if st.limit and now - st.time > st.limit + _EPS]

    def frame_stats(self) -> dict[str, dict]:
        """Per rx frame: accepted, lost (counter skips) and rejected counts by reason."""
        return {st.name: {"accepted": st.accepted, "lost": st.lost, **st.rejected}
                for st in self._rx_list}

    # -- send -------------------------------------------------------------------------
    def encode(self, values: Mapping, cycle: int | None = None, now: float = 0.0
               ) -> list[can.Message]:
        """The frames due on loop cycle ``cycle`` (default: the one after the last call)
        with ``values``; a frame whose value is missing or NaN is not sent (counted, and
        logged once per run of failures): the device's watchdog then takes torque off."""
        if cycle is None:
            cycle = self.cycle
        self.cycle = cycle + 1
        out: list[can.Message] = []
        due = (self._due[cycle % self._hyper] if self._due is not None else
               [tx for tx in self._tx if tx.if_active or cycle % tx.period == tx.phase])
        for tx in due:
            if tx.if_active:
                frame_values = self._if_active(tx, values, cycle)
                if frame_values is None:
                    continue
            else:
                frame_values = values
            try:
                data = tx.encode(frame_values, tx.counter)
            except Exception:
                self._encode_failed(tx, frame_values, now)
                continue
            tx.failing = False
            tx.counter = (tx.counter + 1) & 15
            tx.sent += 1
            out.append(new_message(now, tx.frame_id, data))
        self.stats["sent"] += len(out)
        return out

    @staticmethod
    def _if_active(tx: _Tx, values: Mapping, cycle: int) -> dict | None:
        """An IfActive frame (e-stop): its values when it goes on this cycle, else None.
        It goes when a value becomes true, every period while one stays true, and once
        more when they clear."""
        active = False
        for key in tx.codec.keys:
            if values.get(key):
                active = True
                break
        send = (not tx.active or cycle >= tx.next) if active else tx.active
        tx.active = active
        if not send:
            return None
        if active:
            tx.next = cycle + tx.period
        return {k: values.get(k, 0) for k in tx.codec.keys}

    def _encode_failed(self, tx: _Tx, frame_values: Mapping, now: float) -> None:
        self.stats["encode_errors"] += 1
        if not tx.failing:
            tx.failing = True
            self._events.append((now, tx.codec, "encode",
                                 tx.codec._explain_encode(frame_values), None))

    def encode_now(self, values: Mapping, now: float = 0.0) -> list[can.Message]:
        """Every cyclic frame at once, whatever its schedule: the last word of a run
        (torques zero, amplifiers disabled) must reach every device now, not at the
        frame's next slot."""
        out: list[can.Message] = []
        for tx in self._tx:
            if tx.if_active:
                continue
            try:
                data = tx.encode(values, tx.counter)
            except Exception:
                self.stats["encode_errors"] += 1
                continue
            tx.counter = (tx.counter + 1) & 15
            tx.sent += 1
            out.append(new_message(now, tx.frame_id, data))
        self.stats["sent"] += len(out)
        return out

    # -- events -----------------------------------------------------------------------
    def events(self) -> list[str]:
        """What went wrong since the last call, one line each, naming the frame."""
        if not self._events:
            return []
        out = []
        for now, codec, what, a, b in self._events:
            out.append(f"t={now:.6f} {_describe(codec, what, a, b)}")
        self._events.clear()
        return out


_MAX_HYPER = 1000   # cycles: a longer schedule period is judged frame by frame instead
_new_message = object.__new__


def _due_table(txs: tuple) -> tuple[int, tuple | None]:
    """(hyperperiod H, per ``cycle % H`` the tx frames to consider, in DBC order): the
    cyclic frames whose slot it is and every IfActive frame. (1, None) when H would
    exceed _MAX_HYPER cycles."""
    hyper = 1
    for tx in txs:
        if not tx.if_active:
            hyper = math.lcm(hyper, tx.period)
    if hyper > _MAX_HYPER:
        return 1, None
    return hyper, tuple(tuple(tx for tx in txs if tx.if_active or k % tx.period == tx.phase)
                        for k in range(hyper))


def new_message(now: float, frame_id: int, data: bytearray) -> can.Message:
    """What ``can.Message(timestamp=now, arbitration_id=frame_id, is_extended_id=False,
    data=data, check=False)`` builds, field by field (the keyword constructor is most of
    the cost of sending a frame on the lockstep bus). ``data``: the fresh bytearray of a
    compiled encoder, which the frame keeps (no copy)."""
    m = _new_message(can.Message)
    m.timestamp = now
    m.arbitration_id = frame_id
    m.is_extended_id = m.is_remote_frame = m.is_error_frame = m.is_fd = False
    m.bitrate_switch = m.error_state_indicator = False
    m.channel = None
    m.is_rx = True
    m.data = data
    m.dlc = len(data)
    return m


def _describe(codec, what: str, a, b) -> str:
    if what in ("length", "checksum", "decode"):
        code = {"length": LENGTH, "checksum": CHECKSUM, "decode": RANGE}[what]
        return f"rejected {codec.explain(a, code)}"
    if what == "counter":
        return f"rejected {codec.label}: alive counter {b} repeated (stale data)"
    if what == "skip":
        return f"{codec.label}: alive counter jumped to {b}, {a} frame(s) lost"
    if what == "encode":
        return f"not sent: {a}"
    if what == "error":
        return f"receive error: {a}"
    ext, dlc = b
    kind = "extended" if ext else "standard"
    if what == "unknown":
        return f"unknown frame ID 0x{a:X} ({kind}, {dlc} bytes)"
    if what == "ignored":
        return f"frame 0x{a:03X} is not one this node receives (own echo or another node's)"
    return f"error frame 0x{a:X}"
