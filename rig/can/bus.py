"""`--bus SPEC`: open the CAN transport, drain it without blocking, count what goes wrong.

SPEC is one of
  sim                    python-can ``virtual`` bus on a channel unique to this run (parallel
                         tests never cross-talk); the simulator node opens its own Bus on
                         the same BusSpec
  socketcan:can0         the rig's hardware (also socketcan:vcan0 for a virtual kernel bus)
  INTERFACE:CHANNEL      any interface in python-can's registry, for example
                         udp_multicast:239.74.163.2 (cross-process without kernel CAN)
Bitrate, FD and per-interface keyword options come from rig.yaml ``bus:`` (BusConfig).

udp_multicast: the socket's receive buffer is sized for a stall of STALL_BUDGET_S at the
bus's worst-case frame rate (the kernel's default, 212 992 bytes, holds 256 datagrams:
about 50 ms of this rig's traffic, own echoes included; a receiver that is held up longer,
by a stall or by its own start-up between opening the bus and its first cycle, loses
the newest frames) and every queued frame is drained each cycle. A loop calls
``discard_pending()`` just before its first cycle: what queued up since the bus was opened
(the start-up backlog: frames older than any staleness limit, counted in
``counts["backlog"]``; decoding thousands of them made a first cycle a 100 ms stall) is
dropped, on udp_multicast without unpacking it. ``kernel_drops()`` reads the kernel's count of datagrams it
could not queue (Linux /proc/net/udp).

Frames whose ID this node transmits are never taken for device frames: udp_multicast
(and socketcan with receive_own_messages) hand a sender its own frames back. Each DBC frame
has one sender, so the node's TX ID set identifies them; python-can's ``is_rx = False``
does too where the interface sets it. Error frames, bus-off and can.CanOperationError
are counted events, never an exception out of ``recv_all`` or ``send``.
"""
from __future__ import annotations

import errno
import itertools
import os
import socket
from array import array
from collections import deque
from dataclasses import dataclass

import can

from rig.can.config import BusConfig
from rig.errors import UserError

__all__ = ["BusSpec", "parse_bus_spec", "open_bus", "CanBus", "MAX_DRAIN"]

MAX_DRAIN = 256          # frames taken per recv_all() call at most (2+ cycles of traffic)
STALL_BUDGET_S = 1.0     # s: a udp_multicast receiver held up this long loses no frame
                         # (a stall, or its start-up between opening the bus and its
                         # first cycle: 0.6-1 s measured on these VMs)
WORST_FRAME_BITS = 135   # classic 8-byte frame, 11-bit ID, worst-case stuffing
DATAGRAM_BYTES = 1024    # kernel memory per queued udp_multicast frame (832 measured on
                         # Linux 6.18 loopback: skb truesize of a 162-byte datagram)
CAN_ERR_BUSOFF = 0x040   # SocketCAN error class bit in an error frame's ID (linux/can/error.h)
_sim_ids = itertools.count(1)


@dataclass(frozen=True)
class BusSpec:
    """A parsed ``--bus`` value: the text given, python-can interface and channel."""
    text: str
    interface: str
    channel: str

    @property
    def is_sim(self) -> bool:
        return self.text == "sim"


def parse_bus_spec(text: str) -> BusSpec:
    """``sim`` | ``INTERFACE:CHANNEL``; a bad spec is a UserError saying what is accepted."""
    text = (text or "").strip()
    if text == "sim":
        channel = f"empact-sim-{os.getpid()}-{next(_sim_ids)}-{os.urandom(3).hex()}"
        return BusSpec("sim", "virtual", channel)
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise UserError(f"--bus {text!r}: expected 'sim' or INTERFACE:CHANNEL "
                        "(socketcan:can0, udp_multicast:239.74.163.2)")
    if interface not in can.interfaces.VALID_INTERFACES:
        raise UserError(f"--bus {text!r}: unknown python-can interface '{interface}' (known: "
                        f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))})")
    return BusSpec(text, interface, channel)


def _bus_kwargs(spec: BusSpec, config: BusConfig) -> dict:
    kw: dict = {"bitrate": config.bitrate, "fd": config.fd}
    if config.fd:
        kw["data_bitrate"] = config.data_bitrate
    if spec.interface == "virtual":
        kw.pop("fd")
        kw["protocol"] = can.CanProtocol.CAN_FD if config.fd else can.CanProtocol.CAN_20
        # keep the sender's stamp (Endpoint.encode sets the loop time): lockstep logs
        # are then the same from run to run
        kw["preserve_timestamps"] = True
    kw.update(config.options.get(spec.interface, {}))
    return kw


def open_bus(spec: BusSpec | str, config: BusConfig | None = None, own_ids=(),
             max_drain: int = MAX_DRAIN) -> "CanBus":
    """Open ``spec`` for a node transmitting ``own_ids``; a failure is one UserError line."""
    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    config = config or BusConfig()
    try:
        if spec.is_sim:   # in-process lockstep: python-can's virtual bus minus its deepcopy
            from rig.can.fastvirtual import FastVirtualBus
            kw = _bus_kwargs(spec, config)
            kw.pop("bitrate", None)
            bus = FastVirtualBus(channel=spec.channel, **kw)
        else:
            bus = can.Bus(interface=spec.interface, channel=spec.channel, **_bus_kwargs(spec, config))
    except Exception as exc:  # every interface fails its own way: one line for the operator
        raise UserError(f"--bus {spec.text}: cannot open {spec.interface} channel "
                        f"{spec.channel!r}: {_reason(exc, spec)}") from None
    notes = []
    if spec.interface == "udp_multicast":
        max_drain = max(max_drain, _size_udp_buffer(bus, config, notes))
    cb = CanBus(bus, spec, own_ids, max_drain)
    for note in notes:
        cb._events.append(("rcvbuf", note))
    return cb


def _udp_socket(bus):
    """The UDP socket under python-can's UdpMulticastBus (None if it is not there)."""
    return getattr(getattr(bus, "_multicast", None), "_socket", None)


def _size_udp_buffer(bus, config: BusConfig, notes: list) -> int:
    """SO_RCVBUF for STALL_BUDGET_S of a saturated bus; returns the frames it holds. A
    kernel cap (net.core.rmem_max, unprivileged) is one note: a longer hold-up loses
    frames."""
    sock = _udp_socket(bus)
    if sock is None:
        return MAX_DRAIN
    want = int(config.bitrate / WORST_FRAME_BITS * STALL_BUDGET_S) * DATAGRAM_BYTES
    for opt in (socket.SO_RCVBUF, getattr(socket, "SO_RCVBUFFORCE", None)):
        if opt is None:
            continue
        try:   # Linux doubles the value asked for (its bookkeeping) and reports that
            sock.setsockopt(socket.SOL_SOCKET, opt, want // 2)
        except OSError:
            continue   # SO_RCVBUFFORCE needs CAP_NET_ADMIN
        if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= want:
            break
    got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if got < want:
        notes.append(f"receive buffer {got} bytes, not {want}: the kernel caps it "
                     f"(sysctl net.core.rmem_max); a hold-up over "
                     f"{got / want * STALL_BUDGET_S * 1e3:.0f} ms of a full bus loses frames")
    return max(MAX_DRAIN, got // 512)   # a datagram takes more: every frame of a full queue


def _reason(exc: BaseException, spec: BusSpec) -> str:
    err = getattr(exc, "errno", None)
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if err == errno.EAFNOSUPPORT or "Address family not supported" in text:
        return (f"{text} (this kernel has no SocketCAN/AF_CAN; use --bus sim or "
                "udp_multicast:239.74.163.2)")
    if err == errno.ENODEV or "No such device" in text:
        return f"{text} (no interface {spec.channel}; `ip link` lists them)"
    return text


class CanBus:
    """One node's view of a bus: send, drain without blocking, count errors and echoes."""

    def __init__(self, bus: can.BusABC, spec: BusSpec, own_ids=(), max_drain: int = MAX_DRAIN):
        self.bus = bus
        self.spec = spec
        self.own_ids = frozenset(own_ids)
        self.max_drain = max_drain
        self.counts = {"rx": 0, "tx": 0, "echo": 0, "tx_errors": 0, "rx_errors": 0,
                       "error_frames": 0, "bus_off": 0, "backlog": 0}
        self._events: deque = deque(maxlen=64)   # (kind, detail), formatted on read
        self._drain = getattr(bus, "drain", None)  # FastVirtualBus: the queue in one call
        self._send_many = getattr(bus, "send_many", None)
        self.echoes = None   # record_echoes(): (ids, kernel stamps, data) of own frames

    def record_echoes(self) -> None:
        """Keep the ID, receive stamp and data of every own frame the bus hands back
        (udp_multicast: the kernel stamps a datagram once, so the stamp is the same in
        every receiver's socket): what this node put on the bus, to compare with what
        another node received (bench.rig.loop)."""
        self.echoes = (array("H"), array("d"), bytearray())

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for this node's socket (receive buffer full), from
        /proc/net/udp; None where that cannot be read (not udp, not Linux)."""
        sock = _udp_socket(self.bus)
        if sock is None:
            return None
        try:
            inode = str(os.fstat(sock.fileno()).st_ino)
            for name in ("/proc/net/udp", "/proc/net/udp6"):
                with open(name, encoding="ascii") as f:
                    for line in f:
                        fields = line.split()
                        if len(fields) > 12 and fields[9] == inode:
                            return int(fields[-1])
        except (OSError, ValueError):
            return None
        return None

    def rcvbuf(self) -> int | None:
        """The socket's receive buffer [bytes] (udp_multicast), else None."""
        sock = _udp_socket(self.bus)
        try:
            return None if sock is None else sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        except OSError:
            return None

    def __enter__(self) -> "CanBus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CanBus({self.spec.text!r})"

    def send(self, msg: can.Message) -> bool:
        """Send one frame; a refusal (queue full, bus-off, closed) is counted, not raised."""
        try:
            self.bus.send(msg, timeout=0)
        except Exception as exc:
            self._refused(msg, exc)
            return False
        self.counts["tx"] += 1
        return True

    def _refused(self, msg: can.Message, exc: Exception) -> None:
        self.counts["tx_errors"] += 1
        self._events.append(("tx", f"0x{msg.arbitration_id:03X}: {exc}"))

    def send_all(self, msgs) -> list:
        """Send each frame of ``msgs``; returns the frames the interface accepted, in order
        (a refused one is counted and left out: the log's /can/tx holds what went out)."""
        if not msgs:
            return []
        many = self._send_many
        if many is not None:                # FastVirtualBus: the cycle's frames in one call
            sent: list = []
            while msgs:
                n, exc = many(msgs)
                self.counts["tx"] += n
                if exc is None:
                    if not sent:
                        return msgs if isinstance(msgs, list) else list(msgs)
                    sent.extend(msgs)
                    break
                sent.extend(msgs[:n])
                self._refused(msgs[n], exc)  # counted, not sent again; the rest go on
                msgs = msgs[n + 1:]
            return sent
        send = self.send
        return [msg for msg in msgs if send(msg)]

    def recv_all(self, limit: int | None = None) -> list[can.Message]:
        """Frames waiting now (at most ``limit`` or ``max_drain``), own echoes and error
        frames removed; never blocks, never raises."""
        out: list[can.Message] = []
        limit = limit or self.max_drain
        drain = self._drain
        if drain is not None:               # FastVirtualBus: take the queue in one call
            frames = drain(limit)
            if frames:
                self._sort(frames, out)
            return out
        recv = self.bus.recv
        counts = self.counts
        frames = []
        for _ in range(limit):
            try:
                msg = recv(0.0)
            except Exception as exc:  # can.CanOperationError, OSError, a garbled datagram
                counts["rx_errors"] += 1
                self._events.append(("rx", str(exc) or type(exc).__name__))
                if isinstance(exc, can.CanOperationError):
                    continue  # that datagram or frame is consumed: go on with the next
                break
            if msg is None:
                break
            frames.append(msg)
        if frames:
            self._sort(frames, out)
        return out

    def discard_pending(self) -> int:
        """Drop every frame queued so far (a loop calls it just before its first cycle:
        what arrived during its start-up is older than any staleness limit). On
        udp_multicast the datagrams are read without unpacking them. Returns how many."""
        sock = _udp_socket(self.bus)
        n = 0
        try:
            if sock is not None:
                while n < self.max_drain:
                    sock.recv(65536, socket.MSG_DONTWAIT)
                    n += 1
            else:
                while n < self.max_drain and self.bus.recv(timeout=0) is not None:
                    n += 1
        except Exception:   # BlockingIOError: the queue is empty; an interface error
            pass            # is the next recv_all's to count
        self.counts["backlog"] += n
        if n:
            self._events.append(("backlog", f"{n} frame(s) queued before the first cycle "
                                 "discarded (start-up backlog)"))
        return n

    def _sort(self, frames, out: list) -> None:
        """Device frames to ``out``; error frames and own echoes counted."""
        own = self.own_ids
        counts = self.counts
        taken = len(out)
        for msg in frames:
            if msg.is_error_frame:
                counts["error_frames"] += 1
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    counts["bus_off"] += 1
                    self._events.append(("bus_off", f"error frame 0x{msg.arbitration_id:X}"))
                else:
                    self._events.append(("error_frame", f"0x{msg.arbitration_id:X} "
                                         f"{bytes(msg.data).hex()}"))
                continue
            if not msg.is_rx or (msg.arbitration_id in own and not msg.is_extended_id):
                counts["echo"] += 1
                if self.echoes is not None:
                    ids, stamps, data = self.echoes
                    ids.append(msg.arbitration_id)
                    stamps.append(msg.timestamp)
                    data += bytes(msg.data).ljust(8, b"\0")[:8]
                continue
            out.append(msg)
        counts["rx"] += len(out) - taken

    def events(self) -> list[str]:
        """The bus events since the last call, one line each (for the log)."""
        if not self._events:
            return []
        out = [f"bus {self.spec.text}: {kind}: {detail}" for kind, detail in self._events]
        self._events.clear()
        return out

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except Exception:  # closing a broken interface must not hide the original problem
            pass
