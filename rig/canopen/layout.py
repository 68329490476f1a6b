"""Which frames travel on which bus, checked, and the worst-case load of each bus.

    frames = frames_by_bus(co, can_cfg)        # bus -> the DBC frames in use on it
    reports = bus_reports(co, can_cfg, dt)     # bus -> rig.can.busload.BusLoadReport

A DBC frame is in use when a device it serves plays the DBC profile (or it is a
measurement frame: shaft speeds, torque sensors, e-stop); the frames of a CiA 402 drive's
DBC twin (SERVO_CMD for two CiA 402 servos, RIG_HEARTBEAT when no DBC drive is left) are
not sent. Each frame in use names its bus (`frames.NAME.bus`; a DBC drive's own frames
go where the drive is), every COB-ID is used once per bus.

The CiA 402 rows of a bus, at their configured rates (frame bits: rig.can.config.
frame_bits, worst-case stuffing): SYNC (0 bytes) at canopen.sync_hz; per drive each RPDO
at sync_hz / every (sent by the rig) and each TPDO at sync_hz / every (transmission type
n), its heartbeat (1 byte) every heartbeat_ms, its EMCY (8 bytes) at most every
emcy_inhibit_ms (0x1015: the worst case is a drive repeating errors that fast); the rig's
heartbeat (1 byte) every canopen.heartbeat_ms. The busiest cycle puts every cyclic CiA 402
frame due in a cycle on it at once (the drives count their SYNCs and heartbeats from
their own start: any phase; the rig's heartbeat goes half-way between two SYNCs), the DBC frames on their CanConfig.schedule phases; EMCY, an
event, counts in the load but not in the busiest cycle.
"""
from __future__ import annotations

import math

from plant.config import ConfigError
from rig.can.busload import BusLoadReport, LoadRow, load_report, load_row
from rig.can.config import CanConfig, frame_bits
from rig.can.dbc import Database
from rig.canopen.codec import heartbeat_phase
from rig.canopen.config import CanopenConfig
from rig.canopen.objects import SYNC_ID

__all__ = ["dbc_frames_in_use", "frames_by_bus", "canopen_rows", "bus_reports"]


def dbc_frames_in_use(db: Database, cia402: set[str]) -> list[str]:
    """The DBC frames some node other than the controller and the CiA 402 drives sends or
    needs."""
    out = []
    for name, fc in db.frames.items():
        nodes = {fc.sender, *fc.receivers} - {db.controller} - cia402
        if nodes:
            out.append(name)
    return out


def frames_by_bus(co: CanopenConfig, can_cfg: CanConfig) -> dict[str, list[str]]:
    """bus -> the DBC frames in use on it; a frame without a bus, on a bus not declared,
    away from its DBC drive, or sharing a COB-ID with a CiA 402 object is a ConfigError."""
    db = can_cfg.db
    cia402 = {d.name for d in co.cia402}
    dbc_drive_bus = {d.name: d.bus for d in co.drives.values() if d.profile == "dbc"}
    only = next(iter(co.buses)) if len(co.buses) == 1 else None
    out: dict[str, list[str]] = {bus: [] for bus in co.buses}
    for name in dbc_frames_in_use(db, cia402):
        t = can_cfg.timing[name]
        file, _, line = t.where.rpartition(":")
        where = (file or None, int(line) if line.isdigit() else None, f"frames.{name}.bus")
        fc = db.frame(name)
        home = {dbc_drive_bus[n] for n in (fc.sender, *fc.receivers) if n in dbc_drive_bus}
        bus = t.bus or (next(iter(home)) if len(home) == 1 else only)
        if not bus:
            raise ConfigError(f"missing: frame {name} is in use and rig.yaml declares buses "
                              f"{', '.join(co.buses)}", *where)
        if bus not in co.buses:
            raise ConfigError(f"bus '{bus}' is not declared in buses: ({', '.join(co.buses)})",
                              *where)
        if home and bus not in home:
            raise ConfigError(f"{bus}: frame {name} serves {', '.join(sorted(home))} on bus "
                              f"{'/'.join(sorted(home))}", *where)
        out[bus].append(name)
    for bus, names in out.items():
        ids = {d.name: d.cob_ids() for d in co.on_bus(bus)}
        taken = {cob: f"{drive} {what}" for drive, c in ids.items() for cob, what in c.items()}
        if co.on_bus(bus):
            taken[co.master_heartbeat_id] = "the rig's heartbeat"
            if co.sync_hz.get(bus):
                taken[SYNC_ID] = "SYNC"
        for name in names:
            fid = db.frame(name).frame_id
            if fid in taken:
                t = can_cfg.timing[name]
                file, _, line = t.where.rpartition(":")
                raise ConfigError(f"frame {name} 0x{fid:03X} has the COB-ID of {taken[fid]} on "
                                  f"bus {bus}", file or None, int(line) if line.isdigit() else None,
                                  f"frames.{name}")
    return out


def canopen_rows(co: CanopenConfig, bus: str, dt: float = 1e-3, rig: str = "RIG"
                 ) -> list[tuple[LoadRow, int, bool, int]]:
    """The CiA 402 frames of ``bus`` as (load row, period in loop cycles, cyclic, phase);
    ``rig`` the controller node's name (the SYNC, heartbeat and RPDO sender)."""
    bitrate = co.buses[bus].bitrate
    drives = co.on_bus(bus)
    if not drives:
        return []
    sync_s = co.sync_period_s(bus)
    rows: list[tuple[LoadRow, int, bool, int]] = []

    def add(name, cob, sender, dlc, period_s, cyclic=True, phase=0):
        rows.append((load_row(name, cob, sender, dlc, 1.0 / period_s, bitrate),
                     max(1, round(period_s / dt)), cyclic, phase))

    if sync_s:
        add("SYNC", SYNC_ID, rig, 0, sync_s)
    hb_n = max(1, round(co.heartbeat_ms / 1e3 / dt))
    add("RIG heartbeat", co.master_heartbeat_id, rig, 1, co.heartbeat_ms / 1e3,
        phase=heartbeat_phase(round(sync_s / dt) if sync_s else 0, hb_n))
    for d in drives:
        for p in d.rpdos:
            add(f"{d.name} RPDO{p.number}", p.cob_id, rig, p.length, p.every * sync_s)
        for p in d.tpdos:
            add(f"{d.name} TPDO{p.number}", p.cob_id, d.name, p.length, p.every * sync_s)
        add(f"{d.name} heartbeat", d.heartbeat_id, d.name, 1, d.heartbeat_ms / 1e3)
        if d.emcy_inhibit_ms:
            add(f"{d.name} EMCY", d.emcy_id, d.name, 8, d.emcy_inhibit_ms / 1e3, False)
    return rows


def bus_reports(co: CanopenConfig, can_cfg: CanConfig, dt: float = 1e-3
                ) -> dict[str, BusLoadReport]:
    """The worst-case load of every bus (DBC frames in use + CiA 402 frames)."""
    frames = frames_by_bus(co, can_cfg)
    plan = can_cfg.schedule(dt)
    out = {}
    for bus, names in frames.items():
        cfg = co.buses[bus]
        periods: list[tuple[int, int, int]] = []          # (period, phase, bits)
        rows = []
        for name in names:
            fc = can_cfg.db.frame(name)
            rows.append(load_row(name, fc.frame_id, fc.sender, fc.length,
                                 can_cfg.timing[name].rate_hz, cfg.bitrate))
            n, phase = plan[name]
            periods.append((n, phase, frame_bits(fc.length)))
        for row, n, cyclic, phase in canopen_rows(co, bus, dt, can_cfg.db.controller):
            rows.append(row)
            if cyclic:
                periods.append((n, phase, row.bits))
        hyper = 1
        for n, _, _ in periods:
            hyper = math.lcm(hyper, n)
        hyper = min(hyper, 100_000)
        load = [0] * hyper
        for n, phase, bits in periods:
            for c in range(phase, hyper, n):
                load[c] += bits
        out[bus] = load_report(rows, cfg.bitrate, cfg.max_load_pct, dt, load)
    return out
