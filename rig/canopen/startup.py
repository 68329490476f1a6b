"""The start-up of the CiA 402 drives on one bus (IDLE -> ARMED): an explicit state machine
over frames, stepped by its caller, so that the real-time rig and the lockstep simulator
run the same code.

    st = Startup(cfg, "drives")               # cfg: rig.canopen.config.CanopenConfig
    while not st.done:
        out = st.step(now, frames_received)   # frames to send now (can.Message)
    st.ok, st.errors, st.lines                # the rig arms only when st.ok

Lockstep: the scheduler calls ``step(t, frames)`` once per cycle with what the simulated
drives sent (rig.sim.cia402.run_startup_lockstep); real time: ``run_startup(st, bus)``
drains a python-can bus and steps with the monotonic clock. No thread, no canopen
Network: the canopen package gives the object dictionary (the EDS), the data types and
the tables of the state machine, SDO and NMT (rig.canopen.objects).

Per drive, in this order (drives in parallel, each on its own SDO channel):
 1. NMT reset communication, then its boot-up message (``canopen.timeouts.boot_ms``);
 2. identity: 0x1000 device type and 0x1018 vendor / product code against the EDS;
 3. every configured object (DriveConfig.objects) written by SDO, then each read back:
    a mismatch or an SDO abort is one line naming node, object and values;
 4. NMT start, confirmed by a heartbeat in OPERATIONAL (``state_ms``);
 5. CiA 402 to Operation enabled over SDO: a drive in Fault gets one fault reset
    (0x0000 then 0x0080: the rising edge of bit 7) with its 0x603F code in the log, then
    shutdown (0x06), switch on (0x07), enable operation (0x0F), each confirmed by the
    statusword within ``state_ms``.
An SDO timeout is ``sdo_ms``. An unasked SDO answer from a node while its start-up runs
means two devices answer to one node id, a boot-up after its first SDO answer that the
drive restarted: both refused (a boot-up before it, e.g. a drive switched on just as the
reset went out, is logged and ignored). Every refusal is one
line in ``errors`` (``error`` the first); ``lines`` says what was done.
"""
from __future__ import annotations

import struct
import time
from dataclasses import dataclass
from typing import Callable, Generator, Iterable

import can

from rig.canopen.config import CanopenConfig, DriveConfig
from rig.canopen.eds import object_label
from rig.canopen.objects import (CW, NMT, NMT_ID, NMT_STATE_CODES,
                                 abort_text, emcy_text, state_of)

__all__ = ["Startup", "StartupRefused", "run_startup"]

SDO = struct.Struct("<BHB")
OE, SOD, RTSO, SO = "OPERATION ENABLED", "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON"
QSA, FAULT, FRA, NRTSO = ("QUICK STOP ACTIVE", "FAULT", "FAULT REACTION ACTIVE",
                          "NOT READY TO SWITCH ON")
# the walk to Operation enabled: state -> (command, the state it leads to)
WALK = {SOD: ("SHUTDOWN", RTSO), RTSO: ("SWITCH ON", SO), SO: ("ENABLE OPERATION", OE),
        QSA: ("DISABLE VOLTAGE", SOD)}


class StartupRefused(Exception):
    """One line: why a drive cannot be armed."""


@dataclass
class _Wait:
    """What a drive's start-up waits for: frames to send, a matcher, a timeout."""
    send: list[tuple[int, bytes]]
    match: Callable[[int, bytes], object]      # (cob, data) -> result, or None: not it
    timeout_s: float
    timeout: str                                # the line when it does not come


class _Program:
    """One drive's start-up: a generator of waits, advanced by frames and time."""

    def __init__(self, st: "Startup", d: DriveConfig):
        self.st, self.d = st, d
        self.gen = st._run(d)
        self.wait: _Wait | None = None
        self.deadline = 0.0
        self.done = False
        self.error: str | None = None
        self.booted = False
        self.answered = 0               # SDO answers taken

    def advance(self, value, now: float, out: list) -> None:
        try:
            self.wait = self.gen.send(value)
        except StopIteration:
            self.wait, self.done = None, True
            return
        except StartupRefused as exc:
            self.fail(str(exc))
            return
        self.deadline = now + self.wait.timeout_s
        out.extend(self.wait.send)

    def fail(self, line: str) -> None:
        self.error, self.done, self.wait = line, True, None
        self.gen.close()


class Startup:
    """The start-up of the CiA 402 drives on ``bus`` (module docstring)."""

    def __init__(self, cfg: CanopenConfig, bus: str):
        self.cfg, self.bus, self.to = cfg, bus, cfg.timeouts
        self.now = 0.0
        self._progs = [_Program(self, d) for d in cfg.on_bus(bus)]
        self._by_sdo = {p.d.sdo_ids[1]: p for p in self._progs}
        self._by_hb = {p.d.heartbeat_id: p for p in self._progs}
        self._started = False
        self.lines: list[str] = []

    @property
    def done(self) -> bool:
        return all(p.done for p in self._progs)

    @property
    def ok(self) -> bool:
        return self.done and not self.errors

    @property
    def errors(self) -> list[str]:
        return [p.error for p in self._progs if p.error]

    @property
    def error(self) -> str | None:
        e = self.errors
        return e[0] if e else None

    def step(self, now: float, frames: Iterable[can.Message] = ()) -> list[can.Message]:
        """Take ``frames``, advance every drive's start-up, give the frames to send."""
        self.now = now
        out: list[tuple[int, bytes]] = []
        if not self._started:   # what came before the first command is not an answer
            self._started = True
            for p in self._progs:
                p.advance(None, now, out)
            frames = ()
        for msg in frames:
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                continue
            cob, data = msg.arbitration_id, bytes(msg.data)
            taken = False
            for p in self._progs:
                if p.wait is not None:
                    r = p.wait.match(cob, data)
                    if r is not None:
                        taken = True
                        if cob == p.d.sdo_ids[1]:
                            p.answered += 1
                        p.advance(r, now, out)
            if not taken:
                self._unasked(cob, data)
        for p in self._progs:
            if p.wait is not None and now > p.deadline + 1e-9:
                p.fail(p.wait.timeout)
        return [can.Message(timestamp=now, arbitration_id=cob, is_extended_id=False,
                            data=data, check=False) for cob, data in out]

    def _unasked(self, cob: int, data: bytes) -> None:
        """A frame no start-up waited for: a second device answering to a node id?"""
        p = self._by_hb.get(cob)
        if p is not None and p.booted and not p.done and data[:1] == b"\x00":
            if not p.answered:      # a boot-up of its own that crossed the reset: no harm yet
                self.lines.append(f"{p.d.label} on bus {self.bus}: a second boot-up before "
                                  "its first SDO answer (ignored)")
                return
            p.fail(f"{p.d.label} on bus {self.bus}: boot-up again during its start-up: the "
                   f"drive restarted (or a second device has node id {p.d.node_id})")
            return
        p = self._by_sdo.get(cob)
        if p is not None and not p.done:
            p.fail(f"{p.d.label} on bus {self.bus}: an SDO answer nobody asked for "
                   f"({data.hex()}): two devices with node id {p.d.node_id}?")

    # -- the program of one drive ------------------------------------------------------
    def _run(self, d: DriveConfig) -> Generator[_Wait, object, None]:
        to, label = self.to, f"{d.label} on bus {self.bus}"
        prog = next(p for p in self._progs if p.d is d)
        hb = d.heartbeat_id
        yield _Wait([(NMT_ID, bytes([NMT["RESET COMMUNICATION"], d.node_id]))],
                    lambda c, x: True if c == hb and x[:1] == b"\x00" else None, to.boot_s,
                    f"{label}: no boot-up within {to.boot_s * 1e3:g} ms of NMT reset "
                    f"communication (canopen.timeouts.boot_ms)")
        prog.booted = True
        # identity
        eds = d.eds
        for index, sub, expect, what in ((0x1000, 0, eds.default(0x1000), "device type"),
                                         (0x1018, 1, eds.vendor_number, "vendor ID"),
                                         (0x1018, 2, eds.product_number, "product code")):
            if expect is None or eds.variable(index, sub) is None:
                continue
            value = yield from self._read(d, index, sub)
            if value != expect:
                raise StartupRefused(f"{label}: {what} {object_label(index, sub)} is "
                                     f"0x{value:08X}, {eds.path} says 0x{expect:08X}: not the "
                                     f"drive configured")
        # every object written, then read back
        for o in d.objects:
            if o.writable:
                yield from self._write(d, o.index, o.subindex, o.value, o.key)
        final: dict[tuple[int, int], object] = {}
        for o in d.objects:
            final[(o.index, o.subindex)] = o
        for (index, sub), o in final.items():
            value = yield from self._read(d, index, sub)
            if value != o.value:
                how = "after writing" if o.writable else "(read-only), configured"
                raise StartupRefused(f"{label}: {o.label} reads back {value} {how} {o.value} "
                                     f"({o.key})")
        self.lines.append(f"{label}: {len(d.objects)} objects written, {len(final)} read back")
        # NMT start, confirmed by the heartbeat
        op = NMT_STATE_CODES["OPERATIONAL"]
        yield _Wait([(NMT_ID, bytes([NMT["OPERATIONAL"], d.node_id]))],
                    lambda c, x: True if c == hb and x[:1] == bytes([op]) else None,
                    to.state_s + d.heartbeat_ms / 1e3,
                    f"{label}: no heartbeat in OPERATIONAL within "
                    f"{to.state_s * 1e3 + d.heartbeat_ms:g} ms of NMT start "
                    f"(canopen.timeouts.state_ms + heartbeat_ms)")
        # CiA 402 to Operation enabled
        sw = yield from self._read(d, 0x6041, 0)
        resets = 0
        while state_of(sw) != OE:
            state = state_of(sw)
            if state in (FRA, NRTSO):       # automatic transitions: let them happen
                sw = yield from self._await_state(d, label, (FAULT, SOD),
                                                  "its automatic transitions")
            elif state == FAULT:
                if resets:
                    code = yield from self._read(d, 0x603F, 0)
                    raise StartupRefused(f"{label}: in Fault again after its fault reset: "
                                         f"statusword 0x{sw:04X}, 0x603F = {emcy_text(code)}")
                code = yield from self._read(d, 0x603F, 0)
                self.lines.append(f"{label}: in Fault, 0x603F = {emcy_text(code)}: one fault "
                                  "reset")
                resets += 1
                yield from self._write(d, 0x6040, 0, CW["DISABLE VOLTAGE"], "fault reset")
                yield from self._write(d, 0x6040, 0, CW["FAULT RESET"], "fault reset")
                sw = yield from self._await_state(d, label, (SOD,), "fault reset 0x0080",
                                                  resetting=True)
            elif state in WALK:
                cmd, target = WALK[state]
                yield from self._write(d, 0x6040, 0, CW[cmd], cmd.lower())
                sw = yield from self._await_state(d, label, (target,),
                                                  f"{cmd.lower()} 0x{CW[cmd]:04X}")
            else:
                raise StartupRefused(f"{label}: statusword 0x{sw:04X} is no CiA 402 state")
        self.lines.append(f"{label}: Operation enabled (statusword 0x{sw:04X}), mode {d.mode}")

    def _await_state(self, d: DriveConfig, label: str, states: tuple, after: str,
                     resetting: bool = False):
        """Poll the statusword until one of ``states`` within ``state_ms``; Fault on the
        way is a refusal with its 0x603F code (while ``resetting``: not yet)."""
        deadline = self.now + self.to.state_s
        while True:
            sw = yield from self._read(d, 0x6041, 0)
            state = state_of(sw)
            if state in states:
                return sw
            if state == FAULT and not resetting:
                code = yield from self._read(d, 0x603F, 0)
                raise StartupRefused(f"{label}: went to Fault after {after}: 0x603F = "
                                     f"{emcy_text(code)}")
            if self.now > deadline + 1e-9:
                code = ""
                if state == FAULT:
                    code = yield from self._read(d, 0x603F, 0)
                    code = f", 0x603F = {emcy_text(code)}"
                want = " or ".join(s.capitalize() for s in states)
                raise StartupRefused(f"{label}: refused {want}: statusword 0x{sw:04X} "
                                     f"({state.lower()}{code}) {self.to.state_s * 1e3:g} ms "
                                     f"after {after} (canopen.timeouts.state_ms)")

    # -- SDO (expedited download; expedited or segmented upload) -----------------------
    def _write(self, d: DriveConfig, index: int, sub: int, value: int, key: str):
        var = d.eds.require(index, sub, key)
        data = var.encode_raw(value)
        rx, tx = d.sdo_ids
        cmd = 0x23 | ((4 - len(data)) << 2)
        req = SDO.pack(cmd, index, sub) + data.ljust(4, b"\0")
        what = f"{d.label} on bus {self.bus}: SDO write {object_label(index, sub)} = {value}"
        resp = yield _Wait([(rx, req)], _sdo_answer(tx, index, sub), self.to.sdo_s,
                           f"{what}: no answer within {self.to.sdo_s * 1e3:g} ms "
                           f"(canopen.timeouts.sdo_ms)")
        if resp[0] == 0x80:
            raise StartupRefused(f"{what} ({key}) aborted: "
                                 f"{abort_text(int.from_bytes(resp[4:8], 'little'))}")
        if resp[0] != 0x60:
            raise StartupRefused(f"{what}: unexpected answer {resp.hex()}")

    def _read(self, d: DriveConfig, index: int, sub: int):
        var = d.eds.require(index, sub, "read at start")
        rx, tx = d.sdo_ids
        what = f"{d.label} on bus {self.bus}: SDO read {object_label(index, sub)}"
        timeout = (f"{what}: no answer within {self.to.sdo_s * 1e3:g} ms "
                   f"(canopen.timeouts.sdo_ms)")
        resp = yield _Wait([(rx, SDO.pack(0x40, index, sub) + b"\0" * 4)],
                           _sdo_answer(tx, index, sub), self.to.sdo_s, timeout)
        cs = resp[0]
        if cs == 0x80:
            raise StartupRefused(f"{what} aborted: "
                                 f"{abort_text(int.from_bytes(resp[4:8], 'little'))}")
        if cs & 0xE0 != 0x40:
            raise StartupRefused(f"{what}: unexpected answer {resp.hex()}")
        if cs & 0x02:                                   # expedited
            n = 4 - ((cs >> 2) & 3) if cs & 0x01 else 4
            data = resp[4:4 + n]
        else:                                           # segmented
            size = int.from_bytes(resp[4:8], "little") if cs & 0x01 else None
            data, toggle = b"", 0
            while True:
                seg = yield _Wait([(rx, bytes([0x60 | toggle]) + b"\0" * 7)],
                                  _sdo_segment(tx), self.to.sdo_s, timeout)
                if seg[0] == 0x80:
                    raise StartupRefused(f"{what} aborted: "
                                         f"{abort_text(int.from_bytes(seg[4:8], 'little'))}")
                n = 7 - ((seg[0] >> 1) & 7)
                data += seg[1:1 + n]
                if seg[0] & 0x01:
                    break
                toggle ^= 0x10
            if size is not None:
                data = data[:size]
        try:
            return var.decode_raw(data)
        except Exception:
            raise StartupRefused(f"{what}: {len(data)} bytes ({data.hex()}) do not fit its "
                                 f"data type 0x{var.data_type:04X}") from None


def _sdo_answer(tx: int, index: int, sub: int):
    def match(cob: int, data: bytes):
        if cob != tx or len(data) != 8:
            return None
        _, i, s = SDO.unpack_from(data)
        return data if (i, s) == (index, sub) else None
    return match


def _sdo_segment(tx: int):
    def match(cob: int, data: bytes):
        return data if cob == tx and len(data) == 8 and (data[0] & 0xE0 in (0x00, 0x80)) else None
    return match


def run_startup(st: Startup, bus, clock: Callable[[], float] = time.monotonic,
                poll_s: float = 0.001) -> Startup:
    """Real time over a python-can bus (a can.BusABC, or rig.can.bus.CanBus): step the
    start-up until it is done; returns it (``ok``, ``errors``, ``lines``)."""
    recv_all = getattr(bus, "recv_all", None)
    while not st.done:
        if recv_all is not None:
            time.sleep(poll_s)
            frames = recv_all()
        else:
            frames = []
            msg = bus.recv(timeout=poll_s)
            while msg is not None:
                frames.append(msg)
                msg = bus.recv(timeout=0)
        for m in st.step(clock(), frames):
            bus.send(m)
    return st
