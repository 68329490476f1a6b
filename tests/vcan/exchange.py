"""Guest scenarios: the rig and its devices as two processes on socketcan:vcan0, through
rig.can.bus and the device layer; whose frame is whose (the echo rule, a second master)."""
from __future__ import annotations

import time

from rig.can.bus import open_bus
from rig.can.config import BusConfig
from rig.can.endpoint import Endpoint
from vcan.common import BARRIER, CFG, EVENT, COMMANDS, MEASURED, Peer, raw, send_as, wait_for

SPEC = "socketcan:vcan0"
CYCLES = 100         # the rig's cycles (a slow loop: TCG runs ~17x slower)
SLEEP_S = 0.005


def _side(role: str, start, done, cycles: int | None) -> dict:
    """One end of the exchange: every cycle, take what came and send this cycle's frames
    (cycle count and loop time k x 1 ms, as the rig's loop keeps them). Starts when every
    process has its bus open (the barrier ``start``); the rig runs ``cycles`` cycles and
    then sets ``done``, the devices run until it is set (and a few cycles more)."""
    ep = Endpoint.rig(CFG) if role == "rig" else Endpoint.devices(CFG)
    values = COMMANDS if role == "rig" else MEASURED
    is_rx = set()
    with open_bus(SPEC, CFG.bus, own_ids=ep.tx_ids) as bus:
        start.wait(300)
        k = extra = 0
        while extra < 5:
            now = k * 1e-3
            frames = bus.recv_all()
            is_rx.update(m.is_rx for m in frames)
            ep.ingest(frames, now)
            bus.send_all(ep.encode(values, k, now))
            k += 1
            time.sleep(SLEEP_S)
            if cycles is not None and k >= cycles:
                done.set()
            if done.is_set():
                extra += 1
        ep.ingest(bus.recv_all(), k * 1e-3)
        counts, events = dict(bus.counts), bus.events()
    return {"values": dict(ep.values), "stats": dict(ep.stats), "counts": counts, "cycles": k,
            "is_rx": sorted(is_rx), "frames": {n: v["accepted"] for n, v in ep.frame_stats().items()},
            "events": events[:10]}


def two_processes() -> dict:
    """Rig (this process) and devices (a second one) exchange the rig's frames over vcan0;
    a third process sends e-stop frames."""
    start, done = BARRIER(3), EVENT()
    devices = Peer(_side, "devices", start, done, None)
    # a third local process presses the e-stop (as a panel or `cansend` would)
    panel = Peer(send_as, ["ESTOP"], {"estop": True}, 10, 0.02, start)
    rig = _side("rig", start, done, CYCLES)
    return {"rig": rig, "devices": devices.result(), "estop_sent": panel.result(),
            "commands": COMMANDS, "measured": MEASURED}


def own_frames_echoed() -> dict:
    """With receive_own_messages the interface hands the node its own frames back: they
    are its echoes (by its own sends), not device frames and not a second master."""
    cfg = BusConfig(options={"socketcan": {"receive_own_messages": True}})
    ep = Endpoint.rig(CFG)
    with open_bus(SPEC, cfg, own_ids=ep.tx_ids) as bus:
        sent = 0
        for k in range(20):
            sent += len(bus.send_all(ep.encode(COMMANDS, k, k * 1e-3)))
        got = []
        wait_for(lambda: got.extend(bus.recv_all()) or bus.counts["echo"] >= sent, 5)
        return {"sent": sent, "got": len(got), "counts": dict(bus.counts),
                "events": bus.events()}


def second_master() -> dict:
    """A frame with one of the rig's own IDs from another sender is flagged, not taken
    for an echo, not handed to the device layer; the device frames still are."""
    ep = Endpoint.rig(CFG)
    dev = Endpoint.devices(CFG)
    with open_bus(SPEC, CFG.bus, own_ids=ep.tx_ids) as bus, raw("vcan0") as devices:
        # another controller on the bus: sends the rig's own frames
        sent_other = Peer(send_as, ["RIG"], COMMANDS, 30, 0.002).result()
        for k in range(5):
            for m in dev.encode(MEASURED, k, k * 1e-3):
                devices.send(m)
        got = []
        wait_for(lambda: got.extend(bus.recv_all()) or
                 bus.counts["second_master"] + len(got) >= sent_other + 5 * 3, 5)
        ep.ingest(got, 0.01)
        return {"sent_other": sent_other, "got_ids": sorted({m.arbitration_id for m in got}),
                "counts": dict(bus.counts), "events": bus.bus_events(),
                "ignored": ep.stats["ignored"], "own_ids": sorted(ep.tx_ids)}
