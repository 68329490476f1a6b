"""Guest scenarios: a flood after a stall (drained within the time budget per call, in
order, nothing lost), the receive buffer's size, kernel drops counted (SO_RXQ_OVFL)."""
from __future__ import annotations

import os
import socket
import struct
import time

import can

from rig.can import bus as busmod
from rig.can.bus import open_bus
from vcan.common import CFG, Peer, raw, wait_for

SPEC = "socketcan:vcan0"


def _flood(n: int, first: int = 0) -> int:
    """``n`` frames back to back, sequence numbers in their data."""
    with raw("vcan0") as bus:
        for i in range(first, first + n):
            bus.send(can.Message(arbitration_id=0x120, data=struct.pack("<I", i),
                                 is_extended_id=False))
    return n


def _drain(bus, calls: list) -> list:
    got = []
    empty = 0
    while empty < 3:
        frames = bus.recv_all()
        calls.append(len(frames))
        got += frames
        empty = empty + 1 if not frames else 0
        if not frames:
            time.sleep(0.01)
    return got


def stall_flood() -> dict:
    """The receiver is held up (a stall) while 2000 frames arrive; then each recv_all
    takes what its time budget allows and leaves the rest queued for the next call."""
    n = 2000
    with open_bus(SPEC, CFG.bus) as bus:
        Peer(_flood, n).result()              # the stall: nothing read meanwhile
        wait_for(lambda: False, 0.2)
        calls: list = []
        got = _drain(bus, calls)
        seq = [struct.unpack("<I", bytes(m.data))[0] for m in got]
        want = int(CFG.bus.bitrate / busmod.WORST_FRAME_BITS * busmod.STALL_BUDGET_S) * \
            busmod.CAN_FRAME_BYTES
        return {"sent": n, "received": len(got), "in_order": seq == list(range(n)),
                "calls": calls[:10], "n_calls": len(calls), "max_drain": bus.max_drain,
                "budget_s": bus.drain_budget_s, "rcvbuf": bus.rcvbuf(), "rcvbuf_want": want,
                "kernel_drops": bus.kernel_drops(), "counts": dict(bus.counts),
                "events": bus.bus_events()}


def kernel_drops() -> dict:
    """A receive buffer too small for a flood: the kernel drops frames, the bus counts
    them (from the count SO_RXQ_OVFL attaches to the frames queued after a drop), and
    python-can's receive goes on working with that option set."""
    n = 300
    with open_bus(SPEC, CFG.bus) as bus:
        small = socket.socket(fileno=os.dup(bus.bus.fileno()))
        small.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        rcvbuf = small.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        small.close()
        Peer(_flood, n).result()
        wait_for(lambda: False, 0.2)
        calls: list = []
        held = _drain(bus, calls)             # what the small buffer held
        Peer(_flood, 5, n).result()           # traffic goes on: these carry the count
        wait_for(lambda: False, 0.2)
        drops = bus.kernel_drops()
        after = _drain(bus, calls)
        return {"sent": n, "held": len(held), "after": len(after), "kernel_drops": drops,
                "rcvbuf": rcvbuf, "bytes_per_frame": rcvbuf / max(1, len(held)),
                "counts": dict(bus.counts), "events": bus.bus_events()}
