"""CAN settings from configs/rig.yaml: ``bus:`` (transport) and ``frames:`` (rates, ages).

``bus:`` keys: bitrate [bit/s], fd, data_bitrate [bit/s], max_load_pct [%], dbc (path,
relative to the YAML file), options (per python-can interface: extra Bus() keyword
arguments, e.g. ``options: {udp_multicast: {port: 43114}}``).

``frames:`` maps a DBC frame name to ``{rate_hz, stale_ms, phase, bus}``; every key optional:
rate_hz defaults to the DBC's GenMsgCycleTime, stale_ms (how old the last accepted frame
may be before it is stale; 0 = not checked, for IfActive frames only: a cyclic frame is
always aged) to 4 periods for cyclic frames and 0 for IfActive frames (the e-stop), phase
(the loop cycle, modulo the frame's period in cycles, on which the frame goes out) to a
spread chosen by ``schedule`` so that slow frames do not pile up on one cycle. A frame is
due on cycles where ``cycle % period == phase``. ``bus`` names the rig.yaml ``buses:``
entry the frame travels on (rig.canopen.config checks it; "" where there is one bus).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from plant.config import ConfigError, Section, config_path, unknown
from rig.can.dbc import Database, default_dbc_path, load_dbc
from rig.can.lockstep_bus import known_interfaces

__all__ = ["BusConfig", "FrameTiming", "CanConfig", "default_config_path", "frame_bits",
           "DEFAULT_STALE_PERIODS"]

def default_config_path() -> Path:
    """rig.yaml of the configuration directory (plant.config.config_dir)."""
    return config_path("rig.yaml")


DEFAULT_STALE_PERIODS = 4


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits on the wire of a classic data frame with ``dlc`` bytes, stuff bits
    and the 3-bit interframe space included: 8n + 47 + floor((34 + 8n - 1)/4) for an
    11-bit ID (135 for 8 bytes), 8n + 67 + floor((54 + 8n - 1)/4) for a 29-bit ID."""
    n = 8 * dlc
    if extended:
        return n + 67 + (54 + n - 1) // 4
    return n + 47 + (34 + n - 1) // 4


@dataclass(frozen=True)
class BusConfig:
    """``bus:`` of rig.yaml: how to open the bus and how full it may be."""
    bitrate: int = 1_000_000
    fd: bool = False
    data_bitrate: int = 5_000_000
    max_load_pct: float = 80.0
    dbc: str = field(default_factory=lambda: str(default_dbc_path()))
    options: dict = field(default_factory=dict)   # interface -> {kwarg: value}

    @classmethod
    def from_section(cls, sec: Section) -> "BusConfig":
        bitrate = int(sec.number("bitrate", unit="bit/s", min=10_000, max=1_000_000,
                                 default=1_000_000))
        fd = sec.boolean("fd", default=False)
        data_bitrate = int(sec.number("data_bitrate", unit="bit/s", min=bitrate,
                                      max=12_000_000, default=5_000_000))
        max_load = sec.number("max_load_pct", unit="%", min=1, max=100, default=80.0)
        dbc = sec.string("dbc", default="")
        base = Path(sec.file).parent if sec.file and not sec.file.startswith("<") else Path.cwd()
        dbc_path = str((base / dbc) if dbc else default_dbc_path())
        options: dict = {}
        opt = sec.section("options", default_empty=True)
        known = known_interfaces()
        for name in opt.keys():
            if name not in known:
                raise opt.error(name, unknown("python-can interface", name, sorted(known)))
            kw = opt.section(name)
            values = {}
            for key in kw.keys():
                value = kw.raw(key)
                if isinstance(value, (dict, list)) or value is None:
                    raise kw.error(key, "expected a plain value (text, number, true/false)")
                values[str(key)] = value
            kw.done()
            options[name] = values
        opt.done()
        sec.done()
        return cls(bitrate, fd, data_bitrate, max_load, dbc_path, options)


@dataclass(frozen=True)
class FrameTiming:
    """When a frame goes out and how old it may get; ``period_s`` = 1 / rate_hz."""
    name: str
    rate_hz: float
    stale_s: float            # 0: age not checked
    phase: int | None = None  # None: chosen by CanConfig.schedule
    where: str = ""           # "FILE:LINE" of its rig.yaml entry, for messages
    bus: str = ""             # its `buses:` entry ("" : the only bus)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


class CanConfig:
    """The bus settings, the compiled DBC and every frame's timing, checked together."""

    def __init__(self, bus: BusConfig, db: Database, timing: dict[str, FrameTiming]):
        self.bus, self.db, self.timing = bus, db, timing

    @classmethod
    def from_section(cls, root: Section) -> "CanConfig":
        """From the whole rig.yaml: reads ``bus:`` and ``frames:`` (other sections are
        left to their readers)."""
        bus = BusConfig.from_section(root.section("bus", default_empty=True))
        db = load_dbc(bus.dbc)
        return cls(bus, db, timings_from_section(root.section("frames", default_empty=True), db))

    @classmethod
    def load(cls, path: str | Path | None = None) -> "CanConfig":
        return cls.from_section(Section.load(path or default_config_path()))

    @classmethod
    def default(cls) -> "CanConfig":
        return cls.load(default_config_path())

    def schedule(self, dt: float = 1e-3) -> dict[str, tuple[int, int]]:
        """frame name -> (period in loop cycles, phase); see ``_plan``."""
        return self._plan(dt)[0]

    def cycle_bits(self, dt: float = 1e-3) -> list[int]:
        """Worst-case bits put on the bus in each loop cycle of one hyperperiod."""
        return self._plan(dt)[1]

    def _plan(self, dt: float) -> tuple[dict[str, tuple[int, int]], list[int]]:
        """frame name -> (period in loop cycles, phase) for a loop of step ``dt`` [s].

        Frames faster than the loop, or whose period is not a whole number of cycles, are
        a ConfigError naming their rig.yaml entry. Free phases are spread greedily
        (biggest frames first, each on the phase whose busiest cycle is least loaded) so
        that the worst single cycle carries as few bits as possible; the result depends
        only on the configuration, so both ends of a lockstep run agree."""
        periods: dict[str, int] = {}
        for name, t in self.timing.items():
            cycles = 1.0 / (t.rate_hz * dt)
            n = round(cycles)
            if n < 1 or abs(cycles - n) > 1e-6 * max(1.0, cycles):
                raise ConfigError(
                    f"{t.rate_hz:g} Hz is not the loop rate {1 / dt:g} Hz divided by a whole "
                    f"number", *_where(t.where), f"frames.{name}.rate_hz")
            if t.phase is not None and t.phase >= n:
                raise ConfigError(f"must be < the frame's period of {n} cycles, got {t.phase}",
                                  *_where(t.where), f"frames.{name}.phase")
            periods[name] = n
        hyper = 1
        for n in periods.values():
            hyper = math.lcm(hyper, n)
        hyper = min(hyper, 100_000)
        load = [0] * hyper
        out: dict[str, tuple[int, int]] = {}

        def place(name: str, phase: int) -> None:
            n, bits = periods[name], self.bits(name)
            for c in range(phase, hyper, n):
                load[c] += bits
            out[name] = (n, phase)

        fixed = [nm for nm, t in self.timing.items() if t.phase is not None or periods[nm] == 1]
        for name in sorted(fixed, key=lambda nm: self.db.frame(nm).frame_id):
            place(name, self.timing[name].phase or 0)
        free = [nm for nm in self.timing if nm not in out]
        free.sort(key=lambda nm: (-self.bits(nm) * (hyper // periods[nm]),
                                  self.db.frame(nm).frame_id))
        for name in free:
            n = periods[name]
            best = min(range(n), key=lambda p: (max(load[p::n]), sum(load[p::n]), p))
            place(name, best)
        return {nm: out[nm] for nm in self.timing}, load

    def bits(self, name: str) -> int:
        return frame_bits(self.db.frame(name).length)


def _where(where: str) -> tuple[str | None, int | None]:
    if not where:
        return None, None
    file, _, line = where.rpartition(":")
    return (file, int(line)) if line.isdigit() else (where, None)


def timings_from_section(sec: Section, db: Database) -> dict[str, FrameTiming]:
    """``frames:`` of rig.yaml, checked against the DBC; every DBC frame gets a timing."""
    out: dict[str, FrameTiming] = {}
    for name in sec.keys():
        if name not in db.frames:
            raise sec.error(name, f"unknown frame '{name}' (frames of {Path(db.path).name}: "
                            f"{', '.join(db.frames)})")
    for name, fc in db.frames.items():
        entry = sec.section(name, default_empty=True) if sec.has(name) else Section(
            None, sec.file, sec.key_path(name), sec.line)
        rate = entry.number("rate_hz", unit="Hz", min=0.01, max=10_000,
                            default=1000.0 / fc.cycle_time_ms)
        default_stale = 0.0 if fc.send_type == "IfActive" else DEFAULT_STALE_PERIODS * 1000 / rate
        stale_ms = entry.number("stale_ms", unit="ms", min=0, max=60_000, default=default_stale)
        if stale_ms == 0 and fc.send_type != "IfActive":
            raise entry.error("stale_ms", "0 (not checked) is for frames sent only while "
                              "active (the e-stop); a cyclic frame must be aged: a stale "
                              f"sensor or command stops the rig (default {default_stale:g} ms)")
        if 0 < stale_ms < 1000 / rate - 1e-9:
            raise entry.error("stale_ms", f"{stale_ms:g} ms is shorter than one period "
                              f"({1000 / rate:g} ms at {rate:g} Hz)")
        phase = entry.integer("phase", min=0, default=None)
        bus = entry.string("bus", default="")
        entry.done()
        out[name] = FrameTiming(name, float(rate), stale_ms / 1000.0, phase,
                                f"{sec.file}:{sec.line_of(name) or ''}", bus)
    sec.done()
    return out
