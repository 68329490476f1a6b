"""CiA 301 / CiA 402 facts the rig uses, as tables: object indices, the drive state machine,
the controlword commands, NMT, EMCY classes and the PDO entries the rig maps.

The state and command tables are the canopen package's own (canopen.profiles.p402
State402, canopen.nmt, canopen.sdo, canopen.emcy): the simulated drive, the start-up
master and the cycle's codec read them from here, so they all speak the same profile as
that package's master (docs/canopen.md "State machine").
"""
from __future__ import annotations

from dataclasses import dataclass

from canopen.emcy import EmcyError
from canopen.nmt import NMT_COMMANDS, NMT_STATES
from canopen.objectdictionary import datatypes as dt
from canopen.profiles.p402 import OperationMode, State402
from canopen.sdo.exceptions import SdoAbortedError

__all__ = ["SYNC_ID", "NMT_ID", "EMCY_BASE", "HEARTBEAT_BASE", "SDO_RX_BASE", "SDO_TX_BASE",
           "STATES", "state_of", "CW", "command_of", "NMT", "NMT_STATE_CODES", "MODES",
           "MODE_SUPPORTED_BIT", "PdoRole", "ROLES", "ROLE_BY_INDEX", "abort_text",
           "emcy_text", "EMCY_CLASS", "SW_WARNING", "SW_INTERNAL_LIMIT", "SW_VOLTAGE",
           "SW_REMOTE", "SW_TARGET_FOLLOWED", "TYPE_FORMAT", "TYPE_BITS"]

# -- COB-IDs (CiA 301 predefined connection set) --------------------------------------
NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080          # + node id
HEARTBEAT_BASE = 0x700     # + node id; data: one byte, the NMT state (0 = boot-up)
SDO_TX_BASE = 0x580        # server -> client (+ node id)
SDO_RX_BASE = 0x600        # client -> server (+ node id)
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)   # TPDO1..4 + node id
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)   # RPDO1..4 + node id

# -- NMT --------------------------------------------------------------------------------
NMT = {name: code for name, code in NMT_COMMANDS.items()}   # command name -> code
NMT_STATE_CODES = {name: code for code, name in NMT_STATES.items()}  # 'OPERATIONAL' -> 5

# -- the drive state machine (statusword, CiA 402) --------------------------------------
# name -> (mask, value) of the statusword; state_of() tries them in this order
STATES = dict(State402.SW_MASK)
SW_VOLTAGE = 0x0010            # bit 4 voltage enabled
SW_WARNING = 0x0080            # bit 7 warning
SW_REMOTE = 0x0200             # bit 9 remote (the controlword is processed)
SW_INTERNAL_LIMIT = 0x0800     # bit 11 internal limit active
SW_TARGET_FOLLOWED = 0x1000    # bit 12 in CST/CSV: the drive follows the target


def state_of(statusword: int) -> str:
    """The state a statusword shows ('OPERATION ENABLED', ...; 'UNKNOWN' for none)."""
    for name, (mask, value) in STATES.items():
        if statusword & mask == value:
            return name
    return "UNKNOWN"


# -- controlword commands (CiA 402 table: name -> (mask, value) and the word sent) ------
CW = {
    "SHUTDOWN": State402.CW_SHUTDOWN,                      # 0x06: -> Ready to switch on
    "SWITCH ON": State402.CW_SWITCH_ON,                    # 0x07: -> Switched on
    "ENABLE OPERATION": State402.CW_OPERATION_ENABLED,     # 0x0F: -> Operation enabled
    "DISABLE OPERATION": State402.CW_SWITCH_ON,            # 0x07 from Operation enabled
    "DISABLE VOLTAGE": State402.CW_DISABLE_VOLTAGE,        # 0x00: -> Switch on disabled
    "QUICK STOP": State402.CW_QUICK_STOP,                  # 0x02: -> Quick stop active
    "HOLD QUICK STOP": 0x000B,                             # 0x0B: quick stop, stays there
    "FAULT RESET": State402.CW_SWITCH_ON_DISABLED,         # 0x80: rising edge of bit 7
}
_COMMANDS = (   # (mask, value, command) in the order CiA 402 decodes them
    (0x0082, 0x0000, "DISABLE VOLTAGE"),
    (0x0086, 0x0002, "QUICK STOP"),
    (0x0087, 0x0006, "SHUTDOWN"),
    (0x008F, 0x0007, "SWITCH ON"),                          # also DISABLE OPERATION
    (0x008F, 0x000F, "ENABLE OPERATION"),                   # also SWITCH ON + ENABLE
)


def command_of(controlword: int) -> str | None:
    """The device control command a controlword carries (bit 7, fault reset, is an edge
    and is judged by the drive separately); None for an undefined combination."""
    for mask, value, name in _COMMANDS:
        if controlword & mask == value:
            return name
    return None


# -- modes of operation (0x6060 / 0x6061) and their 0x6502 bits --------------------------
MODES = dict(OperationMode.CODE2NAME)                 # 10 -> 'CYCLIC SYNCHRONOUS TORQUE'
MODE_SUPPORTED_BIT = {code: OperationMode.SUPPORTED[name] for code, name in MODES.items()
                      if name in OperationMode.SUPPORTED}

# -- EMCY -------------------------------------------------------------------------------
# what an active EMCY means for the rig's status nibble: code -> (kind); first match wins
EMCY_CLASS = (
    (0xFF00, 0x8100, "communication"),   # 0x81xx CAN overrun, passive, heartbeat, bus-off
    (0xFF00, 0x8200, "communication"),   # 0x82xx protocol: 0x8210 PDO length, 0x8250 RPDO timeout
    (0xF000, 0x2000, "protection"),      # current
    (0xF000, 0x3000, "protection"),      # voltage
    (0xF000, 0x4000, "protection"),      # temperature
    (0xFF00, 0x5000, "protection"),      # device hardware
)


def emcy_text(code: int) -> str:
    """'0x8130 (Monitoring)': the code and the canopen package's description of it."""
    desc = EmcyError(code, 0, b"", 0.0).get_desc()
    return f"0x{code:04X}" + (f" ({desc})" if desc else "")


def abort_text(code: int) -> str:
    """An SDO abort code with the canopen package's description."""
    return str(SdoAbortedError(code))


# -- the PDO entries the rig maps ---------------------------------------------------------
@dataclass(frozen=True)
class PdoRole:
    """One standard object the rig maps into a PDO, what it carries and how it scales."""
    name: str            # the key in rig.yaml (`map: [statusword, ...]`)
    index: int
    subindex: int
    direction: str       # "rx": the drive receives it (RPDO), "tx": the drive sends it
    role: str            # controlword | target_torque | target_velocity | statusword |
                         # position | velocity | torque | mode_display
    unit: str            # the SI unit of the signal it becomes ("" for words)


ROLES = {r.name: r for r in (
    PdoRole("controlword", 0x6040, 0, "rx", "controlword", ""),
    PdoRole("target_torque", 0x6071, 0, "rx", "target_torque", "N m"),
    PdoRole("target_velocity", 0x60FF, 0, "rx", "target_velocity", "rad/s"),
    PdoRole("statusword", 0x6041, 0, "tx", "statusword", ""),
    PdoRole("position_actual", 0x6064, 0, "tx", "position", "rad"),
    PdoRole("velocity_actual", 0x606C, 0, "tx", "velocity", "rad/s"),
    PdoRole("torque_actual", 0x6077, 0, "tx", "torque", "N m"),
    PdoRole("mode_display", 0x6061, 0, "tx", "mode_display", ""),
)}
ROLE_BY_INDEX = {(r.index, r.subindex): r for r in ROLES.values()}

# struct format and size of the data types a PDO entry may have
TYPE_FORMAT = {dt.BOOLEAN: "B", dt.INTEGER8: "b", dt.UNSIGNED8: "B", dt.INTEGER16: "h",
               dt.UNSIGNED16: "H", dt.INTEGER32: "i", dt.UNSIGNED32: "I", dt.INTEGER64: "q",
               dt.UNSIGNED64: "Q", dt.REAL32: "f", dt.REAL64: "d"}
TYPE_BITS = {t: 8 * {"b": 1, "B": 1, "h": 2, "H": 2, "i": 4, "I": 4, "q": 8, "Q": 8, "f": 4,
                     "d": 8}[f] for t, f in TYPE_FORMAT.items()}
