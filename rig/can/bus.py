"""`--bus SPEC`: open the CAN transport, drain it within a time budget, tell what goes wrong.

SPEC is one of
  sim                    the lockstep bus (rig/can/lockstep_bus.py, python-can interface
                         ``rig_lockstep``) on a channel unique to this run (parallel tests
                         never cross-talk); the simulator node opens its own bus on the
                         same BusSpec
  socketcan:can0         the rig's hardware (also socketcan:vcan0 for a virtual kernel bus)
  INTERFACE:CHANNEL      any interface in python-can's registry, for example
                         udp_multicast:239.74.163.2 (cross-process without kernel CAN)
Bitrate, FD and per-interface keyword options come from rig.yaml ``bus:`` (BusConfig).
A socketcan interface is checked before it is opened (rig/can/preflight.py: up,
error-active, bitrate and FD as configured, restart-ms, txqueuelen, berr-reporting); a
problem is one UserError line with the ``ip link`` command that fixes it.

Own frames. A frame this node sent comes back to it only where the interface echoes:
udp_multicast always (every member of the group gets every datagram), socketcan and the
lockstep bus only with ``receive_own_messages``. Where it does, the node keeps the frames
it sent, in order, and a received frame equal to the oldest of them is its echo (counted
in ``counts["echo"]``). python-can's ``is_rx`` says nothing here: on SocketCAN a frame
sent by another process on the same machine arrives with ``is_rx == False`` too, and is
taken like any other. A frame with one of this node's own IDs that is not its echo was
sent by another node: a second master (a second controller, a forgotten replay) on the
bus. It is not handed to the device layer, it is counted and reported.

Receiving. ``recv_all`` takes what is queued, at most ``max_drain`` frames and, on real
interfaces, for at most ``drain_budget_s`` of the cycle (once it has ``min_drain``
frames): after a stall the backlog is worked off over the next cycles instead of
overrunning the one after the stall; what is left stays queued in the kernel for the
next call. The socket's receive buffer is sized
for STALL_BUDGET_S of a saturated bus (SO_RCVBUF; a kernel cap, net.core.rmem_max, is
one event), and the frames the kernel still dropped are counted: SO_RXQ_OVFL on
socketcan, /proc/net/udp on udp_multicast. A loop calls ``discard_pending()`` just before
its first cycle: the start-up backlog is dropped (on udp_multicast without unpacking it),
except its error frames, which are judged like any other (a queued bus-off is a bus-off).

Bus events. Error frames (rig/can/error_frames.py: judged by class, lost arbitration and
a return to error-active are normal), refused sends (ENOBUFS: TX queue full), receive
errors, kernel drops, a second master, a backlog cut by the time budget, the start-up
backlog: each is an event, ``bus_events()`` returns them as (kind, class, detail) tuples
since the last call, ``events()`` the same as text lines (one or the other drains them).
Nothing of this is ever an exception out of ``recv_all`` or ``send``.
"""
from __future__ import annotations

import errno
import itertools
import os
import socket
import struct
import time
from array import array
from collections import deque
from dataclasses import dataclass

import can

from plant.config import unknown
from rig.can.config import BusConfig
from rig.can.error_frames import classify
from rig.can.lockstep_bus import INTERFACE as LOCKSTEP, LockstepBus, known_interfaces
from rig.errors import UserError

__all__ = ["BusSpec", "parse_bus_spec", "open_bus", "CanBus", "known_interfaces",
           "MAX_DRAIN", "DRAIN_BUDGET_S", "LOCKSTEP"]

MAX_DRAIN = 256          # frames taken per recv_all() call at most (2+ cycles of traffic)
DRAIN_BUDGET_S = 0.3e-3  # s of a cycle recv_all may spend on a real interface: a 1 kHz
                         # cycle's traffic (~7 frames) takes a few per cent of it, a
                         # backlog is worked off at ~10x the rate it builds up
MIN_DRAIN = 16           # frames taken before the budget is looked at: more than a full
                         # bus brings per 1 ms cycle (7.4), so a call slowed or preempted
                         # past its budget still shrinks a backlog
STALL_BUDGET_S = 1.0     # s: a receiver held up this long loses no frame (a stall, or its
                         # start-up between opening the bus and its first cycle: 0.6-1 s
                         # measured on these VMs)
WORST_FRAME_BITS = 135   # classic 8-byte frame, 11-bit ID, worst-case stuffing
DATAGRAM_BYTES = 1024    # kernel memory per queued udp_multicast frame (832 measured on
                         # Linux 6.18 loopback: skb truesize of a 162-byte datagram)
CAN_FRAME_BYTES = 1024   # kernel memory per queued SocketCAN frame (skb truesize of a
                         # can_frame, 768-896 measured on Linux 6.1 vcan)
ECHO_WINDOW = 4096       # own frames kept for echo matching at most (then the oldest go)
SECOND_MASTER_EVERY = 1000  # after the first, one event per this many foreign own-ID frames
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)   # Linux socket options
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
_PEEK_ANC = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)  # timestamp + drop count
_UDP_ERROR_MARK = b"\xaeis_error_frame\xc3"   # msgpack of python-can's udp_multicast frame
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
        return BusSpec("sim", LOCKSTEP, channel)
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise UserError(f"--bus {text!r}: expected 'sim' or INTERFACE:CHANNEL "
                        "(socketcan:can0, udp_multicast:239.74.163.2)")
    known = known_interfaces()
    if interface not in known:
        raise UserError(f"--bus {text!r}: "
                        f"{unknown('python-can interface', interface, sorted(known))}")
    return BusSpec(text, interface, channel)


def _bus_kwargs(spec: BusSpec, config: BusConfig) -> dict:
    if spec.interface == LOCKSTEP:
        # keep the sender's stamp (Endpoint.encode sets the loop time): lockstep logs
        # are then the same from run to run
        kw: dict = {"fd": config.fd, "preserve_timestamps": True}
    else:
        kw = {"bitrate": config.bitrate, "fd": config.fd}
        if config.fd:
            kw["data_bitrate"] = config.data_bitrate
    kw.update(config.options.get(spec.interface, {}))
    return kw


def open_bus(spec: BusSpec | str, config=None, own_ids=(), max_drain: int = MAX_DRAIN,
             drain_budget_s: float | None = DRAIN_BUDGET_S, preflight: bool = True,
             dt: float = 1e-3) -> "CanBus":
    """Open ``spec`` for a node transmitting ``own_ids``; a failure is one UserError line.

    ``config``: rig.yaml's BusConfig, or its CanConfig (then the socketcan preflight also
    judges the TX queue length against the rig's frames on a loop of step ``dt``).
    ``drain_budget_s``: recv_all's time budget per call on real interfaces (None: frame
    count only; the lockstep bus is always drained whole: its runs are deterministic).
    ``preflight``: check a socketcan interface first (rig/can/preflight.py)."""
    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    can_config = config if hasattr(config, "bus") else None
    config = (can_config.bus if can_config is not None else config) or BusConfig()
    checked = None
    if preflight and spec.interface == "socketcan":
        from rig.can.preflight import has_af_can, preflight as check
        if has_af_can():   # (without it python-can's open below says so in one line)
            checked = check(spec.text, spec.channel, config, can_config, dt)
            checked.raise_if_refused()
    kw = _bus_kwargs(spec, config)
    try:
        if spec.interface == LOCKSTEP:   # ours: no need of python-can's registry
            bus = LockstepBus(channel=spec.channel, **kw)
        else:
            bus = can.Bus(interface=spec.interface, channel=spec.channel, **kw)
    except Exception as exc:  # every interface fails its own way: one line for the operator
        raise UserError(f"--bus {spec.text}: cannot open {spec.interface} channel "
                        f"{spec.channel!r}: {_reason(exc, spec)}") from None
    echoing = spec.interface == "udp_multicast" or bool(kw.get("receive_own_messages"))
    cb = CanBus(bus, spec, own_ids, max_drain, echoing=echoing,
                drain_budget_s=None if spec.interface == LOCKSTEP else drain_budget_s)
    cb.preflight = checked
    if checked is not None:
        cb._event("preflight", "ok", checked.summary())
    if spec.interface in ("socketcan", "udp_multicast"):
        cb._attach_socket(config)
    return cb


def _reason(exc: BaseException, spec: BusSpec) -> str:
    err = getattr(exc, "errno", None)
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if err == errno.EAFNOSUPPORT or "Address family not supported" in text:
        return (f"{text} (this kernel has no SocketCAN/AF_CAN; use --bus sim or "
                "udp_multicast:239.74.163.2)")
    if err == errno.ENODEV or "No such device" in text:
        return f"{text} (no interface {spec.channel}; `ip link` lists them)"
    return text


def _refusal_class(exc: Exception) -> tuple[str, str]:
    """(class, what it means) of a refused send."""
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    text = str(exc) or type(exc).__name__
    if code == errno.ENOBUFS or "No buffer space" in text:
        return "enobufs", f"TX queue full (ENOBUFS: bus blocked or txqueuelen too short): {text}"
    if "buffer full" in text.lower():
        return "tx_buffer_full", f"socket send buffer full: {text}"
    if code in (errno.ENETDOWN, errno.ENXIO) or "down" in text.lower():
        return "down", f"interface down: {text}"
    if "shut down" in text or "closed" in text.lower():
        return "closed", text
    return "refused", text


class CanBus:
    """One node's view of a bus: send, drain within a budget, count and report trouble.

    ``counts``: rx, tx, echo, tx_errors (refused sends), rx_errors, error_frames (error
    frames of a class that is bus trouble: the "bus errors" the watchdogs budget),
    error_frames_info (error frames of normal operation), bus_off, backlog (start-up
    frames discarded), second_master, kernel_drops, drain_cut (calls the budget cut)."""

    def __init__(self, bus: can.BusABC, spec: BusSpec, own_ids=(), max_drain: int = MAX_DRAIN,
                 echoing: bool = False, drain_budget_s: float | None = None,
                 clock=time.perf_counter, min_drain: int = MIN_DRAIN):
        self.bus = bus
        self.spec = spec
        self.own_ids = frozenset(own_ids)
        self.max_drain = max_drain
        self.echoing = echoing            # the interface hands this node its own frames
        self.drain_budget_s = drain_budget_s
        self.clock = clock
        self.min_drain = min_drain
        self.preflight = None             # the socketcan interface check (open_bus)
        self.counts = {"rx": 0, "tx": 0, "echo": 0, "tx_errors": 0, "rx_errors": 0,
                       "error_frames": 0, "error_frames_info": 0, "bus_off": 0,
                       "backlog": 0, "second_master": 0, "kernel_drops": 0, "drain_cut": 0}
        self._events: deque = deque(maxlen=64)   # [kind, class, detail, repeats, key]
        self._drain = getattr(bus, "drain", None)  # the lockstep bus: its queue in one call
        self._send_many = getattr(bus, "send_many", None)
        self._sent: deque = deque()       # (id, data) of own frames not yet echoed
        self._sent_ids: dict[int, int] = {}   # how many of each ID are in _sent
        self._second: dict[int, int] = {}
        self._sock: socket.socket | None = None   # our duplicate of the interface's socket
        self._drops = None                # function: the kernel's cumulative drop count
        self._last_drops = 0
        self._udp = False                 # _sock is a udp_multicast socket
        self._calls = 0
        self._cut_since: int | None = None   # call that began the current backlog
        self.echoes = None     # record_echoes(): (ids, kernel stamps, data) of own frames

    # -- set-up ------------------------------------------------------------------------
    def _attach_socket(self, config: BusConfig) -> None:
        """A duplicate of the interface's socket (python-can's public fileno()): its
        receive buffer sized for STALL_BUDGET_S of a full bus, drops counted."""
        try:
            fd = self.bus.fileno()
        except Exception:  # noqa: BLE001 - an interface without a file descriptor
            return
        if not isinstance(fd, int) or fd < 0:
            return
        try:
            sock = socket.socket(fileno=os.dup(fd))
        except OSError:
            return
        self._sock = sock
        is_can = sock.family == getattr(socket, "AF_CAN", -1)
        frames = int(config.bitrate / WORST_FRAME_BITS * STALL_BUDGET_S)
        per_frame = CAN_FRAME_BYTES if is_can else DATAGRAM_BYTES
        got = _size_rcvbuf(sock, frames * per_frame)
        if got < frames * per_frame:
            self._event("rcvbuf", "capped",
                        f"receive buffer {got} bytes, not {frames * per_frame}: the kernel "
                        f"caps it (sysctl net.core.rmem_max); a hold-up over "
                        f"{got / (frames * per_frame) * STALL_BUDGET_S * 1e3:.0f} ms of a "
                        "full bus loses frames")
        self.max_drain = max(self.max_drain, got // (per_frame // 2))
        if is_can:
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
                self._drops = self._can_drops
            except OSError:
                pass
        else:
            self._drops, self._udp = self._udp_drops, True

    def record_echoes(self) -> None:
        """Keep the ID, receive stamp and data of every own frame the bus hands back
        (udp_multicast: the kernel stamps a datagram once, so the stamp is the same in
        every receiver's socket): what this node put on the bus, to compare with what
        another node received (bench.rig.loop)."""
        self.echoes = (array("H"), array("d"), bytearray())

    # -- kernel figures ----------------------------------------------------------------
    def _udp_drops(self) -> int | None:
        try:
            inode = str(os.fstat(self._sock.fileno()).st_ino)
            for name in ("/proc/net/udp", "/proc/net/udp6"):
                with open(name, encoding="ascii") as f:
                    for line in f:
                        fields = line.split()
                        if len(fields) > 12 and fields[9] == inode:
                            return int(fields[-1])
        except (OSError, ValueError):
            return None
        return None

    def _can_drops(self) -> int | None:
        """The drop count the kernel attaches (SO_RXQ_OVFL) to the oldest queued frame,
        read without taking it (MSG_PEEK); None when nothing is queued."""
        try:
            _, anc, _, _ = self._sock.recvmsg(72, _PEEK_ANC,
                                              socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except OSError:
            return None
        for level, kind, data in anc:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(data) >= 4:
                return struct.unpack("=I", data[:4])[0]
        return 0     # the kernel attaches the count only once there was a drop

    def kernel_drops(self) -> int | None:
        """Frames the kernel dropped for this node's socket (receive buffer full) as far
        as known now; None where it cannot be read (not socketcan or udp, not Linux)."""
        if self._drops is None:
            return None
        self._check_drops()
        return self.counts["kernel_drops"]

    def _check_drops(self) -> None:
        n = self._drops()
        if n is not None and n > self._last_drops:
            self._event("kernel_drops", "rcvbuf",
                        f"{n - self._last_drops} frame(s) dropped by the kernel (receive "
                        f"buffer full), {n} in all")
            self._last_drops = self.counts["kernel_drops"] = n

    def rcvbuf(self) -> int | None:
        """The socket's receive buffer [bytes] (socketcan, udp_multicast), else None."""
        try:
            return None if self._sock is None else \
                self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        except OSError:
            return None

    def __enter__(self) -> "CanBus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CanBus({self.spec.text!r})"

    # -- events ------------------------------------------------------------------------
    def _event(self, kind: str, cls: str, detail: str, same=None) -> None:
        """An event; one equal to the last (``same``, default the whole event) adds to
        the last one's repeat count instead (a flood of one thing is one line)."""
        ev = self._events
        key = same if same is not None else (kind, cls, detail)
        if ev and ev[-1][4] == key:
            ev[-1][3] += 1
        else:
            ev.append([kind, cls, detail, 1, key])

    def bus_events(self) -> list[tuple[str, str, str]]:
        """The bus events since the last call (or ``events()``), as (kind, class,
        detail): kind error_frame (class: its error class), tx_refused (enobufs,
        tx_buffer_full, down, closed, refused), rx_error, kernel_drops, second_master
        (class: the frame ID), backlog (cut, drained, startup), rcvbuf, preflight."""
        out = []
        for kind, cls, detail, n, _ in self._events:
            out.append((kind, cls, detail if n == 1 else f"{detail} (and {n - 1} more)"))
        self._events.clear()
        return out

    def events(self) -> list[str]:
        """The bus events since the last call (or ``bus_events()``), one line each."""
        if not self._events:
            return []
        return [f"bus {self.spec.text}: {kind}: {cls}: {detail}"
                for kind, cls, detail in self.bus_events()]

    # -- sending -----------------------------------------------------------------------
    def send(self, msg: can.Message) -> bool:
        """Send one frame; a refusal (queue full, bus-off, closed) is counted and an
        event, not raised. True when the interface took it."""
        try:
            self.bus.send(msg, timeout=0)
        except Exception as exc:
            self._refused(msg, exc)
            return False
        self.counts["tx"] += 1
        if self.echoing:
            self._expect(msg)
        return True

    def _refused(self, msg: can.Message, exc: Exception) -> None:
        self.counts["tx_errors"] += 1
        cls, what = _refusal_class(exc)
        self._event("tx_refused", cls, f"frame 0x{msg.arbitration_id:03X} not sent: {what}",
                    ("tx_refused", cls))

    def _expect(self, msg: can.Message) -> None:
        sent, ids = self._sent, self._sent_ids
        fid = msg.arbitration_id
        sent.append((fid, bytes(msg.data)))
        ids[fid] = ids.get(fid, 0) + 1
        if len(sent) > ECHO_WINDOW:
            self._forget()

    def _forget(self) -> None:
        """The oldest own frame leaves the echo record."""
        fid = self._sent.popleft()[0]
        ids = self._sent_ids
        if ids[fid] > 1:
            ids[fid] -= 1
        else:
            del ids[fid]

    def send_all(self, msgs) -> list:
        """Send each frame of ``msgs``; returns the frames the interface took, in order
        (``msgs`` itself when it took them all): what the log may call sent."""
        if not msgs:
            return []
        many = self._send_many
        if many is not None:                # the lockstep bus: the cycle's frames in one call
            n, exc = many(msgs)
            self.counts["tx"] += n
            if exc is None:
                if self.echoing:
                    for m in msgs:
                        self._expect(m)
                return msgs
            accepted = list(msgs[:n])
            rest = msgs
            while exc is not None:
                self._refused(rest[n], exc)  # counted, not sent again; the rest go on
                rest = rest[n + 1:]
                if not rest:
                    break
                n, exc = many(rest)
                self.counts["tx"] += n
                accepted += rest[:n]
            if self.echoing:
                for m in accepted:
                    self._expect(m)
            return accepted
        send = self.send
        accepted = [m for m in msgs if send(m)]
        return msgs if len(accepted) == len(msgs) else accepted

    # -- receiving ---------------------------------------------------------------------
    def recv_all(self, limit: int | None = None) -> list[can.Message]:
        """Frames waiting now (at most ``limit`` or ``max_drain``, within the time budget),
        own echoes, a second master's and error frames removed; never blocks, never
        raises."""
        out: list[can.Message] = []
        limit = limit or self.max_drain
        drain = self._drain
        if drain is not None:               # the lockstep bus: take the queue in one call
            frames = drain(limit)
            if frames:
                self._sort(frames, out)
            return out
        if self._drops is not None and (self._cut_since is not None or not self._calls & 255):
            self._check_drops()   # before the drain: the count rides on a queued frame
        recv = self.bus.recv
        counts = self.counts
        clock, budget = self.clock, self.drain_budget_s
        end = clock() + budget if budget else None
        frames = []
        cut = False
        first = self.min_drain
        for i in range(limit):
            try:
                msg = recv(0.0)
            except Exception as exc:  # can.CanOperationError, OSError, a garbled datagram
                counts["rx_errors"] += 1
                self._event("rx_error", "interface", str(exc) or type(exc).__name__,
                            ("rx_error", "interface"))
                if isinstance(exc, can.CanOperationError):
                    continue  # that datagram or frame is consumed: go on with the next
                break
            if msg is None:
                break
            frames.append(msg)
            if end is not None and i >= first and clock() > end:
                cut = True
                break
        else:
            cut = True
        self._calls += 1
        self._backlog(cut, len(frames))
        if frames:
            self._sort(frames, out)
        return out

    def _backlog(self, cut: bool, n: int) -> None:
        """Events at the start and the end of a backlog (calls cut by the budget or the
        frame limit), not on every call of it."""
        if cut:
            self.counts["drain_cut"] += 1
            if self._cut_since is None:
                self._cut_since = self._calls
                self._event("backlog", "cut", f"receive stopped after {n} frame(s) "
                            f"(budget {self.drain_budget_s * 1e3 if self.drain_budget_s else 0:g}"
                            " ms or frame limit): the rest stays queued for the next cycles")
        elif self._cut_since is not None:
            self._event("backlog", "drained", f"backlog worked off in "
                        f"{self._calls - self._cut_since + 1} cycle(s)")
            self._cut_since = None

    def discard_pending(self) -> int:
        """Drop every frame queued so far (a loop calls it just before its first cycle:
        what arrived during its start-up is older than any staleness limit), except the
        error frames among them, which are judged as in recv_all (a queued bus-off is
        counted). On udp_multicast the datagrams are read without unpacking them.
        Returns how many frames were dropped."""
        n = 0
        errors = []
        sock = self._sock if self._udp else None
        try:
            if sock is not None:
                while n < self.max_drain:
                    data = sock.recv(65536, socket.MSG_DONTWAIT)
                    n += 1
                    if _UDP_ERROR_MARK in data:
                        errors.append(_udp_error_frame(data))
            elif self._drain is not None:
                for msg in self._drain(self.max_drain):
                    n += 1
                    if msg.is_error_frame:
                        errors.append(msg)
            else:
                while n < self.max_drain:
                    msg = self.bus.recv(timeout=0)
                    if msg is None:
                        break
                    n += 1
                    if msg.is_error_frame:
                        errors.append(msg)
        except Exception:   # BlockingIOError: the queue is empty; an interface error
            pass            # is the next recv_all's to count
        errors = [m for m in errors if m is not None]
        n -= len(errors)
        self._sent.clear()      # their echoes went with the backlog
        self._sent_ids.clear()
        self.counts["backlog"] += n
        if n:
            self._event("backlog", "startup", f"{n} frame(s) queued before the first cycle "
                        "discarded (start-up backlog)")
        if errors:
            self._error_frames(errors, " (queued before the first cycle)")
        return n

    def _sort(self, frames, out: list) -> None:
        """Device frames to ``out``; own echoes, a second master's frames and error
        frames counted and reported."""
        own = self.own_ids
        sent = self._sent if self.echoing else None
        errors = None
        taken = len(out)
        for msg in frames:
            if msg.is_error_frame:
                if errors is None:
                    errors = []
                errors.append(msg)
                continue
            if sent and self._is_echo(msg):
                continue
            if msg.arbitration_id in own and not msg.is_extended_id:
                self._second_master(msg)
                continue
            out.append(msg)
        self.counts["rx"] += len(out) - taken
        if errors:
            self._error_frames(errors)

    def _is_echo(self, msg: can.Message) -> bool:
        """``msg`` is the oldest own frame not yet echoed (or a later one: the echoes
        before it were lost, e.g. dropped with a full receive buffer)."""
        sent = self._sent
        fid, data = msg.arbitration_id, msg.data
        head = sent[0]
        if head[0] != fid or head[1] != data:
            if fid not in self._sent_ids:
                return False
            for i, (f, d) in enumerate(sent):
                if f == fid and d == data:
                    break
            else:
                return False
            for _ in range(i):
                self._forget()
        self._forget()
        self.counts["echo"] += 1
        if self.echoes is not None:
            ids, stamps, buf = self.echoes
            ids.append(fid)
            stamps.append(msg.timestamp)
            buf += bytes(data).ljust(8, b"\0")[:8]
        return True

    def _second_master(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        self.counts["second_master"] += 1
        n = self._second.get(fid, 0)
        self._second[fid] = n + 1
        if n % SECOND_MASTER_EVERY == 0:
            self._event("second_master", f"0x{fid:03X}",
                        f"frame 0x{fid:03X} ({bytes(msg.data).hex()}) sent by another node: "
                        f"this node sends that ID (a second controller or a replay on the "
                        f"bus?); {n + 1} so far")

    def _error_frames(self, msgs, where: str = "") -> None:
        counts = self.counts
        for msg in msgs:
            classes = classify(msg.arbitration_id, msg.data)
            if any(counted for _, _, counted in classes):
                counts["error_frames"] += 1
            else:
                counts["error_frames_info"] += 1
            raw = f"[0x{msg.arbitration_id:03X} {bytes(msg.data).hex()}]"
            for cls, detail, counted in classes:
                if cls == "bus_off":
                    counts["bus_off"] += 1
                self._event("error_frame", cls, f"{detail} {raw}{where}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        try:
            self.bus.shutdown()
        except Exception:  # closing a broken interface must not hide the original problem
            pass


def _size_rcvbuf(sock: socket.socket, want: int) -> int:
    """SO_RCVBUF of ``want`` bytes (SO_RCVBUFFORCE past net.core.rmem_max where allowed,
    CAP_NET_ADMIN); returns what the kernel gave."""
    for opt in (socket.SO_RCVBUF, SO_RCVBUFFORCE):
        try:   # Linux doubles the value asked for (its bookkeeping) and reports that
            sock.setsockopt(socket.SOL_SOCKET, opt, want // 2)
        except OSError:
            continue   # SO_RCVBUFFORCE needs CAP_NET_ADMIN
        if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= want:
            break
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def _udp_error_frame(data: bytes):
    """The error frame in a raw udp_multicast datagram (python-can packs frames with
    msgpack), None if it cannot be read."""
    try:
        import msgpack
        d = msgpack.unpackb(data, raw=False)
        return can.Message(arbitration_id=int(d["arbitration_id"]), is_error_frame=True,
                           data=bytes(d.get("data") or b""), check=False)
    except Exception:  # noqa: BLE001 - a garbled datagram: nothing to judge
        return None
