"""The devices of configs/empact.dbc over one python-can bus: the rig's side of the DBC.

``read`` drains the bus (rig.can.bus.CanBus: own echoes and error frames counted apart),
checks and decodes every frame into the measurements (rig.can.endpoint.Endpoint, node
RIG), and refreshes the ages of the watched frames and the link's health; ``write``
encodes the command frames due on the loop cycle (rates by cycle count, so lockstep runs
are deterministic) and sends them. The same class serves the real rig (socketcan, any
python-can interface) and the simulated rig in lockstep (the simulator's devices on the
lockstep bus of the same process): the rig cannot tell them apart.
"""
from __future__ import annotations

import time

from rig.can.endpoint import Endpoint
from rig.hardware.base import HardwareInterface, Reading

__all__ = ["DbcHardware"]


class DbcHardware(HardwareInterface):
    """``DbcHardware(can_cfg, bus, dt)``: ``bus`` a rig.can.bus.CanBus this object owns
    (closed by ``close``); ``stall`` the loop-blocking call (time.sleep on a real loop)."""

    name = "dbc"

    def __init__(self, can_cfg, bus, dt: float, stall=time.sleep):
        self.bus = bus
        self.ep = ep = Endpoint.rig(can_cfg, dt)
        self.reading = Reading(ep.values)
        self.stall = stall
        # frames whose age the watchdogs judge (an e-stop frame is sent only when pressed)
        self._limits = tuple((n, ep.limit(n)) for n in ep.rx_frames if ep.limit(n) > 0)
        self._signal_frame = can_cfg.db.signal_frame
        self.keys = can_cfg.db.keys       # the signal names of the rig's side (the DBC's)

    @property
    def endpoint(self) -> Endpoint:
        return self.ep

    @property
    def stats(self) -> dict:
        """Frames accepted, rejected by reason, unknown, lost, sent (the run's summary)."""
        return self.ep.stats

    def activate(self) -> None:
        self.bus.discard_pending()      # the start-up backlog: staler than any limit

    def read(self, t: float) -> Reading:
        r, ep, bus = self.reading, self.ep, self.bus
        r.frames = frames = bus.recv_all()
        r.events = ()
        r.bus_events = bus.bus_events()
        ep.ingest(frames, t)
        rx_time = ep.rx_time
        r.ages = {name: (t - rx_time[name], lim) for name, lim in self._limits}
        stats, bc, health = ep.stats, bus.counts, r.health
        rej = health["rejected"]
        rej["length"], rej["checksum"], rej["counter"], rej["decode"] = (
            stats["length"], stats["checksum"], stats["counter"], stats["decode"])
        health["unknown_ids"] = stats["unknown_id"]
        health["bus_errors"] = bc["rx_errors"] + bc["tx_errors"] + bc["error_frames"]
        health["bus_off"] = bc["bus_off"] > 0
        health["second_master"] = bc["second_master"]
        health["kernel_drops"] = bc["kernel_drops"] or 0
        return r

    def write(self, commands: dict, cycle: int, t: float) -> list:
        return self.bus.send_all(self.ep.encode(commands, cycle=cycle, now=t))

    def write_now(self, commands: dict, t: float) -> list:
        return self.bus.send_all(self.ep.encode_now(commands, now=t))

    def fresh(self, signal: str, t: float) -> bool:
        return self._signal_frame[signal] not in self.ep.stale(t)

    def close(self) -> None:
        self.bus.close()
