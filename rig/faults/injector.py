"""Fault injection: the faults of a run applied around a hardware interface and around
the simulated devices, never inside the rig's cycle or the simulator node.

Like python-can's ThreadSafeBus, which adds behaviour by wrapping a bus, a fault is
injected by wrapping what it acts on:

    inj = Injector([parse_inject("loss_TORQUE@2.5")], db, faults)   # the run's timeline
    hw = FaultInjection(DbcHardware(...), inj)     # the rig's side: its frames out,
                                                   # bus-off, loop stalls, the events
    devices = FaultyDevices(sim_node, inj)         # the simulator's side: device trips,
                                                   # the e-stop button, feedback frames,
                                                   # the plant's traction

The wrappers ask the timeline at the times the wrapped objects run:

    inj.apply_tx(frames, t)    # every batch any node sends (device feedback AND rig
                               # commands/heartbeat), before it reaches the bus
    inj.device_actions(t)      # {"trip": {"INV_D", ...}, "estop": bool}: the device sets
                               # its status 'tripped' and gives no torque; the ESTOP node
                               # sends estop = 1
    inj.bus_actions(t)         # {"bus_off": bool}: while True the rig's interface reports
                               # bus-off and passes no frame either way
    inj.loop_stall(t)          # seconds the rig loop must block now (once), else 0
    inj.plant_actions(t)       # {"traction_scale": f}: multiply mu (eq 16) by f
    inj.events(t)              # one "inject: NAME ..." text when a fault begins

``t`` is the time since the start of the run [s] (sim time in lockstep). Frames are
python-can Messages or (arbitration_id, data) pairs; the same kind comes back. Every
fault is deterministic (noise from a seeded generator).
"""
from __future__ import annotations

import copy

from plant.config import unknown
from rig.can.dbc import Database, load_dbc
from rig.errors import UserError
from rig.faults.actions import FrameAction, Other
from rig.faults.catalogue import Fault, Injection, catalogue, parse_inject, rig_catalogue
from rig.hardware.base import HardwareInterface, Reading
from rig.sim.node import DeviceCycle

__all__ = ["Injector", "FaultyBus", "FaultInjection", "FaultyDevices", "check_reachable"]


def check_reachable(injections, seq, stop_s: float, option: str = "--inject",
                    label=lambda inj: f"{inj.name}@{inj.t:g}") -> list[str]:
    """An injection the run cannot reach is refused before it starts (UserError, one
    line naming the run's length): later than the sequence's worst case (every wait and
    shift at its timeout, rig.sequence.Sequence.longest) plus the safe stop's time limit
    ``stop_s``. One later than the nominal total gets a warning (returned, one line
    each): it happens only if the run is still going then."""
    warnings = []
    for inj in injections:
        if inj.t > seq.longest + stop_s:
            raise UserError(f"{option} {label(inj)}: the run is over by then: "
                            f"sequence '{seq.name}' takes {seq.total:.2f} s nominal, at "
                            f"most {seq.longest:.2f} s, and its safe stop at most "
                            f"{stop_s:g} s")
        if inj.t > seq.total:
            warnings.append(f"{option} {label(inj)} is after the sequence's nominal "
                            f"total of {seq.total:.2f} s (at most {seq.longest:.2f} s): it "
                            "is injected only if the run is still going then")
    return warnings


def injector_for(rc, inject) -> "Injector | None":
    """The Injector of ``inject`` (NAME@SECONDS texts, --inject) on the rig configured by
    ``rc``; None without any. A bad text is a UserError naming it."""
    faults = rig_catalogue(rc)
    names = [f.name for f in faults]
    injections = [parse_inject(text, names) for text in inject]
    return Injector(injections, rc.can.db, faults) if injections else None


class Injector:
    """The faults of one run on their timeline (see the module docstring)."""

    def __init__(self, injections: list[Injection], db: Database | None = None,
                 faults: list[Fault] | None = None):
        self.db = db or load_dbc()
        by_name = {f.name: f for f in (faults or catalogue())}
        self.items: list[tuple[Injection, list]] = []
        for inj in injections:
            if inj.name not in by_name:
                raise UserError(unknown("fault", inj.name, by_name))
            self.items.append((inj, by_name[inj.name].make(self.db)))
        self._announced: set[int] = set()
        self._stalled: set[int] = set()

    def not_injected(self) -> list[Injection]:
        """The injections whose time the run never reached (nothing of them was done)."""
        return [inj for i, (inj, _) in enumerate(self.items) if i not in self._announced]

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
        """{"traction_scale": f}: the product of the plant faults' scales, each reached
        linearly over its ``ramp_s`` from the injection (at once without one)."""
        scale = 1.0
        for i, a in self._active(t):
            if isinstance(a, Other) and a.kind == "plant":
                f = a.what.get("traction_scale", 1.0)
                ramp = a.what.get("ramp_s", 0.0)
                if ramp > 0:
                    f = 1.0 + (f - 1.0) * min(1.0, (t - self.items[i][0].t) / ramp)
                scale *= f
        return {"traction_scale": scale}


class FaultyBus:
    """A rig.can.bus.CanBus as the faults let it be: frames dropped or changed on their way
    out (``apply_tx`` at time ``t``, set by the wrapper before each phase); while
    ``bus_off`` the interface passes nothing either way, accepts nothing (the log's /can/tx
    stays empty) and says so as the interface would (a bus_off bus event when it begins).
    Everything else is the wrapped bus's."""

    def __init__(self, bus, injector: Injector):
        self.inner, self.injector = bus, injector
        self.t = 0.0
        self._bus_off = False
        self._news: list = []

    @property
    def bus_off(self) -> bool:
        return self._bus_off

    @bus_off.setter
    def bus_off(self, on: bool) -> None:
        if on != self._bus_off:
            self._news.append(("error_frame", "bus_off", "injected: the interface is bus-off")
                              if on else ("error_frame", "restarted",
                                          "injected: the interface is back (error-active)"))
        self._bus_off = on

    def recv_all(self, limit: int | None = None) -> list:
        frames = self.inner.recv_all(limit)
        return [] if self._bus_off else frames

    def send_all(self, msgs) -> list:
        out = self.injector.apply_tx(msgs, self.t)
        if self._bus_off:
            return []
        return self.inner.send_all(out)

    def bus_events(self) -> list:
        news, self._news = self._news, []
        return news + self.inner.bus_events()

    def __getattr__(self, name):
        return getattr(self.inner, name)


class FaultInjection(HardwareInterface):
    """A hardware interface with the rig-side faults of ``injector`` applied: its bus seen
    through FaultyBus, loop stalls through its ``stall``, an "inject" event in the cycle
    a fault begins (reported by ``read`` before anything else of that cycle)."""

    def __init__(self, inner: HardwareInterface, injector: Injector):
        self.inner, self.injector = inner, injector
        self.name = f"{inner.name}+faults"
        self.bus = inner.bus = FaultyBus(inner.bus, injector)

    def activate(self) -> None:
        self.inner.activate()

    def read(self, t: float) -> Reading:
        inj, bus = self.injector, self.bus
        stall = inj.loop_stall(t)
        if stall > 0:
            self.inner.stall(stall)     # the loop driver sees the stall next cycle
        events = inj.events(t)
        bus.t = t
        bus.bus_off = inj.bus_actions(t)["bus_off"]
        r = self.inner.read(t)
        if bus.bus_off:
            r.health["bus_off"] = True
        if events:
            r.events = [("inject", text) for text in events] + list(r.events)
        return r

    def write(self, commands: dict, cycle: int, t: float) -> list:
        return self.inner.write(commands, cycle, t)

    def write_now(self, commands: dict, t: float) -> list:
        return self.inner.write_now(commands, t)

    def fresh(self, signal: str, t: float) -> bool:
        return self.inner.fresh(signal, t)

    def stall(self, seconds: float) -> None:
        self.inner.stall(seconds)

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


class FaultyDevices(DeviceCycle):
    """The simulated devices (rig.sim.node.SimNode) with the device-side faults of
    ``injector``: feedback frames through FaultyBus, device trips after the commands of
    a cycle are taken, the e-stop button, and the plant's traction scaled (eq 16)."""

    def __init__(self, node, injector: Injector):
        self.node, self.injector = node, injector
        self.bus = node.bus = FaultyBus(node.bus, injector)
        self._traction_scale = 1.0

    def publish(self) -> list:
        node = self.node
        node.estop_pressed = self.injector.device_actions(node.t)["estop"]
        self.bus.t = node.t
        return node.publish()

    def receive(self, t: float) -> None:
        node = self.node
        node.receive(t)
        for dev in self.injector.device_actions(t)["trip"]:
            node.devices.trip(dev, "injected fault")

    def advance(self) -> None:
        node = self.node
        scale = self.injector.plant_actions(node.t)["traction_scale"]
        if scale != self._traction_scale:
            self._traction_scale = scale
            node.plant.gross_slip(scale)
        node.advance()

    def __getattr__(self, name):
        return getattr(self.node, name)
