"""Guest scenario: CAN FD on vcan1 (MTU 72) with rig.yaml bus.fd on."""
from __future__ import annotations

from dataclasses import replace

import can

from rig.can.bus import open_bus
from rig.can.endpoint import Endpoint
from vcan.common import CFG, MEASURED, wait_for

SPEC = "socketcan:vcan1"


def fd_frames() -> dict:
    """64-byte FD frames with bit-rate switch go both ways between two sockets; the rig's
    classic frames still pass on the FD bus."""
    cfg = replace(CFG.bus, fd=True)
    dev = Endpoint.devices(CFG)
    rig = Endpoint.rig(CFG)
    with open_bus(SPEC, cfg, own_ids=rig.tx_ids) as a, open_bus(SPEC, cfg, own_ids=dev.tx_ids) as b:
        fd = can.Message(arbitration_id=0x3F0, data=bytes(range(64)), is_fd=True,
                         bitrate_switch=True, is_extended_id=False)
        sent = a.send_all([fd]) + b.send_all(dev.encode(MEASURED, 0, 0.0))
        got_b, got_a = [], []
        wait_for(lambda: got_b.extend(b.recv_all()) or got_a.extend(a.recv_all()) or
                 (got_b and len(got_a) >= len(sent) - 1), 5)
        rig.ingest(got_a, 0.0)
        m = got_b[0] if got_b else None
        return {"sent": len(sent), "fd_received": m is not None and {
                    "is_fd": m.is_fd, "brs": m.bitrate_switch, "dlc": m.dlc,
                    "data_ok": bytes(m.data) == bytes(range(64))},
                "classic_received": len(got_a), "rig_accepted": rig.stats["accepted"],
                "omega_p": rig.values["omega_p"], "preflight": a.preflight.text()}
