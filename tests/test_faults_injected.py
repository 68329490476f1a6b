"""Every catalogue fault injected into the simulated rig (rig/faults/suite.py), one lockstep
run each through configs/sequences/faults.yaml (150 rad/s, 80 N m, T_ms 0.3 N m).

'stop' faults: detected within bound_ms, exit non-zero, FAULT through the safe stop (done,
amplifiers disabled), plant-truth |nu| < 5 % from the injection on (gross slip excepted,
where nu must exceed it). 'tolerate' faults: the run completes, the fault is counted and
logged within its bound. The suite runs once per session (the runs are deterministic),
one run per CPU at a time.
"""
import json

import pytest

from rig.cli import main
from rig.faults.suite import (INJECT_AT_S, NU_MAX, deadline_s, default_jobs, device_problems,
                            judge, markdown_table, run_suite)
from rig.faults.catalogue import catalogue

pytestmark = pytest.mark.slow

FAULTS = catalogue()
STOP = [f.name for f in FAULTS if f.outcome == "stop"]
TOLERATE = [f.name for f in FAULTS if f.outcome == "tolerate"]

# Where the rig's frames stop reaching the devices, their own watchdog (20 ms without
# heartbeat/commands) takes each device's lost-link reaction before the rig can act
# (rig.yaml sim.lost_link): the inverters drop their torque, the primary servo holds the
# ratio and the secondary servo keeps clamping, so the driveline's twist unwinds through a
# clamped belt (|nu| about 0.4 %, slip work about 4 J counted from the injection).
DEVICE_OWNED_STOPS = {"heartbeat_loss", "bus_off", "stall_long"}


@pytest.fixture(scope="session")
def suite(tmp_path_factory):
    recs = run_suite(jobs=min(2, default_jobs()))
    return {r["name"]: r for r in recs}


def test_suite_covers_the_catalogue(suite):
    assert list(suite) == [f.name for f in FAULTS]
    for r in suite.values():
        assert r["inject_s"] == INJECT_AT_S
        assert not r["faults_before_injection"], r["faults_before_injection"]


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_detected_within_bound(suite, name):
    r = suite[name]
    assert r["detected_s"] is not None, f"{name} not detected: {r['reason']}"
    assert r["detection_ms"] >= 0
    # the bound runs from the injection (a stuck sensor: from when the catalogue's
    # condition first held, if that is later)
    assert r["detected_s"] <= deadline_s(r) + 1e-6, (r["detection_ms"], r["first_fault"])
    if not r["stuck_signal"]:
        assert r["detection_ms"] <= r["bound_ms"] + 1e-6


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_ends_nonzero_through_the_safe_stop(suite, name):
    r = suite[name]
    assert not r["ok"] and r["exit"] != 0, r["reason"]
    assert r["final_state"] == "FAULT"
    assert r["stop_reason"] == r["first_fault"]        # the stop began on this fault
    assert r["stop_done"]
    assert r["rig_disabled"]                           # last commands: all amplifiers off


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_keeps_the_belt_from_slipping(suite, name):
    r = suite[name]
    if r["gross_slip"]:             # the fault is the slip: it must show, and be stopped
        assert r["max_nu"] > NU_MAX
        assert r["detection_ms"] <= r["bound_ms"]
        return
    assert r["max_nu_clamped"] < NU_MAX, f"max |nu| while clamped {r['max_nu_clamped']:.4f}"
    # at any clamping force: the devices' own reactions keep the belt clamped too
    assert r["max_nu"] < NU_MAX, f"max |nu| {r['max_nu']:.4f}"
    # slip work of the stop [J]: a normal safe stop costs ~2 J (gross slip ~16 J); where the
    # devices stopped on their own before the rig could notice, count from the injection
    W = r["W_slip_fault"] if name in DEVICE_OWNED_STOPS else r["W_slip_stop"]
    assert W < 5.0, W


def test_can_endpoint_disabled_at_the_end_of_every_stop(suite):
    """The simulated devices themselves, not only the rig's last commands (the 200 Hz
    INV_CMD must get its disabling frame out before the run ends)."""
    left = {n: device_problems(suite[n]) for n in STOP if device_problems(suite[n])}
    assert not left


@pytest.mark.parametrize("name", TOLERATE)
def test_tolerated_fault_completes_and_is_counted(suite, name):
    r = suite[name]
    assert r["ok"] and r["exit"] == 0 and r["final_state"] == "SAFE", r["reason"]
    assert r["detected_s"] is None, r["first_fault"]
    assert r["max_nu"] < NU_MAX
    if r["bound_ms"] is not None:   # something has to notice it: a warning and a counter
        assert r["first_warning"] and r["warning_ms"] <= r["bound_ms"], r["first_warning"]
        assert sum(r["counts"].values()) > 0
    assert judge(r) == []


def test_counts_name_what_was_tolerated(suite):
    assert suite["corrupt_single"]["counts"]["rejected"] == 1
    assert suite["stall_short"]["counts"]["stalls"] == 1


def test_table_has_every_fault_with_bound_and_measurement(suite, tmp_path, capsys):
    path = tmp_path / "suite.json"
    path.write_text(json.dumps(list(suite.values())))
    assert main(["faults", "--table", str(path)]) == 0
    table = capsys.readouterr().out
    assert table == markdown_table(list(suite.values())) + "\n"
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == len(FAULTS)
    for f, row in zip(FAULTS, rows):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[0] == f"`{f.name}`"
        assert cells[3] == ("-" if f.bound_ms is None else f"{f.bound_ms:g}")
        r = suite[f.name]
        if f.outcome == "stop":
            assert cells[4].split()[0] == f"{r['detection_ms']:.0f}"
        assert cells[5].startswith(f"{100 * r['max_nu']:.2f} %")


def test_suite_cli_refuses_unknown_names(capsys):
    assert main(["faults", "--suite", "--only", "loss_TORQE"]) == 2
    assert "did you mean loss_TORQUE" in capsys.readouterr().err
