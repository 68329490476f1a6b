"""Simulated CiA 402 drives: what a servo amplifier or inverter with a CANopen port does,
from the same EDS files the rig configures (configs/eds/*.eds).

Each ``SimDrive`` owns an object dictionary and an SDO server (canopen's LocalNode on a
network that only collects what it sends: no Notifier, no thread, no periodic task;
received frames are dispatched by ``receive`` in the caller's order, so lockstep runs are
deterministic) and does itself what LocalNode does not:

- NMT: boot-up message (0x700 + id, state 0) at power-on and after reset node / reset
  communication (reset node restores the whole dictionary, reset communication the
  0x1000-0x1FFF objects); pre-operational, operational, stopped. PDOs only while
  OPERATIONAL, SDO while pre-operational or operational.
- heartbeat producer (0x1017 ms, from its boot) and consumer (0x1016:1, the rig's node and
  time; watched from the first heartbeat received), RPDO deadline (RPDO event timer
  0x1400:05; watched from the first RPDO received): a timeout is EMCY 0x8130 (heartbeat)
  or 0x8250 (RPDO timeout) and the abort connection option 0x6007: 0 no action (the last
  target torque stays), 1 fault, 2 disable voltage (torque off), 3 quick stop (0x605A
  5..8: stay in Quick stop active holding the motor angle with rig.sim.devices.hold_torque;
  1..4: the stop is taken as done at once, Switch on disabled). Leaving OPERATIONAL while
  enabled (NMT stop, pre-operational, reset) takes the same reaction. When the watched
  heartbeat returns, the drive sends the error-reset EMCY (code 0) unless it is in Fault.
- the CiA 402 state machine with its transitions (rig.canopen.objects: the canopen
  package's tables): shutdown 2/6/8, switch on 3 (with enable operation: 3 then 4),
  enable operation 4/16, disable operation 5, disable voltage 7/9/10/12, quick stop
  7/10/11, fault 13/14 and fault reset 15 on the rising edge of controlword bit 7. Torque
  only in Operation enabled (or a quick stop's hold).
- SYNC (0x1005): synchronous RPDO data received since the last SYNC takes effect at it
  (CST), the actual values are sampled at it and the TPDOs whose transmission type n
  divides the SYNC count go out after it; event-driven RPDOs (type 254/255, profile
  torque) take effect on receipt.
- a trip (hardware protection: ``trip``): Fault, 0x603F and the error register set, EMCY
  with the code (0x2310 over-current unless told); a persisting one faults again at the
  fault reset. ``sto`` (safe torque off input): the drive refuses Operation enabled.

Scaling is the drive's own, from its dictionary (0x6076 rated torque, 0x6072 max torque,
0x6091 gear, 0x6092 feed): what the start-up wrote is what it uses, so a wrong value shows.

``SimDrives`` plays several drives as the DBC devices of rig/sim/devices.py are played:
``receive(frames, t)`` (their command()), ``check_watchdogs(t)``, ``feedback(sensors)``,
``torques()``, ``trip(name, reason)``, plus ``transmit()`` for what they send.
"""
from __future__ import annotations

import logging
import math
import struct
from typing import Iterable

import can
import canopen
from canopen.objectdictionary import ODArray, ODRecord

from rig.canopen.config import DeviceSignals, Scaling
from rig.canopen.eds import load_eds
from rig.canopen.objects import (EMCY_BASE, HEARTBEAT_BASE, NMT, NMT_ID, SDO_RX_BASE,
                                 SW_INTERNAL_LIMIT, SW_REMOTE, SW_TARGET_FOLLOWED,
                                 SW_VOLTAGE, SYNC_ID, TYPE_FORMAT, command_of)
from rig.sim.devices import HoldConfig, hold_torque

__all__ = ["SimDrive", "SimDrives", "STATUSWORD", "EMCY_HEARTBEAT", "EMCY_RPDO_TIMEOUT",
           "EMCY_OVERCURRENT", "EMCY_PDO_LENGTH"]

EMCY_HEARTBEAT = 0x8130       # life guard / heartbeat error
EMCY_RPDO_TIMEOUT = 0x8250    # RPDO timeout
EMCY_PDO_LENGTH = 0x8210      # PDO not processed due to length error
EMCY_OVERCURRENT = 0x2310     # continuous over-current (device output side)
INIT, PREOP, OPERATIONAL, STOPPED = 0, 127, 5, 4
OE, QSA, SOD, RTSO, SO = ("OPERATION ENABLED", "QUICK STOP ACTIVE", "SWITCH ON DISABLED",
                          "READY TO SWITCH ON", "SWITCHED ON")
FAULT, FRA, NRTSO = "FAULT", "FAULT REACTION ACTIVE", "NOT READY TO SWITCH ON"
STATUSWORD = {NRTSO: 0x0000, SOD: 0x0040, RTSO: 0x0021, SO: 0x0023, OE: 0x0027, QSA: 0x0007,
              FRA: 0x000F, FAULT: 0x0008}
# (state, command) -> next state (CiA 402 transitions; enable operation from Ready to
# switch on is "switch on + enable operation": 3 then 4)
TRANSITIONS = {
    (SOD, "SHUTDOWN"): RTSO,                                            # 2
    (RTSO, "SWITCH ON"): SO, (RTSO, "ENABLE OPERATION"): OE,            # 3, 3 + 4
    (SO, "ENABLE OPERATION"): OE,                                       # 4
    (OE, "SWITCH ON"): SO,                                              # 5 disable operation
    (SO, "SHUTDOWN"): RTSO,                                             # 6
    (RTSO, "DISABLE VOLTAGE"): SOD, (RTSO, "QUICK STOP"): SOD,          # 7
    (OE, "SHUTDOWN"): RTSO,                                             # 8
    (OE, "DISABLE VOLTAGE"): SOD,                                       # 9
    (SO, "DISABLE VOLTAGE"): SOD, (SO, "QUICK STOP"): SOD,              # 10
    (OE, "QUICK STOP"): QSA,                                            # 11
    (QSA, "DISABLE VOLTAGE"): SOD,                                      # 12
}
_COMM_RANGE = range(0x1000, 0x2000)
_TWO_PI = 2 * math.pi


class _Outbox(canopen.Network):
    """A canopen network that keeps what its nodes send (no bus, no thread)."""

    def __init__(self):
        super().__init__(bus=None)
        self.out: list[tuple[int, bytes]] = []

    def send_message(self, can_id: int, data, remote: bool = False) -> None:
        self.out.append((can_id, bytes(data)))

    def send_periodic(self, can_id, data, period, remote=False):
        return _NoTask()            # the drive produces its heartbeat itself, in step


class _NoTask:
    def stop(self) -> None:
        pass

    def update(self, data) -> None:
        pass


class _Pdo:
    """One PDO as the drive's dictionary maps it."""
    __slots__ = ("number", "cob_id", "trans_type", "event_timer", "length", "struct",
                 "entries", "count", "last_rx")

    def __init__(self, number, cob_id, trans_type, event_timer, entries, fmt):
        self.number, self.cob_id, self.trans_type = number, cob_id, trans_type
        self.event_timer = event_timer          # ms (RPDO deadline)
        self.entries = entries                  # ((index, subindex), ...)
        self.struct = struct.Struct("<" + fmt)
        self.length = self.struct.size
        self.count = 0                          # SYNCs since the last transmission
        self.last_rx = None                     # time of the last RPDO (deadline)


class SimDrive:
    """One simulated CiA 402 drive on the bus (module docstring)."""

    def __init__(self, name: str, eds_path: str, node_id: int, signals: DeviceSignals,
                 hold: HoldConfig | None = None):
        self.name, self.node_id, self.signals = name, node_id, signals
        self.label = f"{name} (node {node_id})"
        self.hold_cfg = hold or HoldConfig()
        self.eds = load_eds(eds_path, node_id)
        self.net = _Outbox()
        logging.getLogger("canopen").setLevel(logging.ERROR)
        self.node = canopen.LocalNode(node_id, self.eds.fresh_od())
        self.net.add_node(self.node)
        self.net.unsubscribe(NMT_ID, self.node.nmt.on_command)   # NMT is ours
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._write)
        self.out: list[can.Message] = []
        self.events: list[str] = []
        self.t = 0.0
        self.nmt = INIT
        self.state = NRTSO
        self.controlword = 0
        self.mode = 0
        self.target_torque = 0                  # per mille (applied)
        self.target_velocity = 0
        self.pending: dict[int, int] = {}       # synchronous RPDO data until the next SYNC
        self.error_code = 0                     # 0x603F
        self.error_register = 0                 # 0x1001
        self.limited = False                    # the target was clamped to 0x6072
        self.sto = False                        # safe torque off input active: the drive
                                                # cannot enter Operation enabled
        self.fault_cause = 0                    # a trip that persists: a fault reset
                                                # faults again with this code
        self.holding = False
        self.theta_hold = 0.0
        self.sensed: dict = {}
        self.sample: dict[tuple[int, int], int] = {}
        self.rpdos: list[_Pdo] = []
        self.tpdos: list[_Pdo] = []
        self._rpdo_by_id: dict[int, _Pdo] = {}
        self.hb_next = math.inf
        self.hb_watch: tuple[int, float] | None = None   # (producer id, timeout s)
        self.hb_last = None                     # time of the last watched heartbeat
        self.hb_lost = False
        self.rpdo_lost = False
        self.sync_count = 0
        self._wants = frozenset()
        self._scaling()
        self._listen()

    # -- the object dictionary -----------------------------------------------------------
    def _od(self, index: int, subindex: int = 0):
        """The current value of an object (what an SDO upload would give)."""
        return self._var(index, subindex).decode_raw(self.node.get_data(index, subindex))

    def _var(self, index: int, subindex: int):
        obj = self.node.object_dictionary[index]
        return obj[subindex] if isinstance(obj, (ODRecord, ODArray)) else obj

    def _read(self, index: int, subindex: int, od):
        """Live objects for SDO uploads."""
        if index == 0x6041:
            return self.statusword
        if index == 0x6061:
            return self.mode
        if index == 0x6040:
            return self.controlword
        if index == 0x603F:
            return self.error_code
        if index == 0x1001:
            return self.error_register
        if index in (0x6063, 0x6064, 0x606C, 0x6077):
            return self._actual(index)
        return None

    def _write(self, index: int, subindex: int, od, data: bytes) -> None:
        """SDO downloads that act at once (LocalNode stores the value after this)."""
        value = od.decode_raw(data)
        self.node.data_store.setdefault(index, {})[subindex] = bytes(data)  # (read below)
        self._apply(index, subindex, value)
        if index == 0x1017:
            self.hb_next = self.t + value / 1000.0 if value else math.inf
        elif index == 0x1016:
            self._consumer()
        elif index in (0x6076, 0x6072, 0x6091, 0x6092):
            self._scaling()

    def _scaling(self) -> None:
        self.scale = Scaling(rated_torque_mNm=self._od(0x6076),
                             max_torque_permille=self._od(0x6072),
                             gear=(self._od(0x6091, 1), self._od(0x6091, 2)),
                             feed=(self._od(0x6092, 1), self._od(0x6092, 2)))

    # -- NMT ---------------------------------------------------------------------------
    def power_on(self, t: float = 0.0) -> None:
        """Switched on: initialisation, boot-up message, pre-operational."""
        self.t = t
        self.node.data_store.clear()
        self._scaling()
        self._boot(t)

    def _boot(self, t: float) -> None:
        self.nmt = PREOP
        if self.state in (NRTSO, FRA):
            self.state = SOD if self.state == NRTSO else FAULT
        self._send(HEARTBEAT_BASE + self.node_id, b"\x00", t)
        hb = self._od(0x1017)
        self.hb_next = t + hb / 1000.0 if hb else math.inf
        self.hb_last, self.hb_lost, self.rpdo_lost = None, False, False
        self._consumer()

    def _nmt(self, cs: int, t: float) -> None:
        was = self.nmt
        if cs == NMT["OPERATIONAL"]:
            self._map_pdos()
            self.nmt = OPERATIONAL
        elif cs == NMT["STOPPED"]:
            self.nmt = STOPPED
        elif cs == NMT["PRE-OPERATIONAL"]:
            self.nmt = PREOP
        elif cs in (NMT["RESET"], NMT["RESET COMMUNICATION"]):
            if cs == NMT["RESET"]:
                self.node.data_store.clear()
                self.state = FAULT if self.state in (FAULT, FRA) else NRTSO
                self.mode = self.target_torque = self.target_velocity = 0
                self.holding = False
            else:
                for index in [i for i in self.node.data_store if i in _COMM_RANGE]:
                    del self.node.data_store[index]
            self._scaling()
            self.rpdos, self.tpdos, self._rpdo_by_id = [], [], {}
            self._listen()
            if was == OPERATIONAL and self.state in (OE, QSA):
                self._abort("NMT reset", t)
            self._boot(t)
            return
        else:
            return
        if was == OPERATIONAL and self.nmt != OPERATIONAL and self.state == OE:
            self._abort(f"NMT {'stopped' if self.nmt == STOPPED else 'pre-operational'}", t)

    def _consumer(self) -> None:
        entry = self._od(0x1016, 1) if self.eds.variable(0x1016, 1) is not None else 0
        node, ms = (entry >> 16) & 0x7F, entry & 0xFFFF
        self.hb_watch = (HEARTBEAT_BASE + node, ms / 1000.0) if node and ms else None
        self._listen()

    def _listen(self) -> None:
        """The COB-IDs this drive listens to now (``wants``)."""
        ids = {NMT_ID, SDO_RX_BASE + self.node_id, SYNC_ID, *self._rpdo_by_id}
        if self.hb_watch:
            ids.add(self.hb_watch[0])
        self._wants = frozenset(ids)

    def _map_pdos(self) -> None:
        """The PDOs as the dictionary maps them now (at NMT start)."""
        self.rpdos = self._pdos(0x1400, 0x1600)
        self.tpdos = self._pdos(0x1800, 0x1A00)
        self._rpdo_by_id = {p.cob_id: p for p in self.rpdos}
        self._consumer()
        self.sync_count = 0

    def _pdos(self, comm0: int, map0: int) -> list[_Pdo]:
        out = []
        n = 0
        while self.eds.variable(comm0 + n, 1) is not None:
            cob = self._od(comm0 + n, 1)
            if not cob & 0x80000000:
                trans = self._od(comm0 + n, 2)
                timer = self._od(comm0 + n, 5) if self.eds.variable(comm0 + n, 5) else 0
                entries, fmt = [], ""
                for k in range(1, self._od(map0 + n, 0) + 1):
                    m = self._od(map0 + n, k)
                    index, sub = m >> 16, (m >> 8) & 0xFF
                    entries.append((index, sub))
                    fmt += TYPE_FORMAT[self._var(index, sub).data_type]
                out.append(_Pdo(n + 1, cob & 0x7FF, trans, timer, tuple(entries), fmt))
            n += 1
        return out

    # -- the state machine -----------------------------------------------------------------
    @property
    def statusword(self) -> int:
        sw = STATUSWORD[self.state] | SW_REMOTE | (0 if self.sto else SW_VOLTAGE)
        if self.state == OE:
            sw |= SW_TARGET_FOLLOWED
            if self.limited:
                sw |= SW_INTERNAL_LIMIT
        return sw

    @property
    def enabled(self) -> bool:
        """Torque applied (Operation enabled, or a quick stop's hold)."""
        return self.state == OE or (self.state == QSA and self.holding)

    def _control(self, cw: int) -> None:
        """A controlword takes effect (at once from SDO or an event RPDO, at SYNC from a
        synchronous RPDO)."""
        rising = cw & 0x80 and not self.controlword & 0x80
        self.controlword = cw
        if self.state == FAULT:
            if rising:
                if self.fault_cause:
                    self._fault(self.fault_cause, "fault reset, the cause persists", self.t)
                    return
                self.state = SOD
                self.error_code = self.error_register = 0
                self._emcy(0, self.t)
                self.events.append(f"{self.label}: fault reset")
            return
        if self.state in (FRA, NRTSO):
            return
        cmd = command_of(cw)
        if self.state == QSA and cmd == "ENABLE OPERATION":
            nxt = OE if 5 <= self._od(0x605A) <= 8 else None            # 16
        else:
            nxt = TRANSITIONS.get((self.state, cmd))
        if nxt is None or nxt == self.state or (nxt == OE and self.sto):
            return
        if nxt == QSA:
            self._quick_stop()
            return
        self.state = nxt
        self.holding = False

    def _quick_stop(self) -> None:
        code = self._od(0x605A)
        if 5 <= code <= 8 and "theta" in self.sensed:
            self.state, self.holding = QSA, True
            self.theta_hold = self.sensed["theta"]
        else:                   # the stop ramp taken as done at once: torque off
            self.state, self.holding = SOD, False

    def _abort(self, why: str, t: float) -> None:
        """The abort connection option (0x6007) after a lost link, while enabled."""
        code = self._od(0x6007)
        if self.state != OE:
            return
        if code == 1:
            self._fault(self._lost_code(why), f"lost link ({why})", t)
        elif code == 2:
            self.state, self.holding = SOD, False
        elif code == 3:
            self._quick_stop()
        what = {0: "no action (keeps its torque)", 1: "fault", 2: "disable voltage (torque off)",
                3: "quick stop (holds)" if self.holding else "quick stop (torque off)"}
        self.events.append(f"{self.label}: {why}: abort connection option {code}, "
                           f"{what.get(code, 'vendor-specific: no action')}")

    @staticmethod
    def _lost_code(why: str) -> int:
        return EMCY_RPDO_TIMEOUT if "RPDO" in why else EMCY_HEARTBEAT

    def _fault(self, code: int, why: str, t: float) -> None:
        """Fault reaction (0x605E taken as: disable the drive function) and Fault."""
        self.state, self.holding = FAULT, False
        self.error_code = code
        self.error_register = 0x01 | (0x02 if code & 0xF000 == 0x2000 else
                                      0x04 if code & 0xF000 == 0x3000 else
                                      0x08 if code & 0xF000 == 0x4000 else
                                      0x10 if code & 0xFF00 in (0x8100, 0x8200) else 0)
        self._emcy(code, t)
        self.events.append(f"{self.label}: fault 0x{code:04X} ({why}), torque off")

    def trip(self, reason: str = "injected fault", code: int = EMCY_OVERCURRENT,
             t: float | None = None, persist: bool = False) -> None:
        """Hardware protection fired: Fault with ``code`` in 0x603F and an EMCY;
        ``persist``: the cause stays (a fault reset faults again)."""
        if persist:
            self.fault_cause = code
        if self.state != FAULT:
            self._fault(code, f"tripped: {reason}", self.t if t is None else t)

    # -- frames ------------------------------------------------------------------------------
    def receive(self, msg: can.Message, t: float) -> None:
        """One frame from the bus (the caller filters by ``wants``)."""
        self.t = t
        cob, data = msg.arbitration_id, msg.data
        if cob == NMT_ID:
            if len(data) == 2 and data[1] in (0, self.node_id) and self.nmt != INIT:
                self._nmt(data[0], t)
        elif cob == SDO_RX_BASE + self.node_id:
            if self.nmt in (PREOP, OPERATIONAL) and len(data) == 8:
                self.node.sdo.on_request(cob, data, t)
                self._flush(t)
        elif self.nmt != OPERATIONAL:
            if self.hb_watch and cob == self.hb_watch[0]:
                self._heartbeat_seen(t)
        elif cob == SYNC_ID:
            self._sync(t)
        elif cob in self._rpdo_by_id:
            self._rpdo(self._rpdo_by_id[cob], data, t)
        elif self.hb_watch and cob == self.hb_watch[0]:
            self._heartbeat_seen(t)

    def _heartbeat_seen(self, t: float) -> None:
        self.hb_last = t
        if self.hb_lost:
            self.hb_lost = False
            if self.state != FAULT and not self.rpdo_lost:
                self._emcy(0, t)

    def _rpdo(self, p: _Pdo, data, t: float) -> None:
        if len(data) != p.length:
            self._emcy(EMCY_PDO_LENGTH, t)
            return
        p.last_rx = t
        if self.rpdo_lost:
            self.rpdo_lost = False
            if self.state != FAULT and not self.hb_lost:
                self._emcy(0, t)
        values = p.struct.unpack(data)
        if p.trans_type <= 240:         # synchronous: takes effect at the next SYNC
            for (index, _), v in zip(p.entries, values):
                self.pending[index] = v
        else:
            for (index, sub), v in zip(p.entries, values):
                self._apply(index, sub, v)

    def _apply(self, index: int, sub: int, v: int) -> None:
        """A drive object written (SDO, an event RPDO, or a synchronous one at SYNC)."""
        if index == 0x6040:
            self._control(v)
        elif index == 0x6071:
            self.target_torque = v
        elif index == 0x60FF:
            self.target_velocity = v
        elif index == 0x6060:
            self.mode = v

    def _sync(self, t: float) -> None:
        """Synchronous targets take effect, actual values sampled, TPDOs out."""
        pending = self.pending
        if pending:
            # the controlword last: a target received with "enable operation" applies with it
            for index in [i for i in pending if i != 0x6040]:
                self._apply(index, 0, pending[index])
            if 0x6040 in pending:
                self._control(pending[0x6040])
            pending.clear()
        self.sync_count += 1
        for p in self.tpdos:
            if p.trans_type <= 240:
                p.count += 1
                if p.count >= max(p.trans_type, 1):
                    p.count = 0
                    self._send(p.cob_id, p.struct.pack(*[self._value(i, s) for i, s in p.entries]),
                               t)

    def _value(self, index: int, sub: int) -> int:
        """A mapped object's value at this SYNC."""
        if index == 0x6041:
            return self.statusword
        if index == 0x6061:
            return self.mode
        if index in (0x6063, 0x6064, 0x606C, 0x6077):
            return self._actual(index)
        return self._od(index, sub)

    def _actual(self, index: int) -> int:
        s, sc, sig = self.sensed, self.scale, self.signals
        if index in (0x6063, 0x6064):
            raw = round(s.get("theta", 0.0) / sc.rad_per_position_unit)
            return ((raw + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)      # the counter wraps
        if index == 0x606C:
            return round(s.get("omega", 0.0) / sc.rad_s_per_velocity_unit)
        T = round(s.get("torque", 0.0) / sc.Nm_per_permille)
        return max(-32768, min(32767, T))

    def _emcy(self, code: int, t: float) -> None:
        self._send(EMCY_BASE + self.node_id,
                   struct.pack("<HB5s", code, self.error_register, b""), t)

    def _send(self, cob: int, data: bytes, t: float) -> None:
        self.out.append(can.Message(timestamp=t, arbitration_id=cob, is_extended_id=False,
                                    data=data, check=False))

    def _flush(self, t: float) -> None:
        for cob, data in self.net.out:
            self._send(cob, data, t)
        self.net.out.clear()

    # -- the cycle ---------------------------------------------------------------------
    def check_watchdogs(self, t: float) -> None:
        """Heartbeat consumer and RPDO deadline; the heartbeat producer."""
        self.t = t
        if self.nmt == INIT:
            return
        while t >= self.hb_next - 1e-9:
            self._send(HEARTBEAT_BASE + self.node_id, bytes([self.nmt]), self.hb_next)
            period = self._od(0x1017) / 1000.0
            self.hb_next = self.hb_next + period if period else math.inf
        if self.nmt != OPERATIONAL:
            return
        if (self.hb_watch and self.hb_last is not None and not self.hb_lost
                and t - self.hb_last > self.hb_watch[1] + 1e-9):
            self.hb_lost = True
            self._emcy(EMCY_HEARTBEAT, t)
            self._abort(f"heartbeat of node {self.hb_watch[0] - HEARTBEAT_BASE} lost for "
                        f"{1e3 * (t - self.hb_last):.0f} ms (0x1016: {1e3 * self.hb_watch[1]:g} ms)",
                        t)
        if not self.rpdo_lost:
            for p in self.rpdos:
                if p.event_timer and p.last_rx is not None and \
                        t - p.last_rx > p.event_timer / 1000.0 + 1e-9:
                    self.rpdo_lost = True
                    self._emcy(EMCY_RPDO_TIMEOUT, t)
                    self._abort(f"RPDO{p.number} timeout after {1e3 * (t - p.last_rx):.0f} ms "
                                f"(event timer {p.event_timer} ms)", t)
                    break

    def feedback(self, sensors: dict) -> None:
        """The plant's values at the drive's motor (read at SYNC and by the hold)."""
        sig = self.signals
        self.sensed = {"theta": sensors.get(sig.theta, 0.0), "omega": sensors.get(sig.omega, 0.0),
                       "torque": sensors.get(sig.torque_act, 0.0)}

    def torque(self) -> float:
        """The torque the drive applies [N m]."""
        self.limited = False
        if self.state == OE:
            m = self.scale.max_torque_permille
            p = self.target_torque
            if p > m or p < -m:
                p, self.limited = (m if p > 0 else -m), True
            return p * self.scale.Nm_per_permille
        if self.state == QSA and self.holding:
            s = self.sensed
            return hold_torque(self.hold_cfg, self.theta_hold, s.get("theta", 0.0),
                               s.get("omega", 0.0))
        return 0.0

    def transmit(self) -> list[can.Message]:
        out, self.out = self.out, []
        return out

    def wants(self) -> frozenset:
        """The COB-IDs this drive listens to now."""
        return self._wants


class SimDrives:
    """Several simulated CiA 402 drives, played like rig/sim/devices.py's SimDevices."""

    def __init__(self, drives: Iterable[SimDrive]):
        self.devices = {d.name: d for d in drives}
        self.events: list[str] = []

    @classmethod
    def from_config(cls, cfg, hold: HoldConfig | None = None, power_on: bool = True,
                    t: float = 0.0) -> "SimDrives":
        """The CiA 402 drives of a rig.canopen.config.CanopenConfig (which hardware is
        plugged in: name, EDS, node id), switched on at ``t``."""
        sims = cls(SimDrive(d.name, d.eds.path, d.node_id, d.signals, hold) for d in cfg.cia402)
        if power_on:
            for d in sims.devices.values():
                d.power_on(t)
        return sims

    def receive(self, frames: Iterable[can.Message], t: float) -> None:
        for msg in frames:
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                continue
            cob = msg.arbitration_id
            for d in self.devices.values():
                if cob in d._wants:
                    d.receive(msg, t)

    def check_watchdogs(self, t: float) -> None:
        for d in self.devices.values():
            d.check_watchdogs(t)

    def feedback(self, sensors: dict) -> None:
        for d in self.devices.values():
            d.feedback(sensors)

    def torques(self) -> dict[str, float]:
        return {name: d.torque() for name, d in self.devices.items()}

    def trip(self, name: str, reason: str, code: int = EMCY_OVERCURRENT) -> None:
        self.devices[name].trip(reason, code)

    def transmit(self) -> list[can.Message]:
        out: list[can.Message] = []
        for d in self.devices.values():
            out += d.transmit()
            if d.events:
                self.events += d.events
                d.events = []
        return out


def run_startup_lockstep(startups, sims: SimDrives, dt: float = 1e-3, t0: float = 0.0,
                         max_s: float = 30.0) -> float:
    """Lockstep: step every rig.canopen.startup.Startup once per cycle of ``dt`` against
    the simulated drives (frames sent in a cycle reach the drives in it, their answers the
    start-ups in the next) until all are done; returns the time reached."""
    t, inbox = t0, sims.transmit()
    startups = list(startups)
    while not all(s.done for s in startups) and t - t0 < max_s:
        out = []
        for s in startups:
            out += s.step(t, inbox)
        sims.receive(out, t)
        sims.check_watchdogs(t)
        inbox = sims.transmit()
        t = round(t + dt, 9)
    return t
