"""Worst-case bus load of a frame set: per frame and in total, stuff bits counted.

Load of a frame = worst-case bits (rig.can.config.frame_bits) x rate / bitrate. IfActive
frames (the e-stop) count at their repetition rate: the worst case is the e-stop
pressed. ``peak_cycle_pct`` is the busiest single loop cycle with the phases of
CanConfig.schedule (the 1 kHz set plus the slow frames due on that cycle) as a share of
one cycle's bit time. ``check_bus_load`` is what ``rig run`` and ``rig sim`` call at
start: over ``bus.max_load_pct`` is a refusal carrying the figures.
"""
from __future__ import annotations

from dataclasses import dataclass

from rig.can.config import CanConfig, frame_bits
from rig.errors import UserError

__all__ = ["LoadRow", "BusLoadReport", "bus_load", "check_bus_load", "bench", "load_row",
           "load_report"]


@dataclass(frozen=True)
class LoadRow:
    name: str
    frame_id: int
    sender: str
    dlc: int
    bits: int          # worst case, stuffing included
    rate_hz: float
    bits_per_s: float
    load_pct: float


@dataclass(frozen=True)
class BusLoadReport:
    rows: tuple[LoadRow, ...]
    bitrate: int
    max_load_pct: float
    total_pct: float
    peak_cycle_pct: float
    dt: float

    @property
    def ok(self) -> bool:
        return self.total_pct <= self.max_load_pct

    def table(self) -> str:
        lines = [f"{'frame':<14} {'id':>5} {'sender':<6} {'dlc':>3} {'bits':>4} "
                 f"{'rate Hz':>8} {'bit/s':>8} {'load %':>7}"]
        for r in self.rows:
            lines.append(f"{r.name:<14} 0x{r.frame_id:03X} {r.sender:<6} {r.dlc:>3} {r.bits:>4} "
                         f"{r.rate_hz:>8g} {r.bits_per_s:>8.0f} {r.load_pct:>7.2f}")
        total_bits = sum(r.bits_per_s for r in self.rows)
        lines.append(f"{'total':<14} {'':>5} {'':<6} {'':>3} {'':>4} {'':>8} "
                     f"{total_bits:>8.0f} {self.total_pct:>7.2f}")
        lines.append(f"worst-case load {self.total_pct:.2f} % of {self.bitrate} bit/s "
                     f"(limit bus.max_load_pct {self.max_load_pct:g} %); busiest "
                     f"{self.dt * 1e3:g} ms cycle {self.peak_cycle_pct:.1f} %")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"bitrate": self.bitrate, "max_load_pct": self.max_load_pct,
                "bus_load_pct": round(self.total_pct, 3),
                "peak_cycle_pct": round(self.peak_cycle_pct, 3), "dt": self.dt,
                "frames": [{"name": r.name, "id": r.frame_id, "sender": r.sender,
                            "dlc": r.dlc, "bits": r.bits, "rate_hz": r.rate_hz,
                            "bits_per_s": r.bits_per_s, "load_pct": round(r.load_pct, 3)}
                           for r in self.rows]}


def load_row(name: str, frame_id: int, sender: str, dlc: int, rate_hz: float,
             bitrate: int) -> LoadRow:
    """One frame's worst-case load: frame_bits(dlc) x rate_hz of ``bitrate``."""
    bits = frame_bits(dlc)
    bps = bits * rate_hz
    return LoadRow(name, frame_id, sender, dlc, bits, rate_hz, bps, 100.0 * bps / bitrate)


def load_report(rows, bitrate: int, max_load_pct: float, dt: float,
                cycle_bits: list[int]) -> BusLoadReport:
    """The report of ``rows`` (in ID order) with the bits of each loop cycle of one
    hyperperiod (the busiest gives peak_cycle_pct)."""
    rows = tuple(sorted(rows, key=lambda r: (r.frame_id, r.name)))
    total = sum(r.load_pct for r in rows)
    peak = 100.0 * max(cycle_bits) / (bitrate * dt) if cycle_bits else 0.0
    return BusLoadReport(rows, bitrate, max_load_pct, total, peak, dt)


def bus_load(cfg: CanConfig, dt: float = 1e-3) -> BusLoadReport:
    """The worst-case load table of ``cfg`` for a loop of step ``dt`` [s]."""
    rows = []
    for name, t in cfg.timing.items():
        fc = cfg.db.frame(name)
        rows.append(load_row(name, fc.frame_id, fc.sender, fc.length, t.rate_hz,
                             cfg.bus.bitrate))
    return load_report(rows, cfg.bus.bitrate, cfg.bus.max_load_pct, dt, cfg.cycle_bits(dt))


def check_bus_load(cfg: CanConfig, dt: float = 1e-3) -> BusLoadReport:
    """The report, or a UserError with the figures when over ``bus.max_load_pct``."""
    report = bus_load(cfg, dt)
    if not report.ok:
        top = sorted(report.rows, key=lambda r: -r.load_pct)
        figures = ", ".join(f"{r.name} {r.load_pct:.2f} %" for r in top if r.load_pct > 0)
        raise UserError(
            f"worst-case CAN bus load {report.total_pct:.2f} % of {report.bitrate} bit/s is over "
            f"bus.max_load_pct {report.max_load_pct:g} % ({figures}); lower frame rates in "
            f"rig.yaml frames: (see `rig bus-load`)")
    return report
