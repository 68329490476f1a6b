"""The CiA 402 drives in the cycle: the rig's own table-driven PDO codec (no canopen
objects, no SDO, no callbacks in the 1 kHz path).

``BusLink(cfg, bus, dt)`` is the rig's side of the CiA 402 drives on one bus, with the
interface of rig.can.endpoint.Endpoint so that the cycle treats both profiles alike:

    link.ingest(frames, now)         TPDOs, EMCY, heartbeats -> ``link.values`` under the
                                     DBC names (theta_mp [rad], omega_mp [rad/s], T_mp_act
                                     [N m], mp_status (the status nibble), ...)
    link.encode(commands, cycle, now)   the frames due this cycle: the rig's heartbeat,
                                     the RPDOs (controlword from en_mp, target torque from
                                     T_mp [N m]) and, last, SYNC (0x080)
    link.encode_now(commands, now)   every RPDO at once, then a SYNC (the last word: a CST
                                     drive applies an RPDO at the next SYNC)
    link.age(name, now), link.limit(name), link.stale(now), link.rx_frames, link.rx_time,
    link.frame_stats(), link.events(), link.stats, link.tx_ids

Each PDO is a table row (``pdo_table``): COB-ID, length, one struct format for the whole
payload and per mapped object its role, signal and scale; decoding is one
``struct.unpack`` and a loop over the row. A frame of the wrong length or an unknown
COB-ID is refused and counted by reason; nothing a frame carries makes ``ingest`` raise.

Status nibble (rig.can.STATUS_*, as the DBC devices report it), from the statusword, the
last EMCY and the heartbeat:
  Operation enabled             enabled
  Quick stop active             enabled + watchdog (the drive's own stop or hold: not the
                                rig's targets; a lost link with 0x6007 = quick stop)
  Fault, Fault reaction active  fault
  other states                  0 (not enabled); + fault if the drive left Operation
                                enabled (not for a quick stop) while the rig kept it enabled
  internal limit active (bit 11) while enabled   + tripped (torque limited by the drive)
  an active EMCY                + watchdog (0x81xx/0x82xx communication), + fault +
                                tripped (0x2xxx-0x5xxx protection), + fault (others),
                                until the drive's error-reset EMCY (code 0)
  heartbeat not OPERATIONAL (a boot-up: the drive restarted)   + fault
  mode display (if mapped) not the configured mode             + fault
The warning bit (7) sets no bit: its rising edge is an event.

Controlword (``controlword``): a rising edge of en_x arms the drive, which is then walked
to Operation enabled (0x06 from Switch on disabled, else 0x0F: switch on + enable
operation); once it has been in Operation enabled, leaving it (as the rig sees it in the
statusword) disarms: the rig does not take a drive back on its own (0x0B keeps a quick
stop's hold, 0x00 keeps others off) until the next enable edge, as a DBC device waits for
a fresh enable. (A drive that went to Quick stop active during an outage in which no
statusword reached the rig returns to Operation enabled at the first 0x0F, CiA 402
transition 16, and follows the rig again.) en_x = 0 sends 0x07
(disable operation -> Switched on; 0x605C = 0 makes that torque off at once, the
power stage stays ready), or 0x00 from Quick stop active / Fault (disable voltage). The
target torque goes out only with 0x0F (0 otherwise), clamped to 0x6072. Why these:
docs/canopen.md "Disabling".
"""
from __future__ import annotations

import math
import struct
from collections import deque
from typing import Iterable, Mapping

import can

from plant.config import ConfigError
from rig.can.dbc import STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED, STATUS_WATCHDOG
from rig.can.endpoint import new_message     # can.Message field by field (the lockstep bus's cost)
from rig.canopen.config import CanopenConfig, DriveConfig, PdoConfig, drives_from_section
from rig.canopen.objects import (CW, EMCY_CLASS, NMT_STATE_CODES, SW_INTERNAL_LIMIT,
                                 SW_WARNING, SYNC_ID, emcy_text, state_of)

__all__ = ["BusLink", "pdo_struct", "pdo_table", "controlword", "status_nibble",
           "heartbeat_phase",
           "STATE_NIBBLE", "EMCY_NIBBLE", "REJECT_REASONS"]

REJECT_REASONS = ("length",)
OPERATIONAL = NMT_STATE_CODES["OPERATIONAL"]
OE, QSA = "OPERATION ENABLED", "QUICK STOP ACTIVE"
_EPS = 1e-9
_INF = math.inf

STATE_NIBBLE = {
    "OPERATION ENABLED": STATUS_ENABLED,
    "QUICK STOP ACTIVE": STATUS_ENABLED | STATUS_WATCHDOG,
    "FAULT REACTION ACTIVE": STATUS_FAULT,
    "FAULT": STATUS_FAULT,
    "NOT READY TO SWITCH ON": 0,
    "SWITCH ON DISABLED": 0,
    "READY TO SWITCH ON": 0,
    "SWITCHED ON": 0,
}
EMCY_NIBBLE = {"communication": STATUS_WATCHDOG, "protection": STATUS_FAULT | STATUS_TRIPPED,
               "other": STATUS_FAULT}

# controlword by (situation, state); None: the state before any statusword arrived
_ENABLE, _SHUTDOWN = CW["ENABLE OPERATION"], CW["SHUTDOWN"]
_DISABLE_OP, _DISABLE_V, _HOLD = CW["DISABLE OPERATION"], CW["DISABLE VOLTAGE"], CW["HOLD QUICK STOP"]
CW_ARMED = {"SWITCH ON DISABLED": _SHUTDOWN, "NOT READY TO SWITCH ON": _SHUTDOWN}  # else 0x0F
CW_DISARMED = {QSA: _HOLD}                                                        # else 0x00
CW_RELEASED = {QSA: _DISABLE_V, "FAULT": _DISABLE_V,
               "FAULT REACTION ACTIVE": _DISABLE_V}                               # else 0x07

# decoding kinds of a TPDO field
_SCALED, _POSITION, _STATUS, _MODE = 0, 1, 2, 3
# encoding kinds of an RPDO field
_CONTROL, _TORQUE, _VELOCITY = 0, 1, 2


def pdo_struct(pdo: PdoConfig) -> struct.Struct:
    """The payload layout of a PDO: its mapped objects in order, little endian."""
    return struct.Struct("<" + "".join(e.fmt for e in pdo.entries))


def emcy_kind(code: int) -> str:
    for mask, value, kind in EMCY_CLASS:
        if code & mask == value:
            return kind
    return "other"


def status_nibble(state: str, statusword: int, *, dropped: bool = False,
                  emcy: str | None = None, nmt_ok: bool = True, mode_ok: bool = True) -> int:
    """The rig's status nibble of a drive (module docstring)."""
    n = STATE_NIBBLE.get(state, STATUS_FAULT)
    if statusword & SW_INTERNAL_LIMIT and n & STATUS_ENABLED:
        n |= STATUS_TRIPPED
    if dropped:
        n |= STATUS_FAULT
    if emcy is not None:
        n |= EMCY_NIBBLE[emcy]
    if not nmt_ok or not mode_ok:
        n |= STATUS_FAULT
    return n


def controlword(state: str | None, en: bool, armed: bool) -> int:
    """The controlword for ``state`` (None: no statusword yet) when the rig commands
    ``en`` and the drive is ``armed`` (walked towards Operation enabled)."""
    if not en:
        return CW_RELEASED.get(state, _DISABLE_OP)
    if armed:
        return CW_ARMED.get(state, _ENABLE)
    return CW_DISARMED.get(state, _DISABLE_V)


class _Drive:
    """The rig's view of one drive: its state, the status nibble, the enable edge."""

    def __init__(self, d: DriveConfig, values: dict, events: deque):
        self.cfg, self.label = d, d.label
        self.values, self.events = values, events
        self.status_key = d.signals.status
        self.statusword = -1
        self.state: str | None = None
        self.nmt: int | None = None
        self.emcy: str | None = None           # kind of the active EMCY
        self.emcy_code = 0
        self.mode_ok = True
        self.en = False                        # the last en the rig commanded
        self.armed = self.seen_oe = self.dropped = False
        values[self.status_key] = 0

    def refresh(self) -> None:
        self.values[self.status_key] = status_nibble(
            self.state or "SWITCH ON DISABLED", max(self.statusword, 0), dropped=self.dropped,
            emcy=self.emcy, nmt_ok=self.nmt in (None, OPERATIONAL), mode_ok=self.mode_ok)

    def on_statusword(self, sw: int, now: float) -> None:
        if sw == self.statusword and not (self.armed and not self.seen_oe):
            return
        old = self.statusword
        self.statusword = sw
        state = self.state = state_of(sw)
        if sw & SW_WARNING and not (old >= 0 and old & SW_WARNING):
            self.events.append((now, f"{self.label}: warning (statusword 0x{sw:04X})"))
        if self.armed:
            if state == OE:
                self.seen_oe = True
            elif self.seen_oe:      # (a quick stop's hold reports itself: enabled + watchdog)
                self.armed, self.dropped = False, state != QSA
                self.events.append((now, f"{self.label}: left Operation enabled: {state} "
                                         f"(statusword 0x{sw:04X})"))
        self.refresh()

    def on_mode(self, mode: int, now: float) -> None:
        ok = mode == self.cfg.mode
        if ok != self.mode_ok:
            self.mode_ok = ok
            if not ok:
                self.events.append((now, f"{self.label}: mode of operation {mode}, not the "
                                         f"configured {self.cfg.mode}"))
            self.refresh()

    def on_emcy(self, data, now: float) -> bool:
        if len(data) != 8:
            return False
        code, register = data[0] | data[1] << 8, data[2]
        if code == 0:
            if self.emcy is not None:
                self.events.append((now, f"{self.label}: EMCY error reset (was "
                                         f"{emcy_text(self.emcy_code)})"))
            self.emcy, self.emcy_code = None, 0
        else:
            self.emcy, self.emcy_code = emcy_kind(code), code
            self.events.append((now, f"{self.label}: EMCY {emcy_text(code)}, error register "
                                     f"0x{register:02X}, data {bytes(data[3:]).hex()}"))
        self.refresh()
        return True

    def on_heartbeat(self, data, now: float) -> bool:
        if len(data) != 1:
            return False
        state = data[0] & 0x7F
        if state != self.nmt:
            if state == 0:
                self.events.append((now, f"{self.label}: boot-up: the drive restarted"))
            elif state != OPERATIONAL:
                self.events.append((now, f"{self.label}: NMT state 0x{state:02X}, not "
                                         "OPERATIONAL"))
            self.nmt = state
            self.refresh()
        return True

    def command(self, en: bool) -> int:
        """The controlword for this cycle's ``en`` (edges judged here)."""
        if en and not self.en:                  # an enable edge arms the drive
            self.armed, self.seen_oe = True, self.state == OE
            if self.dropped:
                self.dropped = False
                self.refresh()
        elif not en and (self.armed or self.dropped):
            self.armed = self.dropped = False
            self.refresh()
        self.en = en
        return controlword(self.state, en, self.armed)


class _RxPdo:
    """One TPDO of a drive, decoded into the shared values."""
    __slots__ = ("name", "cob_id", "length", "unpack", "fields", "scaled", "positions",
                 "status", "mode", "drive", "values", "limit", "time", "accepted",
                 "rejected")

    def __init__(self, drive: _Drive, pdo: PdoConfig, values: dict):
        d = drive.cfg
        self.name = f"{d.name}_TPDO{pdo.number}"
        self.cob_id, self.length = pdo.cob_id, pdo.length
        self.unpack = pdo_struct(pdo).unpack
        sc, sig = d.scaling, d.signals
        fields = []                 # (index in the payload, kind, signal, scale, bits)
        for i, e in enumerate(pdo.entries):
            if e.role == "statusword":
                fields.append((i, _STATUS, sig.status, 1.0, 0))
            elif e.role == "mode_display":
                fields.append((i, _MODE, "", 1.0, 0))
            elif e.role == "position":
                fields.append((i, _POSITION, sig.theta, sc.rad_per_position_unit, e.bits))
            elif e.role == "velocity":
                fields.append((i, _SCALED, sig.omega, sc.rad_s_per_velocity_unit, 0))
            elif e.role == "torque":
                fields.append((i, _SCALED, sig.torque_act, sc.Nm_per_permille, 0))
            else:
                raise ConfigError(f"{pdo.key}: {e.name} is not something a TPDO carries")
        self.fields = tuple(fields)
        # the same rows by kind, for the receive path
        self.scaled = tuple((i, key, k) for i, kind, key, k, _ in fields if kind == _SCALED)
        # position rows: [index, signal, scale, half range, mask, last raw, unwrapped count]
        self.positions = tuple([i, key, k, 1 << (bits - 1), (1 << bits) - 1, None, 0]
                               for i, kind, key, k, bits in fields if kind == _POSITION)
        self.status = next((i for i, kind, *_ in fields if kind == _STATUS), -1)
        self.mode = next((i for i, kind, *_ in fields if kind == _MODE), -1)
        for _, kind, key, _, _ in fields:
            if kind in (_SCALED, _POSITION):
                values[key] = 0.0
        self.drive, self.values = drive, values
        self.limit = pdo.stale_s
        self.time = -_INF
        self.accepted = 0
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)

    def take(self, data, now: float) -> bool:
        if len(data) != self.length:
            return False
        raw = self.unpack(data)
        values = self.values
        for i, key, k in self.scaled:
            values[key] = raw[i] * k
        for p in self.positions:    # the counter wraps at its width: continue from the last
            r, last = raw[p[0]], p[5]
            acc = r if last is None else p[6] + ((r - last + p[3]) & p[4]) - p[3]
            p[5], p[6] = r, acc
            values[p[1]] = acc * p[2]
        if self.status >= 0:
            self.drive.on_statusword(raw[self.status], now)
        if self.mode >= 0:
            self.drive.on_mode(raw[self.mode], now)
        self.time = now
        self.accepted += 1
        return True


class _TxPdo:
    """One RPDO of a drive, encoded from the commands."""
    __slots__ = ("name", "cob_id", "pack_into", "size", "fields", "enable", "drive",
                 "period", "phase", "failing", "sent", "label")

    def __init__(self, drive: _Drive, pdo: PdoConfig, period: int):
        d = drive.cfg
        self.name = f"{d.name}_RPDO{pdo.number}"
        self.label = f"{d.label} RPDO{pdo.number} 0x{pdo.cob_id:03X}"
        self.cob_id = pdo.cob_id
        layout = pdo_struct(pdo)
        self.pack_into, self.size = layout.pack_into, layout.size
        sc, sig = d.scaling, d.signals
        fields = []                 # (kind, command, raw per SI unit, raw min, raw max)
        self.enable = ""
        for e in pdo.entries:
            lo, hi = _int_range(e.fmt)
            if e.role == "controlword":
                fields.append((_CONTROL, sig.enable, 1.0, lo, hi))
                self.enable = sig.enable
            elif e.role == "target_torque":
                m = min(sc.max_torque_permille, hi)
                fields.append((_TORQUE, sig.torque_cmd, 1.0 / sc.Nm_per_permille, max(-m, lo), m))
            elif e.role == "target_velocity":
                fields.append((_VELOCITY, sig.velocity_cmd, 1.0 / sc.rad_s_per_velocity_unit,
                               lo, hi))
            else:
                raise ConfigError(f"{pdo.key}: {e.name} is not something an RPDO carries")
        self.fields = tuple(fields)
        self.drive = drive
        self.period, self.phase = period, 0
        self.failing = False
        self.sent = 0

    def encode(self, values: Mapping) -> bytearray:
        """The payload; KeyError / ValueError / TypeError for a missing or non-finite
        command (a target goes out only with enable operation, else 0)."""
        cw = self.drive.command(bool(values[self.enable])) if self.enable else _ENABLE
        out = []
        for kind, key, k, lo, hi in self.fields:
            if kind == _CONTROL:
                out.append(cw)
            elif cw != _ENABLE:
                out.append(0)
            else:
                v = values[key] * k
                if v != v or v == _INF or v == -_INF:
                    raise ValueError(f"{key} = {values[key]}")
                r = round(v)
                out.append(lo if r < lo else hi if r > hi else r)
        buf = bytearray(self.size)
        self.pack_into(buf, 0, *out)
        return buf


def _int_range(fmt: str) -> tuple[int, int]:
    bits = 8 * struct.calcsize(fmt)
    if fmt in "bhiq":
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


def pdo_table(cfg: CanopenConfig, bus: str) -> list[dict]:
    """The PDOs of the CiA 402 drives on ``bus`` as plain rows (what a generator of a
    compiled codec reads): per PDO its direction, COB-ID, struct format, length and per
    field (role, signal, scale)."""
    rows = []
    for d in cfg.on_bus(bus):
        for p in d.tpdos + d.rpdos:
            rx = _RxPdo(_Drive(d, {}, deque()), p, {}) if p.kind == "tpdo" else None
            rows.append({"drive": d.name, "kind": p.kind, "number": p.number,
                         "cob_id": p.cob_id, "format": pdo_struct(p).format,
                         "length": p.length, "every": p.every,
                         "fields": [(e.role, *(_field_of(rx, i) if rx else (e.name, 1.0)))
                                    for i, e in enumerate(p.entries)]})
    return rows


def _field_of(rx: _RxPdo, i: int) -> tuple[str, float]:
    _, _, key, k, _ = rx.fields[i]
    return key, k


class BusLink:
    """The rig's side of the CiA 402 drives on one bus (module docstring)."""

    def __init__(self, cfg: CanopenConfig, bus: str, dt: float = 1e-3):
        self.cfg, self.bus, self.dt = cfg, bus, dt
        self.drives = {d.name: d for d in cfg.on_bus(bus)}
        self.values: dict = {}
        self._events: deque = deque(maxlen=256)
        self._drive = {n: _Drive(d, self.values, self._events) for n, d in self.drives.items()}
        sync_s = cfg.sync_period_s(bus)
        self.sync_period = _cycles(sync_s, dt, f"canopen.sync_hz.{bus}") if sync_s else 0
        self.hb_period = _cycles(cfg.heartbeat_ms / 1e3, dt, "canopen.heartbeat_ms")
        self.hb_phase = heartbeat_phase(self.sync_period, self.hb_period)
        self.hb_id = cfg.master_heartbeat_id
        self._rx: dict[int, tuple] = {}
        self._pdos: list[_RxPdo] = []
        self._tx: list[_TxPdo] = []
        self._hb: dict[str, list] = {}       # drive -> [time, limit, accepted, rejected]
        for name, drive in self._drive.items():
            d = drive.cfg
            for p in d.tpdos:
                rx = _RxPdo(drive, p, self.values)
                self._pdos.append(rx)
                self._rx[p.cob_id] = (0, rx)
            self._rx[d.emcy_id] = (1, drive)
            self._rx[d.heartbeat_id] = (2, drive)
            self._hb[name] = [-_INF, d.heartbeat_stale_s, 0, 0]
            for p in d.rpdos:
                period = p.every * (self.sync_period or 1)
                self._tx.append(_TxPdo(drive, p, period))
        self.tx_ids = frozenset([p.cob_id for p in self._tx] + [self.hb_id]
                                + ([SYNC_ID] if self.sync_period else []))
        self._sdo_ids = frozenset(d.sdo_ids[1] for d in self.drives.values())
        self.rx_frames = tuple([p.name for p in self._pdos] + [f"{n}_HB" for n in self.drives])
        self.rx_time: dict[str, float] = dict.fromkeys(self.rx_frames, -_INF)
        self._limit = {p.name: p.limit for p in self._pdos}
        self._limit.update({f"{n}_HB": hb[1] for n, hb in self._hb.items()})
        self.cycle = 0
        self.stats = {"accepted": 0, "length": 0, "unknown_id": 0, "ignored": 0,
                      "error_frames": 0, "errors": 0, "emcy": 0, "sent": 0, "encode_errors": 0}

    def __repr__(self) -> str:
        return (f"BusLink({self.bus}: {', '.join(self.drives)}; rx {len(self.rx_frames)}, "
                f"tx {len(self._tx)} RPDOs)")

    # -- receive ----------------------------------------------------------------------
    def ingest(self, frames: Iterable[can.Message], now: float) -> int:
        """TPDOs, EMCY and heartbeats into ``values``; returns how many were taken.
        Never raises: a refused frame is counted by reason and kept as an event."""
        rx_get, stats, rx_time = self._rx.get, self.stats, self.rx_time
        taken = 0
        for msg in frames:
            try:
                h = rx_get(msg.arbitration_id)
                if h is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                    self._other(msg, now)
                    continue
                kind, obj = h
                data = msg.data
                if kind == 0:
                    if not obj.take(data, now):
                        self._reject(obj.name, obj.rejected, msg, now)
                        continue
                    rx_time[obj.name] = now
                elif kind == 1:
                    if not obj.on_emcy(data, now):
                        self._reject(f"{obj.cfg.name}_EMCY", None, msg, now)
                        continue
                    stats["emcy"] += 1
                else:
                    hb = self._hb[obj.cfg.name]
                    if not obj.on_heartbeat(data, now):
                        hb[3] += 1
                        self._reject(f"{obj.cfg.name}_HB", None, msg, now)
                        continue
                    hb[0] = rx_time[f"{obj.cfg.name}_HB"] = now
                    hb[2] += 1
                taken += 1
            except Exception as exc:  # never out of the receive path
                stats["errors"] += 1
                self._events.append((now, f"receive error: {exc!r}"))
        stats["accepted"] += taken
        return taken

    def _reject(self, name: str, counts, msg, now: float) -> None:
        self.stats["length"] += 1
        if counts is not None:
            counts["length"] += 1
        self._events.append((now, f"rejected {name} 0x{msg.arbitration_id:03X}: length "
                                  f"{len(msg.data)} bytes, data {bytes(msg.data).hex()}"))

    def _other(self, msg, now: float) -> None:
        if msg.is_error_frame:
            self.stats["error_frames"] += 1
            self._events.append((now, f"error frame 0x{msg.arbitration_id:X}"))
        elif (not msg.is_extended_id and (msg.arbitration_id in self.tx_ids or
                                          msg.arbitration_id in self._sdo_ids)):
            self.stats["ignored"] += 1     # own echo, or an SDO answer outside the start-up
        else:
            self.stats["unknown_id"] += 1
            kind = "extended" if msg.is_extended_id else "standard"
            self._events.append((now, f"unknown frame ID 0x{msg.arbitration_id:X} ({kind}, "
                                      f"{len(msg.data)} bytes) on bus {self.bus}"))

    # -- ages -------------------------------------------------------------------------
    def age(self, name: str, now: float) -> float:
        return now - self.rx_time[name]

    def limit(self, name: str) -> float:
        return self._limit[name]

    def stale(self, now: float) -> list[str]:
        rx_time = self.rx_time
        return [n for n, lim in self._limit.items() if lim and now - rx_time[n] > lim + _EPS]

    def frame_stats(self) -> dict[str, dict]:
        out = {p.name: {"accepted": p.accepted, **p.rejected} for p in self._pdos}
        for n, hb in self._hb.items():
            out[f"{n}_HB"] = {"accepted": hb[2], "length": hb[3]}
        return out

    def state(self, drive: str) -> str | None:
        """The CiA 402 state the drive last reported (None before its first statusword)."""
        return self._drive[drive].state

    def emcy_code(self, drive: str) -> int:
        """The drive's active EMCY code (0: none)."""
        return self._drive[drive].emcy_code

    # -- send -------------------------------------------------------------------------
    def encode(self, values: Mapping, cycle: int | None = None, now: float = 0.0
               ) -> list[can.Message]:
        """The frames due on loop cycle ``cycle``: heartbeat, RPDOs, then SYNC."""
        if cycle is None:
            cycle = self.cycle
        self.cycle = cycle + 1
        out: list[can.Message] = []
        if cycle % self.hb_period == self.hb_phase:
            out.append(new_message(now, self.hb_id, bytearray(b"\x05")))
        for tx in self._tx:
            if cycle % tx.period == tx.phase:
                self._send(tx, values, now, out)
        if self.sync_period and cycle % self.sync_period == 0:
            out.append(new_message(now, SYNC_ID, bytearray()))
        self.stats["sent"] += len(out)
        return out

    def encode_now(self, values: Mapping, now: float = 0.0) -> list[can.Message]:
        """Every RPDO at once and a SYNC after them, whatever the schedule."""
        out: list[can.Message] = []
        for tx in self._tx:
            self._send(tx, values, now, out)
        if self.sync_period:
            out.append(new_message(now, SYNC_ID, bytearray()))
        self.stats["sent"] += len(out)
        return out

    def _send(self, tx: _TxPdo, values: Mapping, now: float, out: list) -> None:
        try:
            data = tx.encode(values)
        except (KeyError, ValueError, TypeError, OverflowError, struct.error) as exc:
            self.stats["encode_errors"] += 1
            if not tx.failing:
                tx.failing = True
                self._events.append((now, f"not sent: {tx.label}: {exc}"))
            return
        tx.failing = False
        tx.sent += 1
        out.append(new_message(now, tx.cob_id, data))

    # -- events -----------------------------------------------------------------------
    def events(self) -> list[str]:
        if not self._events:
            return []
        out = [f"t={t:.6f} {text}" for t, text in self._events]
        self._events.clear()
        return out


def heartbeat_phase(sync_period: int, hb_period: int) -> int:
    """The loop cycle (mod its period) of the rig's heartbeat: half-way between two SYNCs,
    away from the burst of PDOs that follows a SYNC."""
    return (sync_period // 2) % hb_period if sync_period > 1 else 0


def _cycles(period_s: float, dt: float, key: str) -> int:
    n = round(period_s / dt)
    if n < 1 or abs(period_s / dt - n) > 1e-6 * max(1.0, n):
        raise ConfigError(f"{1e3 * period_s:g} ms is not a whole number of {1e3 * dt:g} ms loop "
                          f"cycles", None, None, key)
    return n
