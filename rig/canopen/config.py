"""The drives of the rig in configs/rig.yaml terms: `buses:`, `canopen:` and `drives:`.

Entry point: ``drives_from_section(root, db)`` with the whole rig.yaml as a
plant.config.Section and the compiled DBC; it reads (and marks used) those three sections
and leaves the others to their readers. Every mistake is one ConfigError naming the file,
line and key, or the EDS file and object, before any frame is sent (docs/canopen.md):

    buses:                       # each CAN port (rig.can.config.BusConfig keys per bus)
      drives:  {bitrate: 1000000, max_load_pct: 60}
      sensors: {bitrate: 1000000, max_load_pct: 60}
    canopen:
      master_node_id: 127        # the rig's node id: its heartbeat 0x77F is what the
                                 # drives' consumer heartbeat 0x1016 watches
      heartbeat_ms: 10           # the rig's heartbeat period on every bus with a drive
      sync_hz: {drives: 1000, sensors: 200}   # SYNC (0x080) produced by the rig per bus
      timeouts: {boot_ms: 2000, sdo_ms: 100, state_ms: 500}
    drives:
      AMP_P:
        profile: cia402          # or dbc (configs/empact.dbc frames)
        bus: drives
        node_id: 1
        eds: eds/AMP_P.eds       # relative to rig.yaml
        mode: 10                 # 0x6060: 10 CST (servos); 10 or 4 (PT) for inverters;
                                 # 9 CSV only where the cycle writes a velocity command
        lost_link: hold          # torque_off | hold | keep_torque -> 0x6007 / 0x605A
        heartbeat_ms: 10         # 0x1017, the drive's heartbeat
        consumer_heartbeat_ms: 20   # 0x1016: the drive's watch on the rig's heartbeat
        rpdo_timeout_ms: 20      # RPDO event timer (deadline) 0x1400:05; 0 = off
        emcy_inhibit_ms: 50      # 0x1015: EMCY at most every 50 ms (bus-load bound)
        scaling:
          rated_torque_mNm: 3500     # 0x6076: 1 per mille of 0x6071/0x6077 = 3.5 mN m
          max_torque_permille: 1714  # 0x6072 (6.0 N m)
          encoder: [16384, 1]        # 0x608F: increments per motor revolutions
          gear: [1, 1]               # 0x6091: motor revolutions per shaft revolutions
          feed: [16384, 1]           # 0x6092: position units per shaft revolutions
          velocity_unit: position_units_per_s   # what 0x606C counts (or rpm, 0.1rpm, ...)
        rpdo:                    # RPDO1, RPDO2, ... (COB-ID 0x200/0x300 + node id)
          - {map: [controlword, target_torque]}
        tpdo:                    # TPDO1, ... (0x180/0x280 + node id); every n-th SYNC
          - {map: [position_actual, velocity_actual], every: 1}
          - {map: [statusword, torque_actual], every: 4}
        sdo: {0x6087: 100000}    # further objects written at start and read back

The signal names a drive's PDOs carry come from the DBC (the device node's feedback frame
with its ``<x>_status`` signal: theta_<x>, omega_<x>, T_<x>_act, <x>_status; its
commands T_<x>, en_<x>), so a CiA 402 drive gives and takes exactly what the DBC device
does. ``StartupObject`` lists what the start-up writes (or, for an object the EDS makes
read-only, reads and compares).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from plant.config import ConfigError, Section
from rig.can.config import DEFAULT_STALE_PERIODS, BusConfig
from rig.can.dbc import Database
from rig.canopen.eds import Eds, load_eds, object_label
from rig.canopen.objects import (EMCY_BASE, HEARTBEAT_BASE, MODE_SUPPORTED_BIT, MODES,
                                 RPDO_BASE, ROLES, SDO_RX_BASE, SDO_TX_BASE, SYNC_ID,
                                 TPDO_BASE, TYPE_BITS, TYPE_FORMAT)
from rig.sim.devices import DEFAULT_LOST_LINK, LOST_LINK_REACTIONS

__all__ = ["PROFILES", "Scaling", "DeviceSignals", "PdoEntry", "PdoConfig", "StartupObject",
           "DriveConfig", "Timeouts", "CanopenConfig", "drives_from_section",
           "device_signals", "REACTION_OBJECTS", "VELOCITY_UNITS", "DEFAULT_BUS"]

PROFILES = ("dbc", "cia402")
DEFAULT_BUS = "can"          # the bus of a rig.yaml without `buses:` (its `bus:` section)
PDO_NOT_VALID = 0x80000000
MAX_PDO_BITS = 64            # classic CAN: 8 data bytes
SUPPORTED_MODES = {10: "CST", 4: "profile torque", 9: "CSV"}
SYNC_MODES = (8, 9, 10)      # cyclic synchronous modes: RPDOs take effect at the next SYNC
# lost-link reaction -> (0x6007 abort connection option code, 0x605A quick stop option code)
#   torque_off: 2 disable voltage (Switch on disabled: torque off at once)
#   hold: 3 quick stop, staying in Quick stop active (6: slow down on the quick stop ramp,
#         stay) where the drive keeps the motor at standstill: the ratio stays
#   keep_torque: 0 no action: the last target torque stays applied
REACTION_OBJECTS = {"torque_off": (2, 2), "hold": (3, 6), "keep_torque": (0, 2)}
DISABLE_OPERATION_CODE = 0   # 0x605C: disable operation = disable the drive function at once
FAULT_REACTION_CODE = 0      # 0x605E: a fault disables the drive function (torque off)
# 0x606C velocity units -> revolutions per second of what per unit ("motor" rpm scales
# with the motor, position units with the feed constant)
VELOCITY_UNITS = {"position_units_per_s": None, "rpm": 1 / 60, "0.1rpm": 0.1 / 60,
                  "0.01rpm": 0.01 / 60, "0.001rpm": 0.001 / 60}


@dataclass(frozen=True)
class Scaling:
    """Drive units -> SI at the motor shaft (CiA 402 factor group).

    position [rad] = 0x6064 x 2 pi x gear / feed  (gear = 0x6091 motor revs per shaft rev,
    feed = 0x6092 position units per shaft rev); velocity likewise per second, or motor
    revolutions per minute (x 0.1, 0.01, 0.001) for drives that count rpm; torque [N m] =
    per mille x 0x6076 rated torque [mN m] / 1e6."""
    rated_torque_mNm: int = 1000
    max_torque_permille: int = 1000
    encoder: tuple[int, int] = (4096, 1)
    gear: tuple[int, int] = (1, 1)
    feed: tuple[int, int] = (4096, 1)
    velocity_unit: str = "position_units_per_s"

    @property
    def rad_per_position_unit(self) -> float:
        return 2 * math.pi * (self.gear[0] / self.gear[1]) / (self.feed[0] / self.feed[1])

    @property
    def rad_s_per_velocity_unit(self) -> float:
        rev = VELOCITY_UNITS[self.velocity_unit]
        return self.rad_per_position_unit if rev is None else 2 * math.pi * rev

    @property
    def Nm_per_permille(self) -> float:
        return self.rated_torque_mNm / 1e6

    @property
    def max_torque_Nm(self) -> float:
        return self.max_torque_permille * self.Nm_per_permille

    def objects(self) -> list[tuple[int, int, int, str]]:
        """(index, subindex, value, key) of the factor group written at start."""
        k = "scaling"
        return [(0x6076, 0, self.rated_torque_mNm, f"{k}.rated_torque_mNm"),
                (0x6072, 0, self.max_torque_permille, f"{k}.max_torque_permille"),
                (0x608F, 1, self.encoder[0], f"{k}.encoder"),
                (0x608F, 2, self.encoder[1], f"{k}.encoder"),
                (0x6091, 1, self.gear[0], f"{k}.gear"), (0x6091, 2, self.gear[1], f"{k}.gear"),
                (0x6092, 1, self.feed[0], f"{k}.feed"), (0x6092, 2, self.feed[1], f"{k}.feed")]


@dataclass(frozen=True)
class DeviceSignals:
    """The DBC names a device's measurements and commands go by."""
    theta: str
    omega: str
    torque_act: str
    status: str
    torque_cmd: str
    enable: str
    velocity_cmd: str          # the command a CSV (mode 9) drive would need


def device_signals(db: Database, node: str) -> DeviceSignals:
    """From the DBC: the frame ``node`` sends with its ``<x>_status`` signal names x."""
    for fc in db.sent_by([node]):
        for key in fc.keys:
            if key.endswith("_status"):
                x = key.removesuffix("_status")
                sig = DeviceSignals(f"theta_{x}", f"omega_{x}", f"T_{x}_act", key, f"T_{x}",
                                    f"en_{x}", f"omega_{x}_ref")
                for name in (sig.theta, sig.omega, sig.torque_act, sig.torque_cmd, sig.enable):
                    if name not in db.signal_frame:
                        raise ConfigError(f"node {node}: signal {name} missing (a drive's "
                                          f"signals follow its {key})", db.path)
                return sig
    raise ConfigError(f"node {node} sends no frame with a <x>_status signal", db.path)


@dataclass(frozen=True)
class PdoEntry:
    """One object mapped into a PDO."""
    index: int
    subindex: int
    bits: int
    data_type: int
    role: str                  # objects.PdoRole.role
    name: str                  # the rig.yaml name (statusword, ...)

    @property
    def fmt(self) -> str:
        return TYPE_FORMAT[self.data_type]

    @property
    def mapping(self) -> int:
        """The value of its 0x1600/0x1A00 mapping entry."""
        return (self.index << 16) | (self.subindex << 8) | self.bits


@dataclass(frozen=True)
class PdoConfig:
    """One RPDO or TPDO of a drive."""
    kind: str                  # "rpdo" | "tpdo"
    number: int                # 1-based
    cob_id: int
    trans_type: int            # 1..240: every n-th SYNC; 255: event driven
    every: int                 # sent every n-th SYNC (TPDO: by the drive; RPDO: by the rig)
    entries: tuple[PdoEntry, ...]
    event_timer_ms: int        # RPDO: deadline monitoring; TPDO: 0
    stale_s: float             # TPDO: the rig's staleness limit
    key: str                   # "drives.AMP_P.tpdo[1]" for messages

    @property
    def length(self) -> int:
        return sum(e.bits for e in self.entries) // 8

    @property
    def comm_index(self) -> int:
        return (0x1400 if self.kind == "rpdo" else 0x1800) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1600 if self.kind == "rpdo" else 0x1A00) + self.number - 1


@dataclass(frozen=True)
class StartupObject:
    """One object the start-up sets: written and read back, or (read-only in the EDS)
    read and compared."""
    index: int
    subindex: int
    value: int
    data_type: int
    writable: bool
    key: str                   # what configures it, for messages

    @property
    def label(self) -> str:
        return object_label(self.index, self.subindex)


@dataclass(frozen=True)
class Timeouts:
    boot_s: float = 2.0        # NMT reset communication -> boot-up message
    sdo_s: float = 0.1         # an SDO request -> its response
    state_s: float = 0.5       # a 402 transition (or NMT start -> heartbeat OPERATIONAL)


@dataclass(frozen=True)
class DriveConfig:
    """One of the four drives (AMP_P, AMP_S, INV_D, INV_L)."""
    name: str
    profile: str
    bus: str
    where: str                         # "FILE:LINE" of its entry
    node_id: int = 0
    eds: Eds | None = None
    mode: int = 10
    signals: DeviceSignals | None = None
    scaling: Scaling = field(default_factory=Scaling)
    lost_link: str = "torque_off"
    heartbeat_ms: int = 10
    heartbeat_stale_s: float = 0.04
    consumer_heartbeat_ms: int = 20
    rpdo_timeout_ms: int = 20
    emcy_inhibit_ms: int = 50
    rpdos: tuple[PdoConfig, ...] = ()
    tpdos: tuple[PdoConfig, ...] = ()
    sdo: tuple[tuple[int, int, int], ...] = ()
    objects: tuple[StartupObject, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.name} (node {self.node_id})"

    @property
    def emcy_id(self) -> int:
        return EMCY_BASE + self.node_id

    @property
    def heartbeat_id(self) -> int:
        return HEARTBEAT_BASE + self.node_id

    @property
    def sdo_ids(self) -> tuple[int, int]:
        """(request 0x600 + id, response 0x580 + id)."""
        return SDO_RX_BASE + self.node_id, SDO_TX_BASE + self.node_id

    def cob_ids(self) -> dict[int, str]:
        """Every COB-ID this drive uses -> what it is."""
        out = {self.emcy_id: "EMCY", self.heartbeat_id: "heartbeat",
               self.sdo_ids[0]: "SDO request", self.sdo_ids[1]: "SDO response"}
        for p in self.rpdos + self.tpdos:
            out[p.cob_id] = f"{p.kind.upper()}{p.number}"
        return out


@dataclass(frozen=True)
class CanopenConfig:
    """`buses:`, `canopen:` and `drives:` of rig.yaml, checked together."""
    buses: dict[str, BusConfig]
    drives: dict[str, DriveConfig]
    master_node_id: int = 127
    heartbeat_ms: int = 10
    sync_hz: dict[str, float] = field(default_factory=dict)
    timeouts: Timeouts = field(default_factory=Timeouts)
    path: str = ""

    def on_bus(self, bus: str) -> list[DriveConfig]:
        """The CiA 402 drives on ``bus``, in node-id order."""
        return sorted((d for d in self.drives.values() if d.profile == "cia402" and d.bus == bus),
                      key=lambda d: d.node_id)

    @property
    def cia402(self) -> list[DriveConfig]:
        return [d for d in self.drives.values() if d.profile == "cia402"]

    @property
    def master_heartbeat_id(self) -> int:
        return HEARTBEAT_BASE + self.master_node_id

    def sync_period_s(self, bus: str) -> float:
        hz = self.sync_hz.get(bus, 0.0)
        return 1.0 / hz if hz else 0.0


# -- parsing ---------------------------------------------------------------------------
def _where(sec: Section, key: str | None = None) -> str:
    return f"{sec.file}:{sec.line_of(key) if key else sec.line or ''}"


def _base_dir(sec: Section) -> Path:
    return Path(sec.file).parent if sec.file and not sec.file.startswith("<") else Path.cwd()


def buses_from_section(root: Section) -> dict[str, BusConfig]:
    """`buses:` (name -> BusConfig keys); without it the one bus of `bus:` as DEFAULT_BUS."""
    if not root.has("buses"):
        return {DEFAULT_BUS: BusConfig.from_section(root.section("bus", default_empty=True))}
    sec = root.section("buses")
    if not sec.keys():
        raise sec.error(None, "declares no bus")
    out = {}
    for name in sec.keys():
        if not isinstance(name, str) or not name.isidentifier():
            raise sec.error(name, f"bus name {name!r} must be a plain name (letters, digits, _)")
        out[name] = BusConfig.from_section(sec.section(name, default_empty=True))
    sec.done()
    return out


def drives_from_section(root: Section, db: Database, commands: frozenset | None = None
                        ) -> CanopenConfig:
    """`buses:`, `canopen:` and `drives:` of the whole rig.yaml ``root``. ``commands``: the
    signal names the rig's cycle writes (default: every DBC signal the controller node sends)."""
    if commands is None:
        commands = frozenset(k for fc in db.sent_by([db.controller]) for k in fc.keys)
    buses = buses_from_section(root)
    co = root.section("canopen", default_empty=True)
    master = co.integer("master_node_id", min=1, max=127, default=127)
    hb_ms = co.integer("heartbeat_ms", min=1, max=65535, default=10)
    sync_sec = co.section("sync_hz", default_empty=True)
    sync_hz = {}
    for bus in sync_sec.keys():
        if bus not in buses:
            raise sync_sec.error(bus, f"bus '{bus}' is not declared in buses: "
                                 f"({', '.join(buses)})")
        sync_hz[bus] = sync_sec.number(bus, unit="Hz", min=0, max=10_000)
    sync_sec.done()
    to = co.section("timeouts", default_empty=True)
    timeouts = Timeouts(boot_s=to.number("boot_ms", unit="ms", positive=True, default=2000) / 1e3,
                        sdo_s=to.number("sdo_ms", unit="ms", positive=True, default=100) / 1e3,
                        state_s=to.number("state_ms", unit="ms", positive=True, default=500) / 1e3)
    to.done()
    co.done()
    cfg_partial = CanopenConfig(buses, {}, master, hb_ms, sync_hz, timeouts, root.file)
    drives: dict[str, DriveConfig] = {}
    sec = root.section("drives", default_empty=True)
    for name in sec.keys():
        if name not in DEFAULT_LOST_LINK:
            raise sec.error(name, f"unknown drive '{name}' (drives: {', '.join(DEFAULT_LOST_LINK)})")
        drives[name] = _drive(name, sec.section(name), db, cfg_partial, commands)
    sec.done()
    only = next(iter(buses)) if len(buses) == 1 else None
    for name in DEFAULT_LOST_LINK:      # a drive not named: today's DBC device
        if name not in drives:
            if only is None:
                raise sec.error(None, f"drive {name} missing: with several buses every drive "
                                      f"names its profile and bus")
            drives[name] = DriveConfig(name, "dbc", only, _where(sec))
    cfg = CanopenConfig(buses, drives, master, hb_ms, sync_hz, timeouts, root.file)
    _check_buses(cfg, co, sec)
    return cfg


def _drive(name: str, sec: Section, db: Database, cfg: CanopenConfig,
           commands: frozenset) -> DriveConfig:
    where = _where(sec)
    profile = sec.string("profile", choices=PROFILES)
    buses = cfg.buses
    if sec.has("bus"):
        bus = sec.string("bus")
        if bus not in buses:
            raise sec.error("bus", f"bus '{bus}' is not declared in buses: ({', '.join(buses)})")
    elif len(buses) == 1:
        bus = next(iter(buses))
    else:
        raise sec.error(None, f"missing key '{sec.key_path('bus')}' (buses: {', '.join(buses)})")
    if profile == "dbc":
        sec.done()
        return DriveConfig(name, "dbc", bus, where)
    node_id = sec.integer("node_id", min=1, max=127)
    eds_text = sec.string("eds")
    eds = load_eds(_base_dir(sec) / eds_text, node_id)
    signals = device_signals(db, name)
    mode = sec.integer("mode", default=10)
    if mode not in SUPPORTED_MODES:
        raise sec.error("mode", f"mode {mode} not supported (10 CST, 4 profile torque, 9 CSV)")
    if mode == 9 and signals.velocity_cmd not in commands:
        raise sec.error("mode", f"9 (CSV) takes target velocity 0x60FF from "
                                f"{signals.velocity_cmd}, which the rig's cycle does not write "
                                f"(it writes {signals.torque_cmd}): use 10 (CST) or 4")
    lost = sec.string("lost_link", choices=LOST_LINK_REACTIONS, default=DEFAULT_LOST_LINK[name])
    hb = sec.integer("heartbeat_ms", min=1, max=65535, default=10)
    hb_stale = sec.number("heartbeat_stale_ms", unit="ms", min=hb,
                          default=DEFAULT_STALE_PERIODS * hb)
    consumer = sec.integer("consumer_heartbeat_ms", min=0, max=65535, default=2 * cfg.heartbeat_ms)
    if consumer and consumer <= cfg.heartbeat_ms:
        raise sec.error("consumer_heartbeat_ms", f"{consumer} ms is not longer than the rig's "
                        f"heartbeat period canopen.heartbeat_ms = {cfg.heartbeat_ms} ms")
    rpdo_to = sec.integer("rpdo_timeout_ms", min=0, max=65535, default=20)
    inhibit = sec.integer("emcy_inhibit_ms", min=0, max=6553, default=50)
    scaling = _scaling(sec.section("scaling", default_empty=True))
    sync_s = cfg.sync_period_s(bus)
    if mode in SYNC_MODES and not sync_s:
        raise sec.error("mode", f"mode {mode} ({SUPPORTED_MODES[mode]}) runs on SYNC: set "
                                f"canopen.sync_hz.{bus}")
    rpdos = _pdos(sec, "rpdo", eds, node_id, mode, sync_s, rpdo_to)
    tpdos = _pdos(sec, "tpdo", eds, node_id, mode, sync_s, 0)
    _check_mapping(sec, name, mode, rpdos, tpdos, signals)
    sdo = _extra_sdo(sec.section("sdo", default_empty=True))
    sec.done()
    drive = DriveConfig(name, "cia402", bus, where, node_id, eds, mode, signals, scaling, lost,
                        hb, hb_stale / 1e3, consumer, rpdo_to, inhibit, rpdos, tpdos, sdo)
    objects = _startup_objects(drive, cfg, sec)
    _check_mode_supported(drive, sec)
    return dataclasses.replace(drive, objects=objects)


def _pair(sec: Section, key: str, default: tuple[int, int]) -> tuple[int, int]:
    value = sec.raw(key, default)
    if (not isinstance(value, (list, tuple)) or len(value) != 2 or
            not all(isinstance(v, int) and not isinstance(v, bool) and 0 < v < 2 ** 32
                    for v in value)):
        raise sec.error(key, f"expected [numerator, denominator], two whole numbers 1..2^32-1, "
                             f"got {value!r}")
    return int(value[0]), int(value[1])


def _scaling(sec: Section) -> Scaling:
    d = Scaling()
    rated = sec.integer("rated_torque_mNm", min=1, max=2 ** 32 - 1, default=d.rated_torque_mNm)
    max_t = sec.integer("max_torque_permille", min=1, max=32767, default=d.max_torque_permille)
    enc = _pair(sec, "encoder", d.encoder)
    gear = _pair(sec, "gear", d.gear)
    feed = _pair(sec, "feed", d.feed)
    vel = sec.string("velocity_unit", choices=tuple(VELOCITY_UNITS), default=d.velocity_unit)
    sec.done()
    return Scaling(rated, max_t, enc, gear, feed, vel)


def _pdos(sec: Section, kind: str, eds: Eds, node_id: int, mode: int, sync_s: float,
          event_timer_ms: int) -> tuple[PdoConfig, ...]:
    comm0 = 0x1400 if kind == "rpdo" else 0x1800
    base = RPDO_BASE if kind == "rpdo" else TPDO_BASE
    items = sec.items(kind) if sec.has(kind) else []
    if not items:
        raise sec.error(None, f"missing key '{sec.key_path(kind)}' (a list of {kind.upper()}s, "
                              f"each {{map: [...]}})")
    out = []
    for i, entry, line in items:
        key = f"{sec.key_path(kind)}[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError("expected a mapping {map: [...], every: n}", sec.file, line, key)
        p = Section(entry, sec.file, key, line)
        number = i + 1
        if eds.variable(comm0 + number - 1, 1) is None:
            raise ConfigError(f"object {object_label(comm0 + number - 1)} missing ({kind.upper()}"
                              f"{number} communication parameters, {key})", eds.path)
        default_cob = base[number - 1] + node_id if number <= len(base) else None
        cob = p.integer("cob_id", min=1, max=0x7FF, default=default_cob)
        if cob is None:
            raise p.error(None, f"missing key '{key}.cob_id' (only PDOs 1-4 have a default)")
        every = p.integer("every", min=1, max=240, default=1)
        stale_ms = p.number("stale_ms", unit="ms", min=0, default=None)
        names = p.raw("map")
        if not isinstance(names, list) or not names:
            raise p.error("map", "expected a list of objects "
                                 f"({', '.join(r for r, v in ROLES.items() if _dir(v, kind))})")
        entries = []
        bits = 0
        for name in names:
            role = ROLES.get(name) if isinstance(name, str) else None
            if role is None or not _dir(role, kind):
                raise p.error("map", f"{name!r} cannot be mapped into a {kind.upper()} (one of "
                              f"{', '.join(r for r, v in ROLES.items() if _dir(v, kind))})")
            var = eds.require(role.index, role.subindex, f"{key}.map: {name}")
            if not var.pdo_mappable:
                raise ConfigError(f"object {object_label(role.index, role.subindex)} ({name}) "
                                  f"is not PDO-mappable (PDOMapping=0; {key}.map)", eds.path)
            if var.data_type not in TYPE_FORMAT:
                raise ConfigError(f"object {object_label(role.index, role.subindex)} ({name}) "
                                  f"has data type 0x{var.data_type:04X}, not a number type",
                                  eds.path)
            entries.append(PdoEntry(role.index, role.subindex, TYPE_BITS[var.data_type],
                                    var.data_type, role.role, name))
            bits += TYPE_BITS[var.data_type]
        if bits > MAX_PDO_BITS:
            raise p.error("map", f"{bits} bits ({bits // 8} bytes) is over the 8 bytes of a "
                                 f"classic CAN frame")
        period_s = every * sync_s if sync_s else 0.0
        if kind == "tpdo":
            trans = every if mode in SYNC_MODES else 255
            if trans == 255:
                raise p.error(None, f"mode {mode} without SYNC: TPDOs on an event timer are "
                                    "not supported by the rig's codec (use mode 10)")
            stale = (stale_ms / 1e3 if stale_ms is not None
                     else DEFAULT_STALE_PERIODS * period_s)
            if stale < period_s - 1e-12:
                raise p.error("stale_ms", f"{1e3 * stale:g} ms is shorter than one period "
                                          f"({1e3 * period_s:g} ms)")
        else:
            trans = 1 if mode in SYNC_MODES else 255
            if stale_ms is not None:
                raise p.error("stale_ms", "an RPDO is the rig's own: its deadline is "
                                          "rpdo_timeout_ms of the drive")
            stale = 0.0
            if event_timer_ms and period_s and event_timer_ms / 1e3 <= period_s:
                raise sec.error("rpdo_timeout_ms", f"{event_timer_ms} ms is not longer than the "
                                f"RPDO period {1e3 * period_s:g} ms")
        p.done()
        out.append(PdoConfig(kind, number, cob, trans, every, tuple(entries), event_timer_ms,
                             stale, key))
    return tuple(out)


def _dir(role, kind: str) -> bool:
    return role.direction == ("rx" if kind == "rpdo" else "tx")


def _check_mapping(sec: Section, name: str, mode: int, rpdos, tpdos, signals: DeviceSignals):
    """Each object mapped once; the RPDOs carry the controlword and the mode's target, the
    TPDOs everything the cycle reads."""
    seen: dict[str, str] = {}
    for p in rpdos + tpdos:
        for e in p.entries:
            if e.name in seen:
                raise sec.error(p.kind, f"{e.name} is mapped twice ({seen[e.name]} and {p.key})")
            seen[e.name] = p.key
    target = "target_velocity" if mode == 9 else "target_torque"
    need = {"controlword": f"{signals.enable} (the drive's state machine)",
            target: signals.velocity_cmd if mode == 9 else signals.torque_cmd,
            "statusword": signals.status, "position_actual": signals.theta,
            "velocity_actual": signals.omega, "torque_actual": signals.torque_act}
    for obj, signal in need.items():
        if obj not in seen:
            kind = "rpdo" if ROLES[obj].direction == "rx" else "tpdo"
            raise sec.error(kind, f"{obj} ({object_label(ROLES[obj].index)}) is mapped in no "
                                  f"{kind.upper()}: it carries {signal}")
    if mode != 9 and "target_velocity" in seen:
        raise sec.error("rpdo", f"target_velocity is for mode 9 (CSV), not mode {mode}")


def _number_key(key) -> tuple[int, int]:
    """'0x6087' | '0x2001:2' | 24711 -> (index, subindex)."""
    if isinstance(key, int) and not isinstance(key, bool):
        return key, 0
    if isinstance(key, str):
        idx, _, sub = key.partition(":")
        try:
            return int(idx, 0), int(sub, 0) if sub else 0
        except ValueError:
            pass
    raise ValueError(key)


def _extra_sdo(sec: Section) -> tuple[tuple[int, int, int], ...]:
    out = []
    for key in sec.keys():
        try:
            index, sub = _number_key(key)
        except ValueError:
            raise sec.error(key, "expected an object index (0x6087) or index:subindex "
                                 "(0x2001:2)") from None
        if not (0x1000 <= index <= 0xFFFF and 0 <= sub <= 0xFF):
            raise sec.error(key, "index must be 0x1000..0xFFFF, subindex 0..255")
        out.append((index, sub, sec.integer(key)))
    sec.done()
    return tuple(out)


def _startup_objects(d: DriveConfig, cfg: CanopenConfig, sec: Section
                     ) -> tuple[StartupObject, ...]:
    """What the start-up sets, in order (PDOs disabled while their mapping is written)."""
    eds = d.eds
    plan: list[tuple[int, int, int, str]] = []
    sync_s = cfg.sync_period_s(d.bus)
    if sync_s:
        plan += [(0x1005, 0, SYNC_ID, f"canopen.sync_hz.{d.bus}"),
                 (0x1006, 0, round(sync_s * 1e6), f"canopen.sync_hz.{d.bus}")]
    plan.append((0x1014, 0, d.emcy_id, "node_id (EMCY 0x80 + node id)"))
    if d.emcy_inhibit_ms:
        plan.append((0x1015, 0, 10 * d.emcy_inhibit_ms, "emcy_inhibit_ms"))
    plan += [(0x1016, 1, (cfg.master_node_id << 16) | d.consumer_heartbeat_ms,
              "consumer_heartbeat_ms"),
             (0x1017, 0, d.heartbeat_ms, "heartbeat_ms")]
    used = {p.number for p in d.rpdos}, {p.number for p in d.tpdos}
    for kind, pdos, comm0, base, numbers in (("rpdo", d.rpdos, 0x1400, RPDO_BASE, used[0]),
                                             ("tpdo", d.tpdos, 0x1800, TPDO_BASE, used[1])):
        for p in pdos:
            k = p.key
            plan.append((p.comm_index, 1, p.cob_id | PDO_NOT_VALID, f"{k} (disabled to map)"))
            plan.append((p.map_index, 0, 0, f"{k}.map"))
            for j, e in enumerate(p.entries, 1):
                plan.append((p.map_index, j, e.mapping, f"{k}.map: {e.name}"))
            plan.append((p.map_index, 0, len(p.entries), f"{k}.map"))
            plan.append((p.comm_index, 2, p.trans_type, f"{k}.every"))
            if eds.variable(p.comm_index, 5) is not None:
                plan.append((p.comm_index, 5, p.event_timer_ms,
                             "rpdo_timeout_ms" if kind == "rpdo" else k))
            plan.append((p.comm_index, 1, p.cob_id, k))
        # every other PDO of the EDS is switched off: the bus carries what was planned
        n = len(pdos) + 1
        while eds.variable(comm0 + n - 1, 1) is not None:
            cob = eds.default(comm0 + n - 1, 1)
            cob = (cob if isinstance(cob, int) else (base[n - 1] + d.node_id if n <= 4 else 0))
            plan.append((comm0 + n - 1, 1, (cob & 0x7FF) | PDO_NOT_VALID,
                         f"{kind.upper()}{n} unused (disabled)"))
            n += 1
    code_6007, code_605a = REACTION_OBJECTS[d.lost_link]
    plan += [(0x6060, 0, d.mode, "mode"),
             (0x6007, 0, code_6007, f"lost_link: {d.lost_link}"),
             (0x605A, 0, code_605a, f"lost_link: {d.lost_link}"),
             (0x605C, 0, DISABLE_OPERATION_CODE, "en = 0: disable operation, torque off at once"),
             (0x605E, 0, FAULT_REACTION_CODE, "a fault: torque off")]
    plan += [(i, s, v, k) for i, s, v, k in d.scaling.objects()]
    plan += [(i, s, v, f"sdo.{object_label(i, s)}") for i, s, v in d.sdo]
    out = []
    for index, sub, value, key in plan:
        var = eds.require(index, sub, f"drives.{d.name}: {key}")
        if var.data_type not in TYPE_FORMAT or var.data_type in (0x8, 0x11):
            raise ConfigError(f"object {object_label(index, sub)} has data type "
                              f"0x{var.data_type:04X}: the start-up writes integers only", eds.path)
        try:
            var.encode_raw(value)
        except (ValueError, TypeError):
            raise sec.error(None, f"{key}: {value} does not fit object {object_label(index, sub)} "
                                  f"({var.name}) of {eds.path}") from None
        lo, hi = var.min, var.max
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise sec.error(None, f"{key}: {value} is outside [{lo}, {hi}] of object "
                                  f"{object_label(index, sub)} ({var.name}) in {eds.path}")
        out.append(StartupObject(index, sub, value, var.data_type, var.writable, key))
    # a read-only object holds what it holds: the configuration must expect exactly that
    for o in out:
        if not o.writable:
            default = eds.default(o.index, o.subindex)
            if default is not None and default != o.value:
                raise sec.error(None, f"{o.key}: object {o.label} is read-only in {eds.path} "
                                      f"with value {default}, not {o.value}")
    return tuple(out)


def _check_mode_supported(d: DriveConfig, sec: Section) -> None:
    supported = d.eds.default(0x6502)
    bit = MODE_SUPPORTED_BIT.get(d.mode)
    if isinstance(supported, int) and bit and not supported & bit:
        raise sec.error("mode", f"{d.mode} ({MODES[d.mode]}) is not in the drive's supported "
                                f"modes 0x6502 = 0x{supported:08X} ({d.eds.path})")


def _check_buses(cfg: CanopenConfig, co: Section, drives_sec: Section) -> None:
    """Per bus: node ids unique (the rig's own included), COB-IDs unique, SYNC where a
    drive needs it."""
    for bus in cfg.buses:
        on = cfg.on_bus(bus)
        owners: dict[int, str] = {}
        for d in on:
            if d.node_id == cfg.master_node_id:
                raise drives_sec.error(d.name, f"node_id {d.node_id} is the rig's own "
                                       f"(canopen.master_node_id) on bus {bus}")
            if d.node_id in owners:
                raise drives_sec.error(d.name, f"node_id {d.node_id} is used twice on bus "
                                       f"{bus} ({owners[d.node_id]} and {d.name})")
            owners[d.node_id] = d.name
        ids: dict[int, str] = {}
        if on:
            ids[cfg.master_heartbeat_id] = "the rig's heartbeat"
            if cfg.sync_hz.get(bus):
                ids[SYNC_ID] = "SYNC"
        for d in on:
            for cob, what in d.cob_ids().items():
                if ids.get(cob):
                    raise drives_sec.error(d.name, f"COB-ID 0x{cob:03X} ({d.name} {what}) is "
                                           f"also {ids[cob]} on bus {bus}")
                ids[cob] = f"{d.name} {what}"
