"""The fault catalogue of the simulated rig and the injectors that make each fault happen.

Every fault the rig claims to handle is listed in ``catalogue()`` with its detection bound
(``bound_ms``, measured from the injection time unless ``condition`` says otherwise) and
its outcome: "stop" (detected within the bound, the safe stop runs, the run ends
non-zero) or "tolerate" (counted and logged, the run completes). ``bound_ms`` is None for
a tolerated fault nothing has to detect (noise the controllers ride out).

How the integrator injects (``rig run SEQ --inject NAME@SECONDS``)::

    inj = Injector([parse_inject("loss_TORQUE@2.5")], db)   # db: the run's CanConfig.db
    frames = inj.apply_tx(frames, t)    # every batch any node sends (device feedback AND
                                        # rig commands/heartbeat), before it reaches the bus
    acts = inj.device_actions(t)        # {"trip": {"INV_D", ...}, "estop": bool}: the sim
                                        # device sets STATUS_TRIPPED and gives no torque;
                                        # the ESTOP node sends estop = 1
    inj.bus_actions(t)                  # {"bus_off": bool}: while True the rig's interface
                                        # reports bus-off and passes no frame either way
    inj.loop_stall(t)                   # seconds the rig loop must block now (once), else 0
    inj.plant_actions(t)                # {"traction_scale": f}: multiply mu (eq 16) by f
    inj.events(t)                       # one "inject: NAME ..." text when a fault begins

``t`` is the time since the start of the run [s] (sim time in lockstep). Frames are
python-can Messages or (arbitration_id, data) pairs; the same kind comes back. All
injectors are deterministic (noise from a seeded generator).
"""
from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rig.can.config import CanConfig
from rig.can.dbc import Database, load_dbc
from rig.errors import UserError
from rig.safety.settings import WatchdogConfig
from rig.safety.watchdogs import feedback_frames

DT_MS = 1.0        # loop step of the bounds [ms] (loop.dt in configs/rig.yaml)
MARGIN_MS = 3.0    # transport and decode latency allowed on top of a detection rule [ms]


# -- the actions (small and pure) ---------------------------------------------------------
class FrameAction:
    """Changes or drops frames of one ID from time t0 on."""

    def __init__(self, frame_id: int):
        self.frame_id = frame_id

    def __call__(self, data: bytes) -> bytes | None:   # None: drop the frame
        raise NotImplementedError


class Drop(FrameAction):
    """Loss of a frame: nothing of this ID reaches the bus."""

    def __call__(self, data: bytes) -> bytes | None:
        return None


class Corrupt(FrameAction):
    """Flip bits of one payload byte in the next ``count`` frames: the checksum no longer
    matches, the receiver rejects (and counts) each one."""

    def __init__(self, frame_id: int, count: int, byte: int = 0, mask: int = 0x5A):
        super().__init__(frame_id)
        self.left, self.byte, self.mask = count, byte, mask

    def __call__(self, data: bytes) -> bytes | None:
        if self.left <= 0:
            return data
        self.left -= 1
        b = bytearray(data)
        b[self.byte] ^= self.mask
        return bytes(b)


class _Recode(FrameAction):
    """Decode, change one signal, encode again with the frame's own alive counter: the
    frame stays valid (checksum and counter), only the value is wrong."""

    def __init__(self, codec, signal: str):
        super().__init__(codec.frame_id)
        if signal not in codec.keys:
            raise ValueError(f"{codec.label} has no signal {signal}")
        self.codec, self.signal = codec, signal

    def value(self, v: float) -> float:
        raise NotImplementedError

    def __call__(self, data: bytes) -> bytes | None:
        c = self.codec
        if c.check(bytes(data)) < 0:
            return data                       # already broken: leave it for the receiver
        vals = c.decode(data)
        counter = vals[c.alive.name]
        vals = {k: vals[k] for k in c.keys}
        vals[self.signal] = self.value(vals[self.signal])
        return c.encode(vals, counter)


class Freeze(_Recode):
    """Stuck sensor: the value of the first frame after t0, forever."""
    frozen: float | None = None

    def value(self, v: float) -> float:
        if self.frozen is None:
            self.frozen = v
        return self.frozen


class Noise(_Recode):
    """Noisy sensor: adds N(0, std^2) in the signal's unit."""

    def __init__(self, codec, signal: str, std: float, seed: int = 7):
        super().__init__(codec, signal)
        self.std, self.rng = std, np.random.default_rng(seed)

    def value(self, v: float) -> float:
        return float(v) + float(self.rng.normal(0.0, self.std))


@dataclass
class Other:
    """A non-frame action: kind is device | bus | loop | plant; what says what to do."""
    kind: str
    what: dict
    duration_s: float = math.inf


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
        Fault("gross_slip", "clamping no longer suffices (traction coefficient x 0.3): nu rises "
              "past its hard limit", 100.0, "stop", "plant",
              _other("plant", {"traction_scale": 0.3}),
              condition="while the variator transmits more than 0.3 of its torque capacity; "
                        "nu necessarily exceeds its hard limit in this fault"),
    ]
    return out


def _default_watchdogs() -> WatchdogConfig:
    from plant.config import Section
    from rig.can.config import DEFAULT_CONFIG
    return WatchdogConfig.from_section(Section.load(DEFAULT_CONFIG).section("watchdogs"))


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
        near = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean {near[0]}?" if near else f"; known: {', '.join(names)}"
        raise UserError(f"--inject {text}: unknown fault {name!r}{hint} (list: rig faults)")
    try:
        t = float(when)
    except ValueError:
        raise UserError(f"--inject {text}: time {when!r} is not a number of seconds") from None
    if not math.isfinite(t) or t < 0:
        raise UserError(f"--inject {text}: time must be a finite number of seconds >= 0")
    return Injection(name, t)


# -- the injector -------------------------------------------------------------------------
class Injector:
    """Applies injections at their times; see the module docstring for the call order."""

    def __init__(self, injections: list[Injection], db: Database | None = None,
                 faults: list[Fault] | None = None):
        self.db = db or load_dbc()
        by_name = {f.name: f for f in (faults or catalogue())}
        self.items: list[tuple[Injection, list]] = []
        for inj in injections:
            if inj.name not in by_name:
                raise UserError(f"unknown fault {inj.name!r} (list: rig faults)")
            self.items.append((inj, by_name[inj.name].make(self.db)))
        self._announced: set[int] = set()
        self._stalled: set[int] = set()

    def _active(self, t: float):
        for i, (inj, actions) in enumerate(self.items):
            for a in actions:
                if t >= inj.t and (not isinstance(a, Other) or t < inj.t + a.duration_s):
                    yield i, a

    def events(self, t: float) -> list[str]:
        """'inject: NAME at T s' once, in the cycle a fault begins (for /rig/events)."""
        out = []
        for i, (inj, _) in enumerate(self.items):
            if t >= inj.t and i not in self._announced:
                self._announced.add(i)
                out.append(f"inject: {inj.name} at {inj.t:g} s")
        return out

    def apply_tx(self, frames, t: float) -> list:
        """The frames that reach the bus: dropped, corrupted or re-encoded per the faults."""
        acts = [a for _, a in self._active(t) if isinstance(a, FrameAction)]
        if not acts:
            return list(frames)
        out = []
        for fr in frames:
            msg = isinstance(fr, tuple)
            fid, data = (fr[0], bytes(fr[1])) if msg else (fr.arbitration_id, bytes(fr.data))
            for a in acts:
                if a.frame_id == fid and data is not None:
                    data = a(data)
            if data is None:
                continue
            if msg:
                out.append((fid, data))
            else:
                m = copy.copy(fr)
                m.data = bytearray(data)
                out.append(m)
        return out

    def _others(self, t: float, kind: str) -> list[Other]:
        return [a for _, a in self._active(t) if isinstance(a, Other) and a.kind == kind]

    def device_actions(self, t: float) -> dict:
        acts = self._others(t, "device")
        return {"trip": {a.what["trip"] for a in acts if "trip" in a.what},
                "estop": any(a.what.get("estop") for a in acts)}

    def bus_actions(self, t: float) -> dict:
        return {"bus_off": any(a.what.get("bus_off") for a in self._others(t, "bus"))}

    def loop_stall(self, t: float) -> float:
        """Seconds to block the loop now: each stall fault once, at its time."""
        total = 0.0
        for i, a in self._active(t):
            if isinstance(a, Other) and a.kind == "loop" and i not in self._stalled:
                self._stalled.add(i)
                total += a.what["stall_s"]
        return total

    def plant_actions(self, t: float) -> dict:
        scale = 1.0
        for a in self._others(t, "plant"):
            scale *= a.what.get("traction_scale", 1.0)
        return {"traction_scale": scale}


__all__ = ["Fault", "Injection", "Injector", "catalogue", "parse_inject",
           "Drop", "Corrupt", "Freeze", "Noise", "Other"]
