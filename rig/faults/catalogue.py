"""The fault catalogue: every fault the rig claims to handle, with its detection bound.

Each fault is listed in ``catalogue()`` with its detection bound (``bound_ms``, measured
from the injection time unless ``condition`` says otherwise) and its outcome: "stop"
(detected within the bound, the safe stop runs, the run ends non-zero) or "tolerate"
(counted and logged, the run completes). ``bound_ms`` is None for a tolerated fault
nothing has to detect (noise the controllers ride out). ``make(db)`` gives the actions
(rig.faults.actions) that rig.faults.injector applies; ``rig run SEQ --inject
NAME@SECONDS`` names a fault of this list (``parse_inject``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from plant.config import unknown
from rig.can.config import CanConfig
from rig.can.dbc import Database
from rig.errors import UserError
from rig.faults.actions import Corrupt, Drop, Freeze, Noise, Other
from rig.safety.settings import WatchdogConfig
from rig.safety.watchdogs import feedback_frames

DT_MS = 1.0        # loop step of the bounds [ms] (loop.dt in configs/rig.yaml)
GROSS_SLIP_RAMP_S = 0.2   # s, the gross slip fault's loss of traction develops over this
                          # (a step no actuator can answer: docs/faults.md)
MARGIN_MS = 3.0    # transport and decode latency allowed on top of a detection rule [ms]


# -- the catalogue ----------------------------------------------------------------------
@dataclass
class Fault:
    name: str
    description: str
    bound_ms: float | None
    outcome: str                 # "stop" | "tolerate"
    where: str                   # sim device | bus | rig loop | plant
    make: Callable[[Database], list] = field(repr=False)
    condition: str = ""          # when the bound holds, if not from the injection time

    def as_json(self) -> dict:
        return {"name": self.name, "bound_ms": self.bound_ms, "outcome": self.outcome}


def rig_catalogue(rc) -> list[Fault]:
    """The catalogue of the rig configured by ``rc`` (rig.rigconfig.RigConfig): its
    frames, watchdogs and simulated devices' watchdog."""
    return catalogue(rc.can, rc.watchdogs, rc.sim.device_watchdog_s * 1e3)


def catalogue(can_cfg: CanConfig | None = None, wd: WatchdogConfig | None = None,
              device_watchdog_ms: float = 20.0) -> list[Fault]:
    """Every fault with its bound, from the frames (DBC, rates and staleness limits of
    rig.yaml ``frames:``) and the watchdog settings. device_watchdog_ms: the simulated
    devices' sim.device_watchdog_ms (no heartbeat this long: torque off)."""
    can_cfg = can_cfg or CanConfig.default()
    wd = wd or _default_watchdogs()
    db, timing = can_cfg.db, can_cfg.timing
    period = {n: 1000.0 * t.period_s for n, t in timing.items()}
    fb = [f for f in feedback_frames(db) if timing[f.name].stale_s > 0]
    fb_period = max(period[f.name] for f in fb)
    out: list[Fault] = []
    for f in fb:
        out.append(Fault(
            f"loss_{f.name}", f"{f.name} ({', '.join(f.keys)}) from {f.sender} stops arriving",
            1000.0 * timing[f.name].stale_s + DT_MS + MARGIN_MS, "stop", "bus", _drop(f.name)))
    speed = db.frame(db.signal_frame["omega_p"])
    sp = period[speed.name]
    out += [
        Fault("stuck_omega_p", "omega_p frozen while SHAFT_SPEED frames keep coming with valid "
              "counter and checksum; found by plausibility against the drive encoder omega_d",
              wd.plausibility_ms + DT_MS + MARGIN_MS, "stop", "sim device",
              _freeze("omega_p"),
              condition="after the drive speed has left the frozen value by more than "
                        f"{wd.plausibility_tol_rad_s:g} rad/s + {wd.plausibility_frac:g} |omega| "
                        "(a frozen value equal to the true speed is harmless and undetectable)"),
        Fault("noisy_omega_s", "omega_s with 0.1 rad/s rms extra noise (5x the sensor's): the "
              "slip estimate is noisier, the controllers ride it out", None, "tolerate",
              "sim device", _noise("omega_s", 0.1)),
        Fault("corrupt_single", f"one {speed.name} frame with a corrupted byte: rejected by its "
              "checksum, counted and logged", sp + DT_MS + MARGIN_MS,
              "tolerate", "bus", _corrupt(speed.name, 1)),
        Fault("corrupt_burst", f"{2 * wd.reject_burst} consecutive {speed.name} frames corrupted: "
              f"{wd.reject_burst} rejects within {wd.reject_window_ms:g} ms is a fault",
              wd.reject_burst * sp + DT_MS + MARGIN_MS, "stop", "bus",
              _corrupt(speed.name, 2 * wd.reject_burst)),
    ]
    for node in ("INV_D", "INV_L"):
        fr = next(f for f in fb if f.sender == node)
        out.append(Fault(f"amp_trip_{node}", f"{node} trips (hardware protection): status "
                         "bit 'tripped', torque off", period[fr.name] + DT_MS + MARGIN_MS,
                         "stop", "sim device", _other("device", {"trip": node})))
    hb = db.frame("RIG_HEARTBEAT")
    # the heartbeat may have gone out up to one period before the stall began
    short = max(device_watchdog_ms - period[hb.name] - 2.0, 1.0)
    out += [
        Fault("heartbeat_loss", "the rig's heartbeat stops: the devices switch torque off after "
              f"{device_watchdog_ms:g} ms and report 'watchdog' in their status",
              device_watchdog_ms + period[hb.name] + fb_period + DT_MS + MARGIN_MS, "stop",
              "bus", _drop(hb.name)),
        Fault("estop_button", "the e-stop button is pressed (ESTOP frame, estop = 1)",
              DT_MS + MARGIN_MS, "stop", "sim device", _other("device", {"estop": True})),
        Fault("bus_off", "the rig's CAN interface goes bus-off for 0.2 s (no frame either way)",
              DT_MS + MARGIN_MS, "stop", "bus", _other("bus", {"bus_off": True}, 0.2)),
        Fault("stall_long", f"the rig loop stalls 60 ms once (limit {wd.stall_ms:g} ms)",
              60.0 + DT_MS + MARGIN_MS, "stop", "rig loop", _other("loop", {"stall_s": 0.060})),
        Fault("stall_short", f"the rig loop stalls {short:g} ms once: a stall (counted and "
              f"logged) but under stall_ms and short enough that the heartbeat gap stays under "
              f"the devices' {device_watchdog_ms:g} ms watchdog", short + DT_MS + MARGIN_MS,
              "tolerate", "rig loop", _other("loop", {"stall_s": short / 1000.0})),
        Fault("gross_slip", f"the belt loses traction (the traction coefficient falls to 0.3 of "
              f"its value within {GROSS_SLIP_RAMP_S:g} s: oil on the belt, wear, overheating): the "
              "clamping no longer suffices wherever the variator is loaded",
              max(wd.slip_window_ms, wd.slip_floor_ms) + DT_MS + MARGIN_MS, "stop", "plant",
              _other("plant", {"traction_scale": 0.3, "ramp_s": GROSS_SLIP_RAMP_S}),
              condition=f"from when the true slip exceeds the slip watch's floor "
                        f"({wd.slip_floor:g}); at a light load the clamping may still suffice "
                        "(no slip, nothing to detect)"),
    ]
    return out


def _default_watchdogs() -> WatchdogConfig:
    from plant.config import Section
    from rig.can.config import default_config_path
    return WatchdogConfig.from_section(Section.load(default_config_path()).section("watchdogs"))


def _drop(frame: str):
    return lambda db: [Drop(db.frame(frame).frame_id)]


def _corrupt(frame: str, n: int):
    return lambda db: [Corrupt(db.frame(frame).frame_id, n)]


def _freeze(signal: str):
    return lambda db: [Freeze(db.frame(db.signal_frame[signal]), signal)]


def _noise(signal: str, std: float):
    return lambda db: [Noise(db.frame(db.signal_frame[signal]), signal, std)]


def _other(kind: str, what: dict, duration_s: float = math.inf):
    return lambda db: [Other(kind, what, duration_s)]


# -- --inject NAME@SECONDS ------------------------------------------------------------------
@dataclass(frozen=True)
class Injection:
    name: str
    t: float      # s after the start of the run


def parse_inject(text: str, names: list[str] | None = None) -> Injection:
    """``NAME@SECONDS`` -> Injection; a UserError naming what is wrong otherwise."""
    names = names if names is not None else [f.name for f in catalogue()]
    if not isinstance(text, str) or text.count("@") != 1:
        raise UserError(f"--inject expects NAME@SECONDS (e.g. {names[0]}@2.5), got {text!r}")
    name, when = (p.strip() for p in text.split("@"))
    if name not in names:
        raise UserError(f"--inject {text}: {unknown('fault', name, names)}")
    try:
        t = float(when)
    except ValueError:
        raise UserError(f"--inject {text}: time {when!r} is not a number of seconds") from None
    if not math.isfinite(t) or t < 0:
        raise UserError(f"--inject {text}: time must be a finite number of seconds >= 0")
    return Injection(name, t)


__all__ = ["Fault", "Injection", "catalogue", "rig_catalogue", "parse_inject", "DT_MS", "MARGIN_MS"]
