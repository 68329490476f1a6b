"""`rig bench can-codec`: compiled codec and device layer vs cantools, microseconds per call.

Medians over repeats of timeit runs, for every frame of the default DBC: encode (payload
with counter and checksum), check + decode_into (what Endpoint.ingest does per frame), and
cantools' own encode (strict, as the database reference) and decode on the same frames.
The mean and worst frame are reported, and one whole 1 ms rig cycle of the device layer
(ingest of the device frames due + encode of the commands due, can.Message included;
the bus itself not counted).
"""
from __future__ import annotations

import statistics
import timeit

from rig.can.config import CanConfig

__all__ = ["codec"]


def _median_us(fn, number: int = 2000, repeat: int = 7) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _mid_values(fc) -> dict:
    return {s.name: (True if s.is_bool else
                     (s.raw_max // 2 if s.is_int else s.phys((s.raw_min + s.raw_max) // 3)))
            for s in fc.signals}


def codec() -> dict:
    from rig.can.endpoint import Endpoint

    cfg = CanConfig.default()
    rows = {}
    for name, fc in cfg.db.frames.items():
        values = _mid_values(fc)
        data = fc.encode(values, 3)
        msg = cfg.db.cantools.get_message_by_name(name)
        full = msg.decode(data, decode_choices=False)
        out: dict = {}

        def ingest(fc=fc, data=data, out=out):
            if fc.check(data) >= 0:
                fc.decode_into(data, out)

        rows[name] = (_median_us(lambda: fc.encode(values, 3)), _median_us(ingest),
                      _median_us(lambda: msg.encode(full)), _median_us(lambda: msg.decode(data)))
    enc, dec, ct_enc, ct_dec = (list(col) for col in zip(*rows.values()))

    rig, dev = Endpoint.rig(cfg), Endpoint.devices(cfg)
    meas = {k: 0.5 for k in rig.values}
    meas.update(estop=False, mp_status=1, ms_status=1, d_status=1, l_status=1)
    cmds = {k: 0.25 for k in dev.values}
    cmds.update(en_mp=True, en_ms=True, en_d=True, en_l=True, rig_state=2)
    # 800 cycles of device frames made beforehand (a whole number of alive-counter turns
    # for every rate, so replaying them keeps the counters consecutive)
    premade = [dev.encode(meas, k) for k in range(800)]
    cycle = [0]

    def rig_cycle():
        k = cycle[0]
        cycle[0] = k + 1
        rig.ingest(premade[k % 800], k * 1e-3)
        rig.encode(cmds, k)

    frames_per_cycle = sum(1000 / cfg.timing[n].rate_hz <= 1 for n in cfg.timing)
    return {
        "can_encode_us_mean": round(statistics.mean(enc), 3),
        "can_encode_us_max": round(max(enc), 3),
        "can_decode_us_mean": round(statistics.mean(dec), 3),
        "can_decode_us_max": round(max(dec), 3),
        "cantools_encode_us_mean": round(statistics.mean(ct_enc), 3),
        "cantools_decode_us_mean": round(statistics.mean(ct_dec), 3),
        "can_rig_cycle_us": round(_median_us(rig_cycle, number=800), 3),
        "can_frames_1khz": frames_per_cycle,
    }


def bus_load_figure() -> dict:
    """`rig bench bus-load`: the default configuration's worst-case load."""
    from rig.can.busload import bus_load
    from rig.can.config import CanConfig
    return {"bus_load_pct": round(bus_load(CanConfig.default()).total_pct, 3)}
