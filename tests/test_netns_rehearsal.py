"""The cross-process rehearsal: frames sent against received, the VM rehearsal config,
and `rig sim` + `rig run` as two processes over udp_multicast in a private namespace.

The two-process test is skipped with the reason where no network namespace can be made;
it asserts completion, no fault and no lost frame (the simulator's record of what it put
on the bus against the rig's log of what it received), never a timing figure.
"""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from rig import netns                              # noqa: E402
from rig.can.config import CanConfig               # noqa: E402
from rig.can.endpoint import Endpoint                   # noqa: E402
from rig.frame_audit import gaps_over, sent_vs_received  # noqa: E402
from support.frames import MEASURED                  # noqa: E402  (the shared values)

CFG = CanConfig.default()


def _traffic(cycles=200):
    """What the simulated devices send over ``cycles`` 1 ms cycles: (ids, stamps, data)
    as `rig sim --report` records them, and the frames themselves in order."""
    ep = Endpoint.devices(CFG)
    frames = []
    for k in range(cycles):
        for j, m in enumerate(ep.encode(MEASURED, k, k * 1e-3)):
            frames.append((m.arbitration_id, k * 1e-3 + j * 1e-5, bytes(m.data), k))
    return frames


def _record(frames):
    return ([f[0] for f in frames], [f[1] for f in frames],
            [f[2].ljust(8, b"\0") for f in frames])


def test_audit_counts_every_lost_frame_even_where_the_alive_counter_cannot():
    frames = _traffic()
    amp_p, shaft = CFG.db.frame("AMP_P_FB").frame_id, CFG.db.frame("SHAFT_SPEED").frame_id
    gone = {(amp_p, k) for k in range(50, 66)}          # 16 in a row: the counter wraps
    gone |= {(shaft, k) for k in (10, 11, 12)}            # before the receiver's loop ran
    gone |= {(shaft, 120)}
    # the receiver's log keeps stamps to 0.1 ms
    received = [(i, round(t, 4), d) for i, t, d, k in frames if (i, k) not in gone]
    audit = sent_vs_received(_record(frames), received, CFG.db, loop_start=0.02)
    assert audit["unmatched"] == 0 and audit["not_sent"] == 0
    assert audit["by_frame"]["AMP_P_FB"]["lost"] == 16
    assert audit["by_frame"]["SHAFT_SPEED"] == {"sent": 200, "received": 196, "lost": 4,
                                                "lost_before_loop": 3, "unmatched": 0,
                                                "not_sent": 0}
    assert audit["lost"] == 20 and audit["lost_before_loop"] == 3
    assert audit["sent"] - audit["received"] == audit["lost"]
    # the device layer's alive counters see the 16 as nothing at all
    rig = Endpoint.rig(CFG)
    for k in range(200):
        rig.ingest([_msg(i, d) for i, t, d, kk in frames
                    if kk == k and (i, kk) not in gone], k * 1e-3)
    assert rig.frame_stats()["AMP_P_FB"]["lost"] == 0
    assert rig.frame_stats()["SHAFT_SPEED"]["lost"] == 4


def test_audit_tells_a_frame_never_sent_from_one_lost():
    frames = _traffic(60)
    amp_s = CFG.db.frame("AMP_S_FB").frame_id
    never = [f for f in frames if not (f[0] == amp_s and f[3] == 30)]  # counter used, not sent
    received = [(i, round(t, 4), d) for i, t, d, k in never]
    audit = sent_vs_received(_record(never), received, CFG.db)
    assert audit["lost"] == 0 and audit["by_frame"]["AMP_S_FB"]["not_sent"] == 1
    # a received frame the sender has no record of voids the comparison: it is counted
    audit = sent_vs_received(_record(never), received + [(amp_s, 9.0, bytes(8))], CFG.db)
    assert audit["unmatched"] == 1


def test_gaps_over_a_limit():
    got = gaps_over({"A": [0.0, 0.001, 0.030, 0.031], "B": [0.0, 1.0]}, {"A": 0.02})
    assert got == {"A": {"over": 1, "limit_ms": 20.0, "max_gap_ms": 29.0}}


def _msg(fid, data):
    import can
    return can.Message(arbitration_id=fid, data=data[:CFG.db.by_id[fid].length],
                       is_extended_id=False)


def test_vm_rehearsal_config_raises_only_the_copy(tmp_path):
    from rig.rigconfig import load_rig_config
    shipped = load_rig_config()
    path = netns.vm_rehearsal_config(tmp_path, 150, device_watchdog_ms=150, stall_ms=150)
    rc = load_rig_config(str(path))
    assert rc.sim.device_watchdog_s == pytest.approx(0.15)
    assert rc.watchdogs.stall_ms == 150
    assert rc.can.timing["AMP_P_FB"].stale_s == pytest.approx(0.15)
    assert rc.can.timing["ESTOP"].stale_s == 0           # not aged stays not aged
    # the shipped limits for real hardware are untouched
    assert load_rig_config().sim.device_watchdog_s == shipped.sim.device_watchdog_s == 0.02
    assert shipped.watchdogs.stall_ms == 50
    assert shipped.can.timing["AMP_P_FB"].stale_s == pytest.approx(0.005)
    # as before: only the feedback staleness raised unless asked
    rc = load_rig_config(str(netns.vm_rehearsal_config(tmp_path, 50)))
    assert rc.sim.device_watchdog_s == 0.02 and rc.watchdogs.stall_ms == 50


def test_cyclictest_summary_parsed():
    from bench.rig import _cyclictest
    text = ("# /dev/cpu_dma_latency set to 0us\n000000 000000\n000010 000060\n"
            "000020 000039\n000500 000001\n# Total: 000000100\n# Min Latencies: 00004\n"
            "# Avg Latencies: 00012\n# Max Latencies: 04821\n# Histogram Overflows: 00000\n")
    got = _cyclictest(text)
    assert got["cyclictest_us_p50"] == 10 and got["cyclictest_us_p99"] == 20
    assert got["cyclictest_us_max"] == 4821 and got["cyclictest_samples"] == 100


@pytest.mark.netns
@pytest.mark.slow
def test_sim_and_rig_as_two_processes_complete_without_fault_or_lost_frame(tmp_path):
    ok, why = netns.available()
    if not ok:
        pytest.skip(f"two-process udp_multicast rehearsal skipped: {why}")
    from bench.rig import run_two_processes
    run = run_two_processes(tmp_path, ROOT / "configs/sequences/smoke.yaml", sim_s=60,
                            timeout=170)
    assert "error" not in run, run.get("error")
    res, audit = run["rig"], run["audit"]
    assert res["ok"], res["reason"]
    assert res["faults"] == [], res["faults"]
    assert run["sim"]["loop"]["cycles"] > 10_000
    assert audit["sent"] > 40_000 and audit["unmatched"] == 0, audit
    assert audit["lost"] == 0, (audit, f"kernel drops {run['rcvbuf_errors']}")
    assert audit["sent"] == audit["received"] == res["frames"]["accepted"]
    assert run["rcvbuf_errors"] == 0
    assert run["sim"]["kernel_drops"] == 0 and run["sim"]["bus"]["tx_errors"] == 0
    assert run["sim"]["device_rx"]["lost"] == 0          # the other way: rig -> devices
