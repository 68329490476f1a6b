"""`rig bench canopen-codec`: the CiA 402 PDO codec (rig/canopen/codec.py) per call."""
from __future__ import annotations


def codec() -> dict:
    """`rig bench canopen-codec`: microseconds of the codec per call (medians), with the
    drives of configs/rig-cia402-draft.yaml: the RPDOs of all four drives encoded (+ the
    two SYNCs and the rig's heartbeat, can.Message included), their eight TPDOs decoded,
    and a mean 1 ms cycle of both buses (the sensors bus's 200 Hz frames every 5th)."""
    import statistics
    import struct
    import timeit

    import can

    from plant.config import Section, config_path
    from rig.can.dbc import load_dbc
    from rig.canopen.codec import BusLink
    from rig.canopen.config import drives_from_section

    path = config_path("rig-cia402-draft.yaml")
    cfg = drives_from_section(Section.load(path), load_dbc())
    links = [BusLink(cfg, bus, 1e-3) for bus in cfg.buses]
    cmds = {"T_mp": 0.4, "en_mp": True, "T_ms": 0.3, "en_ms": True, "T_d": 80.0,
            "en_d": True, "T_l": -60.0, "en_l": True}
    tpdos = {link.bus: [can.Message(arbitration_id=p.cob_id, data=bytes(p.length),
                                    is_extended_id=False)
                        for d in link.drives.values() for p in d.tpdos] for link in links}
    for link, frames in zip(links, tpdos.values()):
        data = frames[1].data                   # a statusword in Operation enabled
        frames[1].data = bytearray(struct.pack("<Hh", 0x1237, 0)) if len(data) == 4 else data

    def median_us(fn, number=2000):
        return statistics.median(timeit.repeat(fn, number=number, repeat=7)) / number * 1e6

    def encode_all():
        for link in links:
            link.encode(cmds, 0, 0.0)

    def decode_all():
        for link in links:
            link.ingest(tpdos[link.bus], 0.0)

    k = [0]

    def cycle():
        c = k[0] = k[0] + 1
        for link in links:
            if c % link.sync_period == 1 % link.sync_period:
                link.ingest(tpdos[link.bus], c * 1e-3)
            link.encode(cmds, c, c * 1e-3)

    n_rpdo = sum(len(d.rpdos) for link in links for d in link.drives.values())
    n_tpdo = sum(len(v) for v in tpdos.values())
    return {"canopen_encode_us": round(median_us(encode_all), 2), "canopen_rpdos": n_rpdo,
            "canopen_decode_us": round(median_us(decode_all), 2), "canopen_tpdos": n_tpdo,
            "canopen_cycle_us": round(median_us(cycle, number=5000), 2)}
