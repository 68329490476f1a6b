"""python-can's virtual bus without its per-frame deepcopy, for the lockstep rig.

``--bus sim`` puts the rig and the simulator node in one process on a virtual channel;
python-can's VirtualBus deep-copies every frame for every receiver (about 8 us per
frame here), which alone would cost the lockstep rig a tenth of its budget. The frames
this project sends are never mutated after sending, so a shallow copy with the same
fields gives the receiver the same independence at a fraction of the cost. Everything
else (channels, queues, is_rx, preserve_timestamps) is python-can's own.
"""
from __future__ import annotations

import queue

import can
from can.interfaces.virtual import VirtualBus

__all__ = ["FastVirtualBus"]


class FastVirtualBus(VirtualBus):
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else None
        own = self.queue
        for bus_queue in self.channel:
            if bus_queue is own and not self.receive_own_messages:
                continue
            copy = can.Message(timestamp=msg.timestamp if timestamp is not None else 0.0,
                               arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id,
                               is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame,
                               channel=self.channel_id, dlc=msg.dlc, data=msg.data,
                               is_fd=msg.is_fd, is_rx=bus_queue is not own,
                               bitrate_switch=msg.bitrate_switch,
                               error_state_indicator=msg.error_state_indicator,
                               check=False)
            if timestamp is None:
                import time
                copy.timestamp = time.time()
            try:
                bus_queue.put_nowait(copy)
            except queue.Full:
                raise can.CanOperationError("Could not send message to one or more recipients")

    def drain(self, limit: int) -> list:
        """Every frame waiting (at most ``limit``), without blocking or filtering."""
        if not self.queue.qsize():
            return []
        out = []
        get = self.queue.get_nowait
        try:
            for _ in range(limit):
                out.append(get())
        except queue.Empty:
            pass
        return out
