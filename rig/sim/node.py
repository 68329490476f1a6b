"""The plant simulator as a CAN node: every device of the rig around the plant model.

It speaks the rig's DBC from the device side (``Endpoint.devices``), so the rig cannot
tell it from the hardware except by the bus it was given. One cycle:

    receive   commands and heartbeat in, device watchdogs judged
    advance   the plant one step with the torques the devices give
    publish   the feedback frames due this cycle (noise, status, faults applied)

``rig sim`` runs ``cycle`` on its own real-time loop; ``rig run --bus sim`` interleaves
``publish`` / rig cycle / ``receive`` + ``advance`` in lockstep in one process
(rig/lockstep.py). Injected faults wrap the node (rig.faults.injector.FaultyDevices);
nothing here knows of them.
"""
from __future__ import annotations

import math

from plant.model import Actuation, Plant, PlantError
from rig.can.endpoint import Endpoint
from rig.log.schema import CAN_FIELDS, can_row
from rig.sim.devices import DEVICES, HEARTBEAT, SimDevices

COMMAND_FRAMES = tuple(sorted({frame for frame, _, _ in DEVICES.values()})) + (HEARTBEAT,)


class DeviceCycle:
    """The real-time node's cycle (rig sim) over ``receive``, ``advance``, ``publish``."""

    def cycle(self, info=None) -> bool:
        self.receive(self.t)
        self.advance()
        self.publish()
        if self.tap is not None:
            self.tap.tick()
        return True


class SimNode(DeviceCycle):
    """Devices + plant. ``bus`` is a rig.can.bus.CanBus; ``tap`` an optional LogTap."""

    def __init__(self, can_cfg, sim_cfg, params, bus, dt: float = 1e-3, r_g0: float = 0.5,
                 tap=None, log_truth: bool = True, log_frames: bool = True):
        self.dt = dt
        self.bus = bus
        self.ep = Endpoint.devices(can_cfg, dt)
        self.devices = SimDevices(sim_cfg)
        self.plant = Plant(params, dt=dt, r_g=r_g0)
        self.failed: str | None = None     # why the plant model failed (PlantError), if it did
        self.estop_pressed = False         # the ESTOP node's button
        self.k = 0
        self.t = 0.0
        self._last_rx = dict.fromkeys(COMMAND_FRAMES, -math.inf)
        self.tap = tap
        self.events: list[str] = []
        self._log_frames = tap is not None and log_frames   # in lockstep the rig logs them
        if tap is not None:
            if log_frames:
                self._ch_rx = tap.channel("/can/rx", CAN_FIELDS)
                self._ch_tx = tap.channel("/can/tx", CAN_FIELDS)
            self._ch_ev = tap.channel("/sim/events", ("t", "text:string"))
            # the variator regime (UD, UR, OD, OR) is text; everything else a number
            self._truth_keys = tuple(k + ":string" if k == "regime" else k
                                     for k in self.plant.truth_keys) if log_truth else ()
            self._ch_truth = tap.channel("/plant/truth", self._truth_keys) if log_truth else None

    # -- the three phases ----------------------------------------------------------------
    def receive(self, t: float) -> None:
        """Commands in: a device obeys only frames that passed length, checksum and counter."""
        frames = self.bus.recv_all()
        ep = self.ep
        ep.ingest(frames, t)
        for name in COMMAND_FRAMES:
            stamp = ep.rx_time[name]
            if stamp != self._last_rx[name]:
                self._last_rx[name] = stamp
                self.devices.command(name, ep.values, t)
        self.devices.check_watchdogs(t)
        if self._log_frames and frames:
            put, t_ns = self._ch_rx.put, round(t * 1e9)
            for m in frames:
                put(t_ns, can_row(m))

    def advance(self) -> None:
        """One plant step with the torques the devices give (zero where off)."""
        if self.failed is None:
            try:
                self.plant.step(Actuation(*self.devices.torques()))   # (T_mp, T_ms, T_d, T_l)
            except PlantError as e:
                # a dead model must not take the loop with it: the simulated devices go
                # silent (no feedback: the rig's staleness checks stop it) and say why
                self.failed = str(e)
                self.devices.events.append(f"simulator: {e}; every simulated device stops "
                                           "sending")
        self.k += 1
        self.t = self.k * self.dt

    def publish(self) -> list:
        """Feedback frames due this cycle, stamped with the node's clock."""
        if self.failed is None:
            values = self.devices.feedback(self.plant.sensors)
            values["estop"] = bool(self.estop_pressed)
            out = self.bus.send_all(self.ep.encode(values, cycle=self.k, now=self.t))
        else:
            out = []
        dev_events, ep_events, bus_events = self.devices.events, self.ep.events(), self.bus.events()
        events = (dev_events + ep_events + bus_events) if (
            dev_events or ep_events or bus_events) else ()
        if dev_events:
            self.devices.events = []
        if self.tap is not None:
            t_ns = round(self.t * 1e9)
            if self._log_frames:
                put = self._ch_tx.put
                for m in out:
                    put(t_ns, can_row(m))
            for text in events:
                self._ch_ev.put(t_ns, (self.t, text))
            if self._ch_truth is not None and self.failed is None:
                self._ch_truth.put(t_ns, self.plant.truth_values())
        if events:
            self.events.extend(events)
        return out
