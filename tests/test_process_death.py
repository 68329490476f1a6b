"""Processes dying (issue 7, item 7): `rig sim` and `rig run` as two processes on
udp_multicast inside a private network namespace (`unshare -rn`), one of them SIGKILLed
mid-run.

(a) rig killed: every simulated device must take its lost-link reaction (rig.yaml
    sim.lost_link) within its watchdog (sim.device_watchdog_ms = 20 ms) of the last rig
    frame, plus one judging cycle and the catalogue's transport margin: the sim's MCAP
    log has a 'watchdog:' event for every device and its feedback frames (/can/tx)
    report status 'watchdog'; a torque_off device (the inverters) reports itself off
    with zero torque, a keep_torque device (the clamping servo) keeps its torque and a
    hold device (the primary servo) its motor angle, both still enabled: the belt stays
    clamped; the delay is measured in the log's own clock (/can/rx of the sim -> /can/tx).
(b) sim killed: the rig faults on stale frames within its staleness limit (counted in
    the rig loop's clock, from the last frame it received to the fault event, allowing
    for loop cycles the machine skipped), runs the safe stop and exits non-zero.

This file is also the driver that runs inside the namespace
(``python3 tests/test_process_death.py driver rig|sim DIR``): it starts both processes,
watches the bus itself (kernel receive timestamps: the wall-clock figures it reports),
kills the victim once the rig has been running for KILL_AFTER_S, and writes DIR/report.json.

While the simulator cannot hold 1 kHz (its plant step is slower than real time), the rig
runs with its feedback staleness limits raised to SLOW_SIM_STALE_MS (otherwise it stops
on its own before anything is killed); the assertions use the logged timestamps, so they
hold at any simulator speed. Set SLOW_SIM_STALE_MS = None once `rig sim` holds 1 kHz.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:   # when run as the driver
    sys.path.insert(0, str(ROOT))

import pytest  # noqa: E402

from rig.can.config import CanConfig  # noqa: E402
from rig.can.dbc import STATUS_ENABLED, STATUS_WATCHDOG  # noqa: E402
from rig.faults.catalogue import DT_MS, MARGIN_MS  # noqa: E402
from rig import netns  # noqa: E402
from support.netns import netns_missing  # noqa: E402  (the same namespace as test_can_bus)

GROUP = "udp_multicast:239.74.163.2"
SEQUENCE = ROOT / "configs" / "sequences" / "faults.yaml"
RIG_YAML = ROOT / "configs" / "rig.yaml"
SLOW_SIM_STALE_MS = 50      # rig-side feedback staleness while the sim lags; None: as shipped
KILL_AFTER_S = 0.6          # s of wall time after the rig is RUNNING (clamped, spinning up)
DEVICES = {"AMP_P": ("AMP_P_FB", "mp_status", "T_mp_act"),
           "AMP_S": ("AMP_S_FB", "ms_status", "T_ms_act"),
           "INV_D": ("INV_D_FB", "d_status", "T_d_act"),
           "INV_L": ("INV_L_FB", "l_status", "T_l_act")}
ANGLE = {"AMP_P": "theta_mp", "AMP_S": "theta_ms", "INV_D": "theta_d", "INV_L": "theta_l"}

pytestmark = [pytest.mark.netns, pytest.mark.slow]


# -- the driver (inside the namespace) ---------------------------------------------------
def rig_config(out: Path) -> Path:
    """configs/rig.yaml with the rig's feedback staleness limits raised while the
    simulator lags (rig.netns.vm_rehearsal_config)."""
    from rig.netns import vm_rehearsal_config
    return vm_rehearsal_config(out, SLOW_SIM_STALE_MS)


def _reacted(status) -> bool:
    """The device reports its watchdog fired (its lost-link reaction runs)."""
    return bool(int(status) & STATUS_WATCHDOG)


def _torque_off(dev: str) -> bool:
    """The device's configured lost-link reaction drops its torque."""
    from rig.rigconfig import load_rig_config
    return load_rig_config().sim.lost_link[dev] == "torque_off"


def _wait_for(path: Path, text: str, proc, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def driver(victim: str, out: Path, attempts: int = 5) -> dict:
    """Run the scenario; again (fresh processes and logs) when the machine disturbed the
    rig before the kill (it left RUN or ended on its own, e.g. after a stall of tens of
    ms that let the devices' watchdog fire): such a run cannot show what a kill does."""
    tried = []
    for k in range(1, attempts + 1):
        sub = out / f"try{k}"
        sub.mkdir(parents=True, exist_ok=True)
        rep = _attempt(victim, sub)
        rep["dir"], rep["disturbed_attempts"] = str(sub), tried
        if "disturbed" not in rep:
            return rep
        tried.append(rep["disturbed"])
    return rep


def _attempt(victim: str, out: Path) -> dict:
    from rig.can.bus import open_bus
    from rig.can.endpoint import Endpoint

    cfg = CanConfig.default()
    py = [sys.executable, "-m", "rig.cli"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = {}
    rep = {"victim": victim, "killed": False}
    mon = open_bus(GROUP, cfg.bus)
    feedback, commands = Endpoint.rig(cfg), Endpoint.devices(cfg)
    rig_ids = Endpoint.rig(cfg).tx_ids
    run_state = cfg.db.rig_states["RUN"]
    try:
        with open(out / "sim.err", "w") as err:
            procs["sim"] = subprocess.Popen(
                py + ["sim", "--bus", GROUP, "--log", str(out / "sim.mcap"), "--no-rt",
                      "--duration", "90"], cwd=ROOT, env=env, stdout=err, stderr=err)
        if not _wait_for(out / "sim.err", "rig sim: devices on", procs["sim"], 30):
            rep["error"] = "rig sim did not start: " + (out / "sim.err").read_text()[-500:]
            return rep
        with open(out / "rig.out", "w") as o:
            procs["rig"] = subprocess.Popen(
                py + ["run", str(SEQUENCE), "--bus", GROUP, "--log", str(out / "rig.mcap"),
                      "--quiet", "--config", str(rig_config(out))],
                cwd=ROOT, env=env, stdout=o, stderr=subprocess.STDOUT)
        t_running = t_kill = None
        last_rig = None
        off = {}           # device -> kernel time of its first feedback frame reporting its
                           # lost-link reaction
        zero = {}          # device (torque_off) -> ... reporting zero actual torque as well
        drops = {dev for dev in DEVICES if _torque_off(dev)}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            frames = mon.recv_all()
            now = time.time()
            for m in frames:
                if m.arbitration_id in rig_ids:
                    last_rig = m.timestamp
                    commands.ingest([m], m.timestamp)
                else:
                    feedback.ingest([m], m.timestamp)
                    if t_kill is not None and last_rig is not None:
                        v = feedback.values
                        for dev, (_, st, tq) in DEVICES.items():
                            if dev not in off and _reacted(v[st]):
                                off[dev] = m.timestamp
                            if dev in off and dev in drops and dev not in zero and v[tq] == 0:
                                zero[dev] = m.timestamp
            if t_kill is None:
                v = feedback.values
                live = (commands.values["rig_state"] == run_state and
                        all(int(v[s]) == STATUS_ENABLED for _, s, _ in DEVICES.values()))
                if t_running is None and live:
                    t_running = now
                if t_running is not None and not live:
                    rep["disturbed"] = ("the rig left RUN before the kill: "
                                        + (out / "rig.out").read_text()[-300:])
                    break
                if procs["rig"].poll() is not None:
                    rep["disturbed"] = ("rig run ended before the kill: "
                                        + (out / "rig.out").read_text()[-300:])
                    break
                if t_running is not None and now - t_running >= KILL_AFTER_S:
                    procs[victim].send_signal(signal.SIGKILL)
                    procs[victim].wait(10)
                    t_kill, rep["killed"] = now, True
            elif victim == "rig" and now - t_kill > 1.0:
                break
            elif victim == "sim" and procs["rig"].poll() is not None:
                break
            time.sleep(0.002)      # the kernel stamps each frame: polling slower costs nothing
        rep["monitor"] = {"last_rig_frame": last_rig, "kill": t_kill, "torque_off": off,
                          "torque_zero": zero}
        if "disturbed" in rep:
            return rep
        if victim == "rig":
            procs["sim"].send_signal(signal.SIGTERM)
            rep["sim_rc"] = procs["sim"].wait(30)
        else:
            rep["rig_rc"] = procs["rig"].wait(30)
        rep["rig_out"] = (out / "rig.out").read_text()[-1500:]
        rep["sim_err"] = (out / "sim.err").read_text()[-1500:]
        return rep
    finally:
        mon.close()
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)


# -- the tests (outside) -------------------------------------------------------------------
def _in_netns(victim: str, out: Path) -> dict:
    reason = netns_missing()
    if reason:
        pytest.skip(f"process-death test skipped: {reason}")
    me = Path(__file__).resolve()
    script = f"{netns.SETUP} && exec {sys.executable} {me} driver {victim} {out}"
    from rig.netns import unshare_argv
    proc = subprocess.run(unshare_argv() + ["sh", "-c", script], capture_output=True,
                          text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    assert "error" not in rep, rep["error"]
    assert "disturbed" not in rep, f"every attempt disturbed: {rep['disturbed_attempts']}"
    assert rep["killed"], rep
    if rep["disturbed_attempts"]:
        print(f"\n{len(rep['disturbed_attempts'])} attempt(s) disturbed before the kill: "
              f"{rep['disturbed_attempts']}")
    return rep


def _decoded(log: Path, topic: str):
    """(log time [s], frame name, values, frame stamp) of the CAN rows of ``topic``."""
    from rig.log import read_log
    by_id = CanConfig.default().db.by_id
    for _, t_ns, m in read_log(log, topics=(topic,)):
        codec = by_id.get(m["arbitration_id"])
        if codec is not None:
            yield t_ns * 1e-9, codec.name, codec.decode(bytes.fromhex(m["data"])), m["timestamp"]


def test_rig_killed_devices_react_within_their_watchdog(tmp_path):
    from rig.log import read_log
    from rig.rigconfig import load_rig_config

    rep = _in_netns("rig", tmp_path)
    assert rep["sim_rc"] == 0, rep["sim_err"]
    log = Path(rep["dir"]) / "sim.mcap"
    wd_ms = load_rig_config().sim.device_watchdog_s * 1e3
    rx = list(_decoded(log, "/can/rx"))                     # rig frames the sim took in
    assert rx, "the sim received no rig frame"
    t_last = rx[-1][0]
    events = [(t_ns * 1e-9, m["text"]) for _, t_ns, m in read_log(log, topics=("/sim/events",))]
    wd = {}                                                 # first watchdog event per device
    for t, text in events:
        for dev in DEVICES:
            if text.startswith(f"watchdog: {dev} ") and t >= t_last:
                wd.setdefault(dev, t)
    assert set(wd) == set(DEVICES), events[-8:]
    drops = {dev for dev in DEVICES if _torque_off(dev)}
    assert drops == {"INV_D", "INV_L"}, drops           # the belt-safe defaults
    off, zero, before = {}, {}, {}      # first frame reporting the reaction / zero torque
    after = {dev: [] for dev in DEVICES}  # (status, torque, angle) of each frame after it
    for t, name, v, _ in _decoded(log, "/can/tx"):
        for dev, (frame, st, tq) in DEVICES.items():
            if name != frame:
                continue
            if t <= t_last:
                before[dev] = (int(v[st]), v[tq], v[ANGLE[dev]])
            elif dev not in off and _reacted(v[st]):
                off[dev] = t
            if dev in off:
                after[dev].append((int(v[st]), v[tq], v[ANGLE[dev]]))
                if dev in drops and dev not in zero and v[tq] == 0:
                    zero[dev] = t
    assert all(st & STATUS_ENABLED for st, _, _ in before.values()), before   # killed mid-run
    assert set(off) == set(DEVICES) and set(zero) == drops, (off, zero)
    for dev in drops:                      # dropped: reported off from the first frame on
        assert all(not st & STATUS_ENABLED for st, _, _ in after[dev]), (dev, after[dev][:3])
    # the servos stay enabled and clamp / hold until the end of the log
    T_last = before["AMP_S"][1]
    assert T_last > 0.1, before["AMP_S"]      # killed while clamping
    assert all(st & STATUS_ENABLED and abs(T - T_last) < 0.02 + 0.05 * T_last
               for st, T, _ in after["AMP_S"]), after["AMP_S"][-3:]
    theta_held = after["AMP_P"][0][2]
    assert all(st & STATUS_ENABLED and abs(th - theta_held) < 1.0
               for st, _, th in after["AMP_P"]), after["AMP_P"][-3:]
    ms = lambda t: round(1000 * (t - t_last), 3)  # noqa: E731
    event_ms = {dev: ms(t) for dev, t in wd.items()}    # torque reference 0 from this step
    frame_ms = {dev: ms(t) for dev, t in off.items()}   # its feedback frame says so
    zero_ms = {dev: ms(t) for dev, t in zero.items()}   # actual torque 0 (drive lag)
    limit = wd_ms + DT_MS + MARGIN_MS
    print(f"\nrig SIGKILLed, after its last frame (sim log clock): devices react {event_ms} ms, "
          f"reported {frame_ms} ms, actual torque 0 {zero_ms} ms; limit {limit:g} ms; monitor "
          f"(wall clock): reported {_wall_delays(rep, 'torque_off')}, torque 0 "
          f"{_wall_delays(rep, 'torque_zero')} ms; sim at {_sim_speed(rx):.2f} x real time")
    assert max(event_ms.values()) <= limit, event_ms
    # not before the device watchdog: the heartbeat (10 ms period) may have come up to one
    # period before the last rig frame
    assert min(event_ms.values()) >= wd_ms - 10.0 - 1e-6, event_ms
    timing = load_rig_config().can.timing
    for dev, (frame, _, _) in DEVICES.items():
        period_ms = 1000 * timing[frame].period_s
        assert event_ms[dev] <= frame_ms[dev] <= event_ms[dev] + period_ms + DT_MS, dev


def _wall_delays(rep: dict, key: str) -> dict:
    mon = rep["monitor"]
    return {dev: round(1000 * (t - mon["last_rig_frame"]), 1)
            for dev, t in sorted(mon[key].items())}


def _sim_speed(rx) -> float:
    """Plant time per wall time of the sim over the run (1.0: it held real time)."""
    (t0, _, _, w0), (t1, _, _, w1) = rx[0], rx[-1]
    return (t1 - t0) / (w1 - w0) if w1 > w0 else float("nan")


def test_sim_killed_rig_stops_on_stale_frames(tmp_path):
    from rig.log import read_log
    from rig.rigconfig import load_rig_config

    rep = _in_netns("sim", tmp_path)
    assert rep["rig_rc"] == 1, rep["rig_out"]
    assert "stale" in rep["rig_out"], rep["rig_out"]
    log = Path(rep["dir"]) / "rig.mcap"
    rc = load_rig_config(Path(rep["dir"]) / "rig.yaml")
    limits = {n: t.stale_s for n, t in rc.can.timing.items() if t.stale_s > 0}
    # times since the rig's start [s]: the cycles log at the loop deadline (first: t = 0),
    # /rig/events carry t
    cycles = [t_ns * 1e-9 for _, t_ns, _ in read_log(log, topics=("/rig/timing",))]
    t0 = cycles[0]
    cycles = [t - t0 for t in cycles]
    last = {}
    for t, name, _, _ in _decoded(log, "/can/rx"):
        if name in limits:
            last[name] = t - t0
    t_last = max(last.values())
    expect = min(last[n] + limits[n] for n in last)          # the first frame to go stale
    ev = [(m["t"], m["level"], m["text"]) for _, _, m in read_log(log, topics=("/rig/events",))]
    faults = [(t, text) for t, lvl, text in ev if lvl == "fault" and t > t_last]
    assert faults and "stale" in faults[0][1], ev[-6:]
    t_fault = faults[0][0]
    assert not [x for x in ev if x[1] == "fault" and x[0] <= t_last], "fault before the kill"
    skipped = max((b - a for a, b in zip(cycles, cycles[1:]) if t_last <= a <= t_fault),
                  default=0.0) - rc.loop.dt                   # cycles the machine skipped
    slack_ms = DT_MS + MARGIN_MS + 1000 * max(skipped, 0.0)
    print(f"\nsim SIGKILLed: rig fault '{faults[0][1]}' {1000 * (t_fault - t_last):.1f} ms after "
          f"its last frame (stale limit {1000 * min(limits[n] for n in last):g} ms, loop skipped "
          f"{1000 * max(skipped, 0):.1f} ms); exit {rep['rig_rc']}")
    assert t_fault <= expect + slack_ms / 1000 + 1e-9
    assert any("safe stop done" in text for _, _, text in ev), ev[-6:]
    states = [m["state"] for _, _, m in read_log(log, topics=("/rig/commands",))]
    assert states[-1] == "FAULT"


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "driver":
    out_dir = Path(sys.argv[3])
    report = driver(sys.argv[2], out_dir)
    (out_dir / "report.json").write_text(json.dumps(report, indent=1))
