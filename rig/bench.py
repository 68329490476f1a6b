"""Whole-rig benchmarks: `rig bench lockstep` and `rig bench loop` (figures, not tests).

lockstep: the smoke sequence on the simulated rig in lockstep, --fast, with logging:
    lockstep_rt_factor = rig seconds per wall second (median of 3 runs).
loop: 60 s at 1 kHz against the simulator as a second process over udp_multicast in a
    private network namespace: the rig loop's lateness p50/p99/max, overruns, CPU per
    cycle, and the simulator's own figures beside them. The rig's feedback staleness
    limits are raised for it (rig.netns.vm_rehearsal_config): a stall of the simulator
    process on these VMs must not end the minute being measured.
"""
from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def lockstep(repeats: int = 3) -> dict:
    from rig.session import Session
    factors, walls = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            s = Session(str(REPO / "configs/sequences/smoke.yaml"), fast=True,
                        log=Path(tmp) / f"b{i}.mcap")
            res = s.run()
            if not res.ok:
                raise RuntimeError(f"lockstep bench run failed: {res.reason}")
            factors.append(res.sim_time / res.wall_time)
            walls.append(res.timing.get("wall_compute_us_mean", 0.0))
    return {"lockstep_rt_factor": round(statistics.median(factors), 2),
            "lockstep_us_per_cycle": round(statistics.median(walls), 1)}


def loop(seconds: float = 60.0) -> dict:
    from rig import netns
    ok, why = netns.available()
    if not ok:
        return {"loop_skipped": why}
    seq = REPO / "configs/sequences/steady_60s.yaml"
    exe = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        cfg = netns.vm_rehearsal_config(Path(tmp), netns.VM_STALE_MS)
        script = (f"{exe} -m rig.cli sim --bus {netns.BUS} --duration {seconds + 30:.0f} "
                  f"--config {cfg} --log {tmp}/sim.mcap > {tmp}/sim.out 2>&1 & SIM=$!; sleep 2; "
                  f"{exe} -m rig.cli run {seq} --bus {netns.BUS} --quiet --json --config {cfg} "
                  f"--log {tmp}/rig.mcap > {tmp}/rig.json 2> {tmp}/rig.err; "
                  f"kill -TERM $SIM; wait $SIM")
        t0 = time.monotonic()
        p = netns.run(script, timeout=seconds + 120, cwd=str(REPO))
        wall = time.monotonic() - t0
        try:
            res = json.loads(Path(tmp, "rig.json").read_text().strip().splitlines()[-1])
        except (OSError, ValueError, IndexError):
            err = Path(tmp, "rig.err").read_text() if Path(tmp, "rig.err").exists() else p.stderr
            return {"loop_error": err.strip()[-300:]}
        sim_out = Path(tmp, "sim.out").read_text()
    t = res["timing"]
    return {"loop_ok": res["ok"], "loop_reason": res["reason"],
            "loop_config": f"rig.yaml with feedback stale_ms {netns.VM_STALE_MS} (VM rehearsal)",
            "loop_cycles": t["cycles"],
            "loop_lateness_us_p50": round(t["lateness_us_p50"], 1),
            "loop_lateness_us_p99": round(t["lateness_us_p99"], 1),
            "loop_lateness_us_max": round(t["lateness_us_max"], 1),
            "overruns": t["overruns"], "missed": t["missed"],
            "cpu_us_per_cycle": round(t["wall_compute_us_mean"], 1),
            "loop_frames_lost": res.get("frames", {}).get("lost"),
            "loop_frames_rejected": sum(res.get("frames", {}).get(k, 0) for k in
                                        ("length", "checksum", "counter", "decode")),
            "loop_sim_summary": sim_out.strip().splitlines()[-1][:200] if sim_out.strip() else "",
            "loop_wall_s": round(wall, 1)}
