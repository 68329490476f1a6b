"""Whole-rig benchmarks: `rig bench lockstep`, `rig bench loop` and `rig bench live`
(figures, not tests).

lockstep: the smoke sequence on the simulated rig in lockstep, --fast, with logging:
    lockstep_rt_factor = rig seconds per wall second (median of 3 runs). The split per
    1 ms cycle [us] (lockstep_split(): ``repeats`` more runs with the methods timed by
    bench.split, medians): ``lockstep_rig_cycle_us`` (RigCycle.cycle: the rig's read,
    update, write and log tap), its parts ``lockstep_rig_read_us`` (DbcHardware.read:
    bus and device layer), ``lockstep_rig_update_us`` (RigUpdate.update: estimates,
    supervisor, sequence, controllers) and ``lockstep_rig_write_us`` (DbcHardware.write:
    encoding and sending), ``lockstep_log_tick_us`` (LogTap.tick: batches handed to the
    writer); ``lockstep_sim_node_us`` (the simulator node's publish, receive and
    advance), its part ``lockstep_plant_step_us`` (the compiled plant step);
    ``lockstep_writer_cpu_us`` (the log writer process's CPU per cycle, on the other
    core when one is free); ``lockstep_rest_us`` (the loop and scheduler: the wall per
    cycle less the rig cycle and the simulator node).
loop: 60 s at 1 kHz against the simulator as a second process over udp_multicast in a
    private network namespace: the rig loop's lateness p50/p99/max, overruns, CPU per
    cycle, the simulator's own figures beside them, frames sent against received (the
    truth of loop_frames_lost, rig.frame_audit; loop_counter_lost is the alive
    counters' view, which hides gaps of 16), and cyclictest run at the same time. The
    timing limits are raised for it (rig.netns.vm_rehearsal_config, VM_NOTE): a stall
    of either process on these VMs must not end the minute being measured;
    loop_shipped_limits_exceeded says how often the shipped limits would have.
live: both of the above with and without the live view (--live and a client subscribed
    to every topic), alternating, medians (live()).
"""
from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIVE_ADDRESS = "127.0.0.1:8765"        # the live view in the bench's namespace (loopback only)
CLIENT_NICE = 10    # the bench's viewer stands for Foxglove, on a rig another machine's work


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
    out = {"lockstep_rt_factor": round(statistics.median(factors), 2),
           "lockstep_us_per_cycle": round(statistics.median(walls), 1)}
    out.update(lockstep_split(repeats))
    print("lockstep split [us/cycle]: " + ", ".join(
        f"{k[9:-3]} {v}" for k, v in out.items() if k.endswith("_us")), file=sys.stderr)
    return out


def lockstep_split(repeats: int = 3) -> dict:
    """Where a lockstep cycle's time goes (see the module docstring), medians [us]."""
    from bench.split import per_cycle_us, timed
    from plant.model import Plant
    from rig.cycle import RigCycle, RigUpdate
    from rig.hardware.dbc import DbcHardware
    from rig.log.tap import LogTap
    from rig.session import Session
    from rig.sim.node import SimNode
    parts = {"rig_cycle": (RigCycle, "cycle"), "rig_read": (DbcHardware, "read"),
             "rig_update": (RigUpdate, "update"), "rig_write": (DbcHardware, "write"),
             "log_tick": (LogTap, "tick"), "sim_publish": (SimNode, "publish"),
             "sim_receive": (SimNode, "receive"), "sim_advance": (SimNode, "advance"),
             "plant_step": (Plant, "step")}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            s = Session(str(REPO / "configs/sequences/smoke.yaml"), fast=True,
                        log=Path(tmp) / f"s{i}.mcap")
            with timed(parts) as (acc, calls):
                res = s.run()
            if not res.ok:
                raise RuntimeError(f"lockstep split run failed: {res.reason}")
            us = per_cycle_us(acc, calls, res.cycles)
            us["sim_node"] = round(us.pop("sim_publish") + us.pop("sim_receive")
                                   + us.pop("sim_advance"), 2)
            summary = res.rig.tap.summary or {}
            us["writer_cpu"] = round(summary.get("writer_cpu_s", 0.0) / res.cycles * 1e6, 2)
            wall = res.timing.get("wall_compute_us_mean", 0.0)
            us["rest"] = round(max(0.0, wall - us["rig_cycle"] - us["sim_node"]), 2)
            rows.append(us)
    return {f"lockstep_{k}_us": statistics.median(r[k] for r in rows) for k in rows[0]}


def loop(seconds: float = 60.0, sequence: str = "configs/sequences/steady_60s.yaml",
         cyclictest: bool = True) -> dict:
    """The cross-process minute (see the module docstring); ``cyclictest``: run it beside
    (when installed) for the machine's own figure at the same time."""
    from rig import netns
    ok, why = netns.available()
    if not ok:
        return {"loop_skipped": why}
    with tempfile.TemporaryDirectory() as tmp:
        run = run_two_processes(Path(tmp), REPO / sequence, sim_s=seconds + 30,
                                cyclictest_loops=int(seconds * 1000) if cyclictest else 0,
                                timeout=seconds + 120)
    if "error" in run:
        return {"loop_error": run["error"]}
    return loop_figures(run)


def loop_figures(run: dict) -> dict:
    """The loop bench's figures of one run_two_processes run."""
    from rig import netns
    res, t, audit = run["rig"], run["rig"]["timing"], run["audit"]
    sim = run["sim"]
    out = {"loop_ok": res["ok"], "loop_reason": res["reason"],
           "loop_config": netns.VM_NOTE.format(ms=netns.VM_STALL_MS),
           "loop_cycles": t["cycles"],
           "loop_lateness_us_p50": round(t["lateness_us_p50"], 1),
           "loop_lateness_us_p99": round(t["lateness_us_p99"], 1),
           "loop_lateness_us_max": round(t["lateness_us_max"], 1),
           "overruns": t["overruns"], "missed": t["missed"], "stalls": t["stalls"],
           "cpu_us_per_cycle": round(t["wall_compute_us_mean"], 1),
           "loop_frames_sent": audit["sent"], "loop_frames_received": audit["received"],
           "loop_frames_lost": audit["lost"] - audit["lost_before_loop"],
           "loop_frames_lost_before_loop": audit["lost_before_loop"],
           "loop_frames_unmatched": audit["unmatched"],
           "loop_frames_not_sent": audit["not_sent"],
           "loop_frames_lost_by_frame": {k: v["lost"] for k, v in audit["by_frame"].items()
                                         if v["lost"]},
           "loop_counter_lost": res.get("frames", {}).get("lost"),
           "loop_counter_skips": res.get("frames", {}).get("counter_skip"),
           "loop_frames_rejected": sum(res.get("frames", {}).get(k, 0) for k in
                                       ("length", "checksum", "counter", "decode")),
           "loop_kernel_rcvbuf_drops": run["rcvbuf_errors"],
           "loop_rcvbuf_bytes": sim.get("rcvbuf"),
           "loop_sim_cycles": sim["loop"]["cycles"], "loop_sim_missed": sim["loop"]["missed"],
           "loop_sim_lateness_us_p99": round(sim["loop"]["lateness_us_p99"], 1),
           "loop_sim_lateness_us_max": round(sim["loop"]["lateness_us_max"], 1),
           "loop_sim_rx_counter_lost": sim["device_rx"]["lost"],
           "loop_sim_tx_errors": sim["bus"]["tx_errors"],
           "loop_shipped_limits_exceeded": run["shipped"],
           "loop_wall_s": run["wall_s"]}
    if "cyclictest" in run:
        out["cyclictest"] = run["cyclictest"]
    return out


def run_two_processes(out: Path, sequence: Path, sim_s: float, cyclictest_loops: int = 0,
                      timeout: float = 180.0, stall_ms: float | None = None,
                      live: bool = False) -> dict:
    """`rig sim` and `rig run SEQUENCE` as two processes over udp_multicast in a private
    network namespace, with the VM rehearsal config (rig.netns); returns the rig's JSON
    result, the simulator's report, the frame audit (rig.frame_audit), the kernel's UDP
    receive-buffer drops in the namespace, the shipped limits' exceedances and
    cyclictest's figures when asked. ``live``: the rig serves its live view (--live
    LIVE_ADDRESS) to a client process subscribed to every topic (rig.log.liveclient;
    its counts in "client"). Refused (UserError) where no namespace can be made."""
    import shutil
    from rig import netns
    from rig.errors import UserError
    ok, why = netns.available()
    if not ok:
        raise UserError(f"no private network namespace: {why}")
    ms = netns.VM_STALL_MS if stall_ms is None else stall_ms
    cfg = netns.vm_rehearsal_config(out, ms, device_watchdog_ms=ms, stall_ms=ms)
    exe = sys.executable
    ct = ""
    if cyclictest_loops and shutil.which("cyclictest"):
        ct = (f"cyclictest -m -p 80 -i 1000 -l {cyclictest_loops} -q -h 2000 "
              f"> {out}/cyclictest.txt 2>&1 & CT=$!; ")
    script = (f"cat /proc/net/snmp > {out}/snmp0; "
              f"{exe} -m rig.cli sim --bus {netns.BUS} --duration {sim_s:.0f} --config {cfg} "
              f"--log {out}/sim.mcap --report {out}/sim.json > {out}/sim.out 2>&1 & SIM=$!; "
              f"sleep 2; {ct}"
              + (f"nice -n {CLIENT_NICE} {exe} -m rig.log.liveclient {LIVE_ADDRESS} --wait 60 "
                 f"--json > {out}/client.json 2> {out}/client.err & CL=$!; " if live else "")
              + f"{exe} -m rig.cli run {sequence} --bus {netns.BUS} --quiet --json --config {cfg} "
              f"--log {out}/rig.mcap "
              + (f"--live={LIVE_ADDRESS} --live-wait 30 " if live else "")
              + f"> {out}/rig.json 2> {out}/rig.err; "
              f"cat /proc/net/snmp > {out}/snmp1; kill -TERM $SIM; wait $SIM; "
              + ("wait $CT; " if ct else "") + ("wait $CL; " if live else "") + "true")
    t0 = time.monotonic()
    p = netns.run(script, timeout=timeout, cwd=str(REPO))
    wall = time.monotonic() - t0
    try:
        res = json.loads((out / "rig.json").read_text().strip().splitlines()[-1])
        sim = json.loads((out / "sim.json").read_text())
    except (OSError, ValueError, IndexError):
        err = next((f.read_text() for f in (out / "rig.err", out / "sim.out") if f.exists()
                    and f.read_text().strip()), p.stderr)
        return {"error": err.strip()[-300:]}
    run = {"rig": res, "sim": sim, "wall_s": round(wall, 1), "dir": str(out),
           "rcvbuf_errors": _udp_rcvbuf_errors(out / "snmp0", out / "snmp1")}
    run["audit"], run["shipped"] = _audit(out, Path(cfg))
    if live:
        try:
            run["client"] = json.loads((out / "client.json").read_text())
        except (OSError, ValueError):
            run["client"] = {"error": (out / "client.err").read_text()[-300:]
                             if (out / "client.err").exists() else "no report"}
    if ct:
        run["cyclictest"] = _cyclictest((out / "cyclictest.txt").read_text())
    return run


def _audit(out: Path, cfg: Path) -> tuple[dict, dict]:
    """Frames sent against received (rig.frame_audit), and how often the shipped
    configs/rig.yaml limits would have been exceeded: the rig's feedback gaps (rig loop
    clock) against each frame's stale_ms, the devices' command/heartbeat gaps (simulator
    clock) against sim.device_watchdog_ms, the rig's stalls against watchdogs.stall_ms."""
    import numpy as np
    from rig.frame_audit import gaps_over, sent_vs_received
    from rig.log.reader import read_log
    from rig.rigconfig import load_rig_config
    rc = load_rig_config(str(cfg))
    shipped = load_rig_config()
    db = rc.can.db
    rec = np.load(out / "sim.json.npz")
    rx, rig_times, sim_times = [], defaultdict(list), defaultdict(list)
    stalls = 0
    first_ns = loop_start = None        # the rig's first cycle: its start-up backlog
    for topic, ns, m in read_log(out / "rig.mcap", ["/can/rx", "/rig/timing"]):
        if topic == "/can/rx":
            fid = m["arbitration_id"]
            rx.append((fid, m["timestamp"], bytes.fromhex(m["data"])))
            if first_ns is None or ns == first_ns:
                first_ns, loop_start = ns, m["timestamp"]
            if fid in db.by_id:
                rig_times[db.by_id[fid].name].append(ns / 1e9)
        elif (m.get("stall_us") or 0) > shipped.watchdogs.stall_ms * 1e3:
            stalls += 1
    for _, ns, m in read_log(out / "sim.mcap", ["/can/rx"]):
        codec = db.by_id.get(m["arbitration_id"])
        if codec is not None:
            sim_times[codec.name].append(ns / 1e9)
    audit = sent_vs_received((rec["ids"], rec["stamps"], rec["data"]), rx, db, loop_start)
    feedback = gaps_over(rig_times, {n: t.stale_s for n, t in shipped.can.timing.items()})
    wd = shipped.sim.device_watchdog_s
    devices = gaps_over(sim_times, dict.fromkeys(sim_times, wd))
    return audit, {"feedback_stale": sum(v["over"] for v in feedback.values()),
                   "feedback_max_gap_ms": max((v["max_gap_ms"] for v in feedback.values()),
                                              default=0.0),
                   "device_watchdog": sum(v["over"] for v in devices.values()),
                   "device_max_gap_ms": max((v["max_gap_ms"] for v in devices.values()),
                                            default=0.0),
                   "stall": stalls}


def _udp_rcvbuf_errors(before: Path, after: Path) -> int | None:
    """UDP datagrams the kernel dropped in the namespace for a full receive buffer
    (/proc/net/snmp Udp: RcvbufErrors; the namespace holds only the two nodes)."""
    def read(path):
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.startswith("Udp:")]
        return int(lines[1][lines[0].index("RcvbufErrors")])
    try:
        return read(after) - read(before)
    except (OSError, ValueError, IndexError):
        return None


def _cyclictest(text: str) -> dict:
    """cyclictest -q -h N output: p50/p99 from the histogram, max from its summary [us]."""
    import re
    hist, over = [], 0
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            hist.append((int(m.group(1)), int(m.group(2))))
        elif line.startswith("# Histogram Overflows"):
            over = int(line.split(":")[1].split()[0])
    mx = re.search(r"# Max Latencies:\s*(\d+)", text) or re.search(r"Max:\s*(\d+)", text)
    total = sum(c for _, c in hist) + over

    def pct(q):
        acc = 0
        for us, c in hist:
            acc += c
            if acc >= q * total:
                return us
        return None
    return {"cyclictest_us_p50": pct(0.5), "cyclictest_us_p99": pct(0.99),
            "cyclictest_us_max": int(mx.group(1)) if mx else None,
            "cyclictest_samples": total, "cyclictest_over_2ms": over}


def live(pairs: int = 3, loop_pairs: int = 2, loop_seconds: float = 20.0) -> dict:
    """`rig bench live`: the rig with and without its live view and a connected client,
    alternating on the same machine, medians. Lockstep: the smoke sequence, --fast, the
    client a process of its own subscribed to every topic. Loop: the cross-process run of
    `rig bench loop` (``loop_seconds`` of steady running), the client in the namespace.
    The client runs at nice CLIENT_NICE. The load average before and after says how
    contended the machine was."""
    import os
    import subprocess
    from rig.log.live import LiveOptions
    from rig.session import Session
    load0 = os.getloadavg()
    on, off, got, dropped, cpu = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2 * pairs):
            with_live = i % 2 == 1
            opts = client = None
            if with_live:
                port = _free_port()
                opts = LiveOptions(port=port, wait_s=20.0)
                client = subprocess.Popen(
                    ["nice", "-n", str(CLIENT_NICE), sys.executable, "-m", "rig.log.liveclient",
                     f"127.0.0.1:{port}", "--wait", "30", "--json"],
                    stdout=subprocess.PIPE, text=True, cwd=REPO)
            res = Session(str(REPO / "configs/sequences/smoke.yaml"), fast=True,
                          log=Path(tmp) / f"l{i}.mcap", live=opts).run()
            if not res.ok:
                raise RuntimeError(f"live bench run failed: {res.reason}")
            (on if with_live else off).append(res.sim_time / res.wall_time)
            if client is not None:
                rep = json.loads(client.communicate(timeout=60)[0])
                got.append(sum(t["messages"] for t in rep["topics"].values()))
                dropped.append(sum(c["dropped"] for c in res.live["clients"]))
                cpu.append(res.live["cpu_s"] / res.wall_time)
    out = {"live_lockstep_rt_factor_off": round(statistics.median(off), 2),
           "live_lockstep_rt_factor_on": round(statistics.median(on), 2),
           "live_lockstep_rt_factors": {"off": [round(x, 2) for x in off],
                                        "on": [round(x, 2) for x in on]},
           "live_lockstep_client_messages": statistics.median(got),
           "live_lockstep_client_dropped": max(dropped),
           # the live process's CPU seconds per wall second of the run (its start included)
           "live_lockstep_server_cpu_share": round(statistics.median(cpu), 3)}
    from rig import netns
    ok, why = netns.available()
    if not ok:
        out["live_loop_skipped"] = why
    else:
        runs: dict = {"off": [], "on": []}
        with tempfile.TemporaryDirectory() as tmp:
            seq = Path(tmp) / "steady.yaml"
            text = (REPO / "configs/sequences/steady_60s.yaml").read_text(encoding="utf-8")
            seq.write_text(text.replace("hold: 60", f"hold: {loop_seconds:g}"), encoding="utf-8")
            for i in range(2 * loop_pairs):
                key = "on" if i % 2 else "off"
                d = Path(tmp) / f"run{i}"
                d.mkdir()
                run = run_two_processes(d, seq, sim_s=loop_seconds + 30, live=key == "on",
                                        timeout=loop_seconds + 150)
                if "error" in run:
                    out["live_loop_error"] = run["error"]
                    break
                fig = loop_figures(run)
                if key == "on":
                    c = run.get("client", {})
                    fig["client_messages"] = sum(t["messages"] for t in c.get("topics", {}).values())
                    fig["client_dropped"] = sum(x["dropped"] for x in
                                                (run["rig"].get("live") or {}).get("clients", []))
                    fig["server_cpu_s"] = (run["rig"].get("live") or {}).get("cpu_s")
                runs[key].append(fig)
        for key, figs in runs.items():
            if not figs:
                continue
            for name in ("loop_lateness_us_p50", "loop_lateness_us_p99", "loop_lateness_us_max",
                         "overruns", "cpu_us_per_cycle", "loop_frames_lost"):
                short = name[5:] if name.startswith("loop_") else name
                out[f"live_loop_{short}_{key}"] = statistics.median(f[name] for f in figs)
            out[f"live_loop_{key}_runs"] = [{k: f[k] for k in ("loop_lateness_us_p99",
                                                               "loop_lateness_us_max", "overruns",
                                                               "loop_ok")} for f in figs]
        if runs["on"]:
            out["live_loop_client_messages"] = statistics.median(
                f["client_messages"] for f in runs["on"])
            out["live_loop_client_dropped"] = max(f["client_dropped"] for f in runs["on"])
            out["live_loop_server_cpu_s"] = statistics.median(f["server_cpu_s"] or 0.0
                                                              for f in runs["on"])
    out["live_load_average"] = [round(x, 2) for x in (load0[0], os.getloadavg()[0])]
    return out


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
