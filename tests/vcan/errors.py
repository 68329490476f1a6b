"""Guest scenarios: error frames injected on vcan0 (a raw socket sends CAN_ERR_FLAG frames,
as a controller's driver would report them), the start-up backlog, a full TX queue."""
from __future__ import annotations

import errno

import can

from rig.can.bus import CanBus, open_bus, parse_bus_spec
from rig.can.endpoint import Endpoint
from vcan.common import CFG, COMMANDS, raw, wait_for

SPEC = "socketcan:vcan0"

# (error class bits of the ID, data), linux/can/error.h: what drivers send, one of each
# kind a rig meets (the numbers written out: this runs against older rig trees too)
LOSTARB, CRTL, PROT, ACK, BUSOFF, BUSERROR, RESTARTED, CNT = (
    0x002, 0x004, 0x008, 0x020, 0x040, 0x080, 0x100, 0x200)
INJECTED = [
    (LOSTARB, [7, 0, 0, 0, 0, 0, 0, 0]),                   # lost at bit 7: normal life
    (CRTL, [0, 0x40, 0, 0, 0, 0, 0, 0]),                   # back to error-active
    (CRTL | CNT, [0, 0x08, 0, 0, 0, 0, 97, 0]),            # TX warning, TEC 97
    (CRTL, [0, 0x20, 0, 0, 0, 0, 0, 0]),                   # TX passive
    (PROT | BUSERROR, [0, 0, 0x04, 0x0A, 0, 0, 0, 0]),     # stuff error in the data
    (ACK, [0] * 8),
    (BUSOFF, [0] * 8),
    (RESTARTED, [0] * 8),
]


def _error(can_id: int, data) -> can.Message:
    return can.Message(arbitration_id=can_id, is_error_frame=True, is_extended_id=False,
                       data=bytes(data))


def classified() -> dict:
    """Each injected error frame arrives as an error frame, classified; only the classes
    that are bus trouble count as bus errors; bus-off is counted on its own."""
    with open_bus(SPEC, CFG.bus) as bus, raw("vcan0") as injector:
        for can_id, data in INJECTED:
            injector.send(_error(can_id, data))
        got = []
        wait_for(lambda: got.extend(bus.recv_all()) or
                 bus.counts["error_frames"] + bus.counts["error_frames_info"] >= len(INJECTED), 5)
        return {"handed_out": len(got), "counts": dict(bus.counts), "events": bus.bus_events()}


def backlog_bus_off() -> dict:
    """A bus-off error frame queued before the first cycle is counted by the start-up
    discard, the data frames of the backlog dropped."""
    with open_bus(SPEC, CFG.bus) as bus, raw("vcan0") as other:
        sent = 0
        for k in range(10):
            other.send(can.Message(arbitration_id=0x110, data=bytes([k] * 8),
                                   is_extended_id=False))
            sent += 1
        other.send(_error(BUSOFF, [0] * 8))
        wait_for(lambda: False, 0.2)            # let the kernel queue them
        dropped = bus.discard_pending()
        return {"sent": sent, "dropped": dropped, "counts": dict(bus.counts),
                "events": bus.bus_events(), "after": len(bus.recv_all())}


class FullQueue(can.BusABC):
    """A socketcan bus whose TX queue is full for every third frame: vcan cannot provoke
    ENOBUFS (qdisc noqueue), so the refusal python-can raises for it is raised here."""

    def __init__(self, inner: can.BusABC):
        self.inner, self.n = inner, 0
        super().__init__(channel=inner.channel_info)

    def send(self, msg, timeout=None):
        self.n += 1
        if self.n % 3 == 0:
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space "
                                        "available", errno.ENOBUFS)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), True

    def fileno(self):
        return self.inner.fileno()

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def tx_queue_full() -> dict:
    """Frames the TX queue refuses are counted, reported as bus events and left out of
    what send_all returns (what the log may call sent); the others reach the bus."""
    ep = Endpoint.rig(CFG)
    with raw("vcan0") as listener:
        bus = CanBus(FullQueue(raw("vcan0")), parse_bus_spec(SPEC), ep.tx_ids)
        try:
            offered, accepted = [], []
            for k in range(12):
                frames = ep.encode(COMMANDS, k, k * 1e-3)
                offered += frames
                accepted += bus.send_all(frames)
            seen = []
            while len(seen) < len(offered):
                m = listener.recv(0.5)
                if m is None:
                    break
                seen.append(m)
            return {"offered": len(offered), "accepted": [m.arbitration_id for m in accepted],
                    "accepted_data": [bytes(m.data).hex() for m in accepted],
                    "seen": [m.arbitration_id for m in seen],
                    "seen_data": [bytes(m.data).hex() for m in seen],
                    "counts": dict(bus.counts), "events": bus.bus_events()}
        finally:
            bus.close()
