"""python-can's virtual bus without its per-frame deepcopy, for the lockstep rig.

``--bus sim`` puts the rig and the simulator node in one process on a virtual channel;
python-can's VirtualBus deep-copies every frame for every receiver (about 8 us per
frame here) and queues it through a lock-and-condition ``queue.Queue`` (about 1.3 us a
put and get), which together would cost the lockstep rig a tenth of its budget. The
frames this project sends are never mutated after sending, so a shallow copy with the
same fields gives the receiver the same independence at a fraction of the cost, and this
bus's own receive queue is a ``queue.SimpleQueue`` (thread-safe, unbounded like the
default VirtualBus queue, its put and get in C). Everything else (channels, is_rx,
preserve_timestamps, plain VirtualBus instances on the same channel) is python-can's own.
"""
from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus, channels_lock

__all__ = ["FastVirtualBus"]

_new_message = object.__new__


class FastVirtualBus(VirtualBus):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        fast: queue.SimpleQueue = queue.SimpleQueue()
        with channels_lock:       # the same place in the channel's list of receivers
            self.channel[self.channel.index(self.queue)] = fast
            self.queue = fast

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:           # VirtualBus._check_if_open, inline
            self._check_if_open()
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        own = self.queue
        skip_own = not self.receive_own_messages
        for bus_queue in self.channel:
            if bus_queue is own and skip_own:
                continue
            # the fields can.Message(..., check=False) would set, copied as they are
            copy = _new_message(can.Message)
            copy.timestamp = stamp
            copy.arbitration_id = msg.arbitration_id
            copy.is_extended_id = msg.is_extended_id
            copy.is_remote_frame = msg.is_remote_frame
            copy.is_error_frame = msg.is_error_frame
            copy.channel = self.channel_id
            copy.dlc = msg.dlc
            copy.data = msg.data
            copy.is_fd = msg.is_fd
            copy.is_rx = bus_queue is not own
            copy.bitrate_switch = msg.bitrate_switch
            copy.error_state_indicator = msg.error_state_indicator
            try:
                bus_queue.put_nowait(copy)
            except queue.Full:     # a plain VirtualBus receiver with a bounded queue
                raise can.CanOperationError("Could not send message to one or more recipients")

    def send_many(self, msgs) -> tuple[int, Exception | None]:
        """``send`` for each frame of ``msgs`` in one call (the lockstep rig and simulator
        send a cycle's frames together); returns how many went, and the refusal that
        stopped it (None when all went): the caller counts it and goes on after it."""
        send = self.send
        n = 0
        try:
            for msg in msgs:
                send(msg)
                n += 1
        except Exception as exc:   # noqa: BLE001 - closed, or a bounded receiver full
            return n, exc
        return n, None

    def drain(self, limit: int) -> list:
        """Every frame waiting (at most ``limit``), without blocking or filtering."""
        q = self.queue
        n = q.qsize()              # this bus is the queue's only consumer: n are there
        if not n:
            return []
        out = []
        get = q.get_nowait
        try:
            for _ in range(n if n < limit else limit):
                out.append(get())
        except queue.Empty:        # (not expected: nobody else takes from this queue)
            pass
        return out
