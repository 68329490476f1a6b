"""SocketCAN error frames: their classes (linux/can/error.h) and how the rig judges each.

An error frame's ID carries one bit per error class (CAN_ERR_FLAG set, the class bits in
the low bits of the ID); its 8 data bytes give the details (data[0] the bit where
arbitration was lost, data[1] the controller's state, data[2..3] the protocol violation
and where in the frame it happened, data[4] the transceiver, data[6..7] the error
counters). One frame may carry several classes (a protocol error with the ACK slot as its
location, a controller going error-passive with the counters).

Judged by class, because some classes are normal life on a healthy bus:
  bus trouble (each such frame counts once toward the "bus errors" budget of the
  watchdogs; bus-off is also its own fault): bus_off, tx_timeout, controller (RX/TX
  overflow: frames lost in the controller), state warning or passive (the error counters
  passed 96 or 128: frames are being destroyed), protocol, ack (nobody acknowledges:
  devices off or not connected), transceiver (wiring), bus_error.
  normal operation (logged, never counted): lost_arbitration (another node's frame had
  the lower ID: that is how CAN arbitrates), state active (back to error-active after a
  warning or passive state), restarted (the controller came back after bus-off; the
  bus-off itself was counted), counters (the error counter values alone).
"""
from __future__ import annotations

__all__ = ["CAN_ERR_TX_TIMEOUT", "CAN_ERR_LOSTARB", "CAN_ERR_CRTL", "CAN_ERR_PROT",
           "CAN_ERR_TRX", "CAN_ERR_ACK", "CAN_ERR_BUSOFF", "CAN_ERR_BUSERROR",
           "CAN_ERR_RESTARTED", "CAN_ERR_CNT", "CAN_ERR_CRTL_ACTIVE", "CAN_ERR_CRTL_RX_PASSIVE",
           "CAN_ERR_CRTL_TX_PASSIVE", "CAN_ERR_CRTL_RX_WARNING", "CAN_ERR_CRTL_TX_WARNING",
           "CAN_ERR_CRTL_RX_OVERFLOW", "CAN_ERR_CRTL_TX_OVERFLOW", "CLASSES", "COUNTED",
           "classify"]

# error classes: bits of the error frame's ID
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200

# data[1]: the controller's problem or state
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

CLASSES = ("bus_off", "tx_timeout", "lost_arbitration", "controller", "state", "protocol",
           "transceiver", "ack", "bus_error", "restarted", "counters")
COUNTED = frozenset({"bus_off", "tx_timeout", "controller", "state", "protocol",
                     "transceiver", "ack", "bus_error"})   # "state": warning/passive only

_CRTL_BITS = ((CAN_ERR_CRTL_RX_OVERFLOW, "RX overflow"), (CAN_ERR_CRTL_TX_OVERFLOW, "TX overflow"))
_STATE_BITS = ((CAN_ERR_CRTL_RX_WARNING, "RX warning"), (CAN_ERR_CRTL_TX_WARNING, "TX warning"),
               (CAN_ERR_CRTL_RX_PASSIVE, "RX passive"), (CAN_ERR_CRTL_TX_PASSIVE, "TX passive"))
_PROT_TYPES = ((0x01, "bit"), (0x02, "form"), (0x04, "stuff"), (0x08, "dominant bit"),
               (0x10, "recessive bit"), (0x20, "overload"), (0x40, "active error"),
               (0x80, "on transmission"))
_PROT_LOC = {0x03: "start of frame", 0x02: "ID bits 28-21", 0x06: "ID bits 20-18",
             0x04: "SRTR", 0x05: "IDE", 0x07: "ID bits 17-13", 0x0F: "ID bits 12-5",
             0x0E: "ID bits 4-0", 0x0C: "RTR", 0x0D: "reserved bit 1", 0x09: "reserved bit 0",
             0x0B: "DLC", 0x0A: "data", 0x08: "CRC sequence", 0x18: "CRC delimiter",
             0x19: "ACK slot", 0x1B: "ACK delimiter", 0x1A: "end of frame",
             0x12: "intermission"}
_TRX = {0x04: "CANH no wire", 0x05: "CANH short to battery", 0x06: "CANH short to VCC",
        0x07: "CANH short to ground", 0x40: "CANL no wire", 0x50: "CANL short to battery",
        0x60: "CANL short to VCC", 0x70: "CANL short to ground", 0x80: "CANL short to CANH"}


def _names(value: int, table) -> list[str]:
    return [name for bit, name in table if value & bit]


def classify(can_id: int, data) -> list[tuple[str, str, bool]]:
    """The classes of one error frame, each as (class, detail, counted): ``counted``
    says whether it is bus trouble (COUNTED; a state change only when it is a warning or
    passive state). ``data``: its payload (shorter than 8 bytes reads as zeros). An ID
    with no class bit is one ("bus_error", "error frame without a class", True)."""
    d = bytes(data[:8]).ljust(8, b"\0")
    out: list[tuple[str, str, bool]] = []
    for bit, what in _CLASSES:
        if can_id & bit:
            out += what(d) if callable(what) else [what]
    if not out:
        out.append(("bus_error", f"error frame 0x{can_id:X} without a class", True))
    return out


def _lost_arbitration(d: bytes) -> list:
    where = f"at bit {d[0]}" if d[0] else "bit unspecified"
    return [("lost_arbitration", f"arbitration lost {where}", False)]


def _controller(d: bytes) -> list:
    out = []
    state, problems = _names(d[1], _STATE_BITS), _names(d[1], _CRTL_BITS)
    if d[1] & CAN_ERR_CRTL_ACTIVE:
        out.append(("state", "back to error-active", False))
    if state:
        out.append(("state", "error state " + ", ".join(state), True))
    if problems or not d[1]:
        out.append(("controller", ", ".join(problems) or "controller problem unspecified", True))
    return out


def _protocol(d: bytes) -> list:
    kinds = ", ".join(_names(d[2], _PROT_TYPES)) or "unspecified"
    loc = _PROT_LOC.get(d[3], f"location 0x{d[3]:02X}" if d[3] else "location unspecified")
    return [("protocol", f"protocol violation ({kinds}) in {loc}", True)]


def _transceiver(d: bytes) -> list:
    return [("transceiver", _TRX.get(d[4], f"transceiver status 0x{d[4]:02X}"), True)]


def _counters(d: bytes) -> list:
    return [("counters", f"error counters TX {d[6]} RX {d[7]}", False)]


# class bit -> (class, detail, counted), or the function that reads the details
_CLASSES = (
    (CAN_ERR_TX_TIMEOUT, ("tx_timeout", "transmission timed out", True)),
    (CAN_ERR_LOSTARB, _lost_arbitration),
    (CAN_ERR_CRTL, _controller),
    (CAN_ERR_PROT, _protocol),
    (CAN_ERR_TRX, _transceiver),
    (CAN_ERR_ACK, ("ack", "no acknowledgement (no other node on the bus received the frame)",
                   True)),
    (CAN_ERR_BUSOFF, ("bus_off", "bus-off: the controller left the bus (TX error counter > "
                      "255)", True)),
    (CAN_ERR_BUSERROR, ("bus_error", "bus error", True)),
    (CAN_ERR_RESTARTED, ("restarted", "controller restarted after bus-off", False)),
    (CAN_ERR_CNT, _counters),
)
