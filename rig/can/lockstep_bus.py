"""The lockstep bus: an in-process CAN bus for the simulated rig, a python-can interface.

``--bus sim`` puts the rig and the simulator node in one process on a channel of this bus.
Registered through python-can's ``can.interface`` entry point (pyproject.toml), so any
python-can user in the process opens the same channels by name:
``can.Bus(interface="rig_lockstep", channel=...)`` (a CANopen master through
``canopen.Network().connect(interface="rig_lockstep", channel=...)``, a logger, a test).

Built on python-can's public API only: a BusABC subclass with its own channel registry
(channel name -> the receive queues of the buses open on it). Per frame it costs what a
lockstep cycle can afford: no deep copy (the frames this project sends are never mutated
after sending; each receiver gets its own shallow copy with every field of can.Message, so
setting is_rx or channel on it touches no other), and each bus's receive queue is a
``queue.SimpleQueue`` (thread-safe and unbounded like python-can's virtual bus, its put
and get in C). What it does as a python-can bus: ``send`` delivers to every other bus on
the channel (to itself too with ``receive_own_messages``), ``recv(timeout)`` blocks or
polls, filters apply, the receiver sees ``is_rx=True`` and ``channel`` set to the
channel, timestamps are the time of sending unless the sender has
``preserve_timestamps`` (the lockstep rig keeps its loop time in the frame, so logs are
the same from run to run). Two calls python-can
has no word for: ``send_many`` (a cycle's frames in one call) and ``drain`` (every frame
waiting, in one call, without filters: rig.can.bus.CanBus sets none).
"""
from __future__ import annotations

import queue
import threading
import time

import can

__all__ = ["LockstepBus", "INTERFACE", "known_interfaces"]

INTERFACE = "rig_lockstep"     # the name python-can knows this interface by

_new_message = object.__new__


class _Channel:
    """The buses open on one channel. Each bus holds the tuple of their receive queues,
    replaced whole (for every bus of the channel) when one joins or leaves: a sender
    iterating it never sees it change under it."""
    __slots__ = ("buses",)

    def __init__(self):
        self.buses: list = []

    def update(self) -> None:
        queues = tuple(b.queue for b in self.buses)
        for b in self.buses:
            b.peers = queues


_channels: dict[str, _Channel] = {}
_channels_lock = threading.Lock()


def known_interfaces() -> frozenset:
    """python-can's interface names, this one among them (also where the package is not
    installed, so that its entry point is not registered)."""
    return can.interfaces.VALID_INTERFACES | {INTERFACE}


class LockstepBus(can.BusABC):
    """One node's port on a lockstep channel (see the module docstring)."""

    def __init__(self, channel: str = "rig_lockstep", receive_own_messages: bool = False,
                 preserve_timestamps: bool = False, fd: bool = False,
                 can_filters=None, **kwargs):
        # bitrate, data_bitrate and other interfaces' options mean nothing here
        self.channel_id = str(channel)
        self.channel_info = f"rig lockstep channel {self.channel_id!r}"
        self.receive_own_messages = bool(receive_own_messages)
        self.preserve_timestamps = bool(preserve_timestamps)
        self.fd = bool(fd)
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.peers: tuple = ()            # the receive queues of the channel's buses
        with _channels_lock:
            self._channel = _channels.setdefault(self.channel_id, _Channel())
            self._channel.buses.append(self)
            self._channel.update()
        self.is_open = True
        super().__init__(channel=self.channel_id, can_filters=can_filters, **kwargs)

    @property
    def protocol(self) -> can.CanProtocol:
        return can.CanProtocol.CAN_FD if self.fd else can.CanProtocol.CAN_20

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.is_open:
            raise can.CanOperationError("the lockstep bus is shut down")
        if msg.is_fd and not self.fd:
            raise can.CanOperationError("CAN FD frame on a lockstep bus opened without fd")
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        own = self.queue
        skip_own = not self.receive_own_messages
        channel = self.channel_id
        for peer in self.peers:
            if peer is own and skip_own:
                continue
            # every field can.Message(..., check=False) sets, copied as it is
            copy = _new_message(can.Message)
            copy.timestamp = stamp
            copy.arbitration_id = msg.arbitration_id
            copy.is_extended_id = msg.is_extended_id
            copy.is_remote_frame = msg.is_remote_frame
            copy.is_error_frame = msg.is_error_frame
            copy.channel = channel
            copy.dlc = msg.dlc
            copy.data = msg.data
            copy.is_fd = msg.is_fd
            copy.is_rx = peer is not own
            copy.bitrate_switch = msg.bitrate_switch
            copy.error_state_indicator = msg.error_state_indicator
            peer.put(copy)

    def send_many(self, msgs) -> tuple[int, Exception | None]:
        """``send`` for each frame of ``msgs`` in one call; returns how many went and the
        refusal that stopped it (None when all went): the caller counts it and goes on
        after it."""
        send = self.send
        n = 0
        try:
            for msg in msgs:
                send(msg)
                n += 1
        except can.CanOperationError as exc:
            return n, exc
        return n, None

    def _recv_internal(self, timeout: float | None):
        try:
            if timeout is None:
                return self.queue.get(), False
            if timeout <= 0:
                return self.queue.get_nowait(), False
            return self.queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False

    def drain(self, limit: int) -> list:
        """Every frame waiting (at most ``limit``), without blocking or filtering."""
        q = self.queue
        n = q.qsize()              # this bus is the queue's only consumer: n are there
        if not n:
            return []
        out = []
        get = q.get_nowait
        for _ in range(n if n < limit else limit):
            out.append(get())
        return out

    def shutdown(self) -> None:
        if self.is_open:
            self.is_open = False
            with _channels_lock:
                chan = self._channel
                chan.buses.remove(self)
                chan.update()
                self.peers = ()
                if not chan.buses and _channels.get(self.channel_id) is chan:
                    del _channels[self.channel_id]
        super().shutdown()
