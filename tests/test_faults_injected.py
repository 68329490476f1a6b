"""Every catalogue fault injected into the simulated rig, one lockstep run each through
configs/sequences/faults.yaml (150 rad/s, 80 N m, T_ms 0.3 N m), judged by this file.

The suite runs once per session as an operator runs it (`rig faults --suite --json --logs
DIR`: the runs are deterministic, two at a time). Each run is then judged from its log
alone (tests/support/runlog.py) against the bounds and limits held here (EXPECTED and the
constants below, each derived from configs/rig.yaml as its comment says), not against
the catalogue's numbers (rig/safety/faults.py) nor the suite's own judgement
(rig/faultsuite.py): a change to either is a visible change of this file. The suite's
measurements (its README table) are checked against this file's from the same logs.

'stop' faults: detected within the bound (the first /rig/events fault after the
injection's own event), FAULT through the safe stop (done; the last command frames the
devices accepted disable everything), plant-truth |nu| < 5 % while clamped, and the
clamping released only with the inverters at zero torque and the pulleys unloaded as the
devices applied the commands (gross slip: nu must exceed 5 % and be stopped). 'tolerate'
faults: the run completes, the fault is noticed (a warning) within its bound.
"""
import json
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from rig.can import load_dbc
from rig.cli import main
from rig.log import read_log
from rig.faults.catalogue import catalogue

from support.runlog import DEVICE_SIGNALS, RunLog, all_disabled, clamping_releases

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
INJECT_AT_S = 4.7          # the suite's injection time: in the sequence's "loaded" hold
NU_MAX = 0.05              # -, the slip a safe stop must keep under (limits.nu.hard)
CLAMPED_N = 1000.0         # N, F_s above this: the belt is clamped (its slip wears it)
OMEGA_P_MIN = 20.0         # rad/s, slip is judged while the primary turns faster
W_SLIP_MAX_J = 5.0         # J of slip work in a stop (a normal safe stop: about 2 J)
SLIP_FLOOR = 0.03          # -, watchdogs.slip_floor: a fast-rising slip above it is gross slip
GROSS_SLIP_MARGIN = 0.01   # -, gross slip arrested within a point of its detection threshold
SHAFT_TORQUE_ZERO = 5.0    # N m, safe_stop.shaft_torque_zero_Nm
# stuck_omega_p's bound runs from when omega_p and the drive encoder omega_d disagree by
# more than watchdogs.plausibility_tol_rad_s + plausibility_frac |omega| (defaults 5, 0.1)
PLAUSIBILITY_TOL, PLAUSIBILITY_FRAC = 5.0, 0.1

# name -> (outcome, bound [ms] or None). A bound is the rule's own time (a frame's
# stale_ms of configs/rig.yaml frames:, a burst of watchdogs.reject_burst = 5 rejects at
# 1 kHz, watchdogs.plausibility_ms = 100, the stall, the devices' 20 ms watchdog plus the
# 10 ms heartbeat and the slowest feedback period, 10 ms) + one 1 ms cycle + 3 ms for
# transport and decoding.
EXPECTED = {
    "loss_AMP_P_FB": ("stop", 5 + 1 + 3),
    "loss_AMP_S_FB": ("stop", 5 + 1 + 3),
    "loss_SHAFT_SPEED": ("stop", 5 + 1 + 3),
    "loss_INV_D_FB": ("stop", 20 + 1 + 3),
    "loss_INV_L_FB": ("stop", 20 + 1 + 3),
    "loss_TORQUE": ("stop", 40 + 1 + 3),
    "stuck_omega_p": ("stop", 100 + 1 + 3),     # from the condition (above)
    "noisy_omega_s": ("tolerate", None),        # nothing has to notice it
    "corrupt_single": ("tolerate", 1 + 1 + 3),  # one SHAFT_SPEED period: a warning
    "corrupt_burst": ("stop", 5 * 1 + 1 + 3),
    "amp_trip_INV_D": ("stop", 5 + 1 + 3),      # its feedback's 5 ms period
    "amp_trip_INV_L": ("stop", 5 + 1 + 3),
    "heartbeat_loss": ("stop", 20 + 10 + 10 + 1 + 3),
    "estop_button": ("stop", 1 + 3),
    "bus_off": ("stop", 1 + 3),
    "stall_long": ("stop", 60 + 1 + 3),
    "stall_short": ("tolerate", 8 + 1 + 3),     # 20 - 10 - 2 ms: under the devices' watchdog
    "gross_slip": ("stop", 20 + 1 + 3),        # watchdogs.slip_floor_ms (the slip watch's
                                                # slower criterion), from the condition
}
STOP = [n for n, (outcome, _) in EXPECTED.items() if outcome == "stop"]
TOLERATE = [n for n, (outcome, _) in EXPECTED.items() if outcome == "tolerate"]
# No heartbeat reaches the devices for longer than their 20 ms watchdog: each takes its
# lost-link reaction (configs/rig.yaml sim.lost_link) before or while the rig stops: the
# inverters drop their torque, the primary servo holds its angle, the secondary servo keeps
# clamping. The driveline's twist then unwinds through a clamped belt: its slip stays
# under 5 % and its work is counted from the injection.
DEVICE_OWNED_STOPS = {"heartbeat_loss", "bus_off", "stall_long"}
LOST_LINK = {"AMP_P": "hold", "AMP_S": "keep_torque", "INV_D": "torque_off",
             "INV_L": "torque_off"}       # configs/rig.yaml sim.lost_link
BUS_OFF_S = 0.2            # bus_off: no frame either way for 0.2 s
DEVICE_WATCHDOG_S = 0.020  # sim.device_watchdog_ms


@pytest.fixture(scope="session")
def suite(tmp_path_factory):
    """({name: the suite's record}, the runs' log dir, the suite's exit status)."""
    logs = tmp_path_factory.mktemp("faults")
    p = subprocess.run([sys.executable, "-m", "rig.cli", "faults", "--suite", "--json",
                        "--jobs", "2", "--logs", str(logs)],
                       cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert p.returncode in (0, 1) and p.stdout.startswith("["), p.stderr[-2000:]
    return {r["name"]: r for r in json.loads(p.stdout)}, logs, p.returncode


@lru_cache(maxsize=None)
def _log(logs: Path, name: str) -> RunLog:
    return RunLog(logs / f"{name}.mcap")


class Judged:
    """One run as this file measures it from the log."""

    def __init__(self, logs: Path, name: str):
        self.name = name
        self.outcome, self.bound_ms = EXPECTED[name]
        self.run = run = _log(logs, name)
        inj = run.first_event("inject", f"inject: {name} at ")
        assert inj is not None, f"{name}: no injection event in the log"
        self.t_inj = inj[0]
        self.early = [ev for ev in run.events if ev[1] == "fault" and ev[0] < self.t_inj - 1e-9]
        fault = run.first_event("fault", after=self.t_inj)
        self.t_det = fault[0] if fault else None
        self.fault = fault[2].split("fault: ", 1)[1] if fault else None
        warning = run.first_event("warning", after=self.t_inj)
        self.t_warn = warning[0] if warning else None
        self.t_ref = self.t_inj
        if name == "stuck_omega_p":
            self.t_cond = _plausibility_onset(run.path, self.t_inj)
            assert self.t_cond is not None, "the frozen omega_p never left the encoder's speed"
            self.t_ref = max(self.t_inj, self.t_cond)
        tr = run.truth
        if name == "gross_slip":   # from when the true slip exceeds the slip watch's floor
            over = ((tr["log_t"] >= self.t_inj - 1e-9) & (np.abs(tr["omega_p"]) > OMEGA_P_MIN)
                    & (np.abs(tr["nu"]) > SLIP_FLOOR))
            assert over.any(), "the traction loss never made the belt slip"
            self.t_ref = float(tr["log_t"][over][0])
        after = tr["log_t"] >= self.t_inj - 1e-9
        turning = after & (np.abs(tr["omega_p"]) > OMEGA_P_MIN)
        self.max_nu = float(np.abs(tr["nu"][turning]).max())
        self.max_nu_clamped = float(np.abs(tr["nu"][turning & (tr["F_s"] > CLAMPED_N)]).max())
        W = tr["W_slip"]
        self.W_slip_fault = float(W[-1] - W[after][0])
        self.W_slip_stop = (float(W[-1] - W[tr["log_t"] >= self.t_det - 1e-9][0])
                            if self.t_det is not None else None)

    @property
    def detection_ms(self):
        return None if self.t_det is None else 1000.0 * (self.t_det - self.t_inj)

    def stop_start(self):
        """(time, reason) of the first safe stop after the injection."""
        ev = self.run.first_event("info", "safe stop (", after=self.t_inj)
        m = re.match(r"safe stop \((.*)\): (?:\w+ profile: )?ramping", ev[2])
        return ev[0], m.group(1)


def _plausibility_onset(path: Path, after: float):
    """When the logged omega_p (frozen) first disagrees with the drive encoder omega_d
    beyond the plausibility tolerance, or None."""
    frozen = None
    for _, t_ns, m in read_log(path, topics=("/rig/sensors",)):
        t = t_ns * 1e-9
        if t < after - 1e-9:
            continue
        frozen = m["omega_p"] if frozen is None else frozen
        tol = PLAUSIBILITY_TOL + PLAUSIBILITY_FRAC * max(abs(frozen), abs(m["omega_d"]))
        if abs(frozen - m["omega_d"]) > tol:
            return t
    return None


@pytest.fixture(scope="session")
def judged(suite):
    _, logs, _ = suite
    return {name: Judged(logs, name) for name in EXPECTED}


def test_the_catalogue_is_the_faults_this_file_judges():
    """Every fault with this file's outcome and bound: loosening a bound in the catalogue
    (or adding a fault) fails here until this file says so too."""
    cat = {f.name: (f.outcome, f.bound_ms) for f in catalogue()}
    assert cat == EXPECTED


def test_suite_covers_the_catalogue(suite, judged):
    recs, _, status = suite
    assert status == 0                      # the suite finds every fault handled too
    assert list(recs) == list(EXPECTED)
    for name, j in judged.items():
        assert j.t_inj == pytest.approx(INJECT_AT_S, abs=1e-9)
        assert not j.early, j.early


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_detected_within_bound(judged, name):
    j = judged[name]
    assert j.t_det is not None, f"{name} not detected"
    # from the injection (a stuck sensor: from its condition's onset, if that is later)
    assert j.t_inj - 1e-9 <= j.t_det <= j.t_ref + j.bound_ms / 1000.0 + 1e-9, (
        j.detection_ms, j.fault)


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_ends_in_fault_through_the_safe_stop(judged, name):
    j = judged[name]
    run = j.run
    assert run.final_state == "FAULT"
    t_stop, reason = j.stop_start()
    assert t_stop == pytest.approx(j.t_det, abs=1e-9) and reason == j.fault   # on this fault
    assert run.first_event("info", "safe stop done", after=t_stop) is not None
    assert all_disabled(run), run.last_frames()       # what the devices last accepted


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_keeps_the_belt_from_slipping(judged, name):
    j = judged[name]
    if name == "gross_slip":        # the slip itself: caught at its onset, then arrested
        assert SLIP_FLOOR < j.max_nu < SLIP_FLOOR + GROSS_SLIP_MARGIN, j.max_nu
        return
    # at any clamping force: the devices' own reactions keep the belt clamped too
    assert j.max_nu < NU_MAX, f"max |nu| {j.max_nu:.4f}"
    W = j.W_slip_fault if name in DEVICE_OWNED_STOPS else j.W_slip_stop
    assert W < W_SLIP_MAX_J, W


@pytest.mark.parametrize("name", STOP)
def test_stop_fault_releases_clamping_last_as_the_devices_saw_it(judged, name):
    """From the detection on, the clamping servo's torque falls only with both inverters
    at zero and the pulleys unloaded; where the devices stopped on their own, their
    watchdog took all four at once (that is what the device-owned rows say)."""
    j = judged[name]
    run = j.run
    lost = ((j.t_inj, j.t_inj + BUS_OFF_S),) if name == "bus_off" else ()
    if name in DEVICE_OWNED_STOPS:
        downs = {text.split()[1] for text in run.device_watchdogs() if "watchdog" in text}
        assert downs == set(DEVICE_SIGNALS), run.device_watchdogs()
        return
    assert not [x for x in run.device_watchdogs() if "watchdog" in x], run.device_watchdogs()
    assert clamping_releases(run, j.t_det, SHAFT_TORQUE_ZERO, lost) > 0   # the rig released


@pytest.mark.parametrize("name", sorted(DEVICE_OWNED_STOPS))
def test_device_watchdogs_take_the_torque_off_at_their_limit(judged, name):
    """The devices' own protection, as the log shows it: 20 ms (sim.device_watchdog_ms)
    after the last heartbeat that reached them, each device takes its lost-link reaction
    (not a cycle earlier while the heartbeat came): the inverters apply no torque from then
    on, the clamping servo keeps its last torque."""
    j = judged[name]
    run = j.run
    lost = ((j.t_inj, j.t_inj + BUS_OFF_S),) if name == "bus_off" else ()
    hb = load_dbc().frame("RIG_HEARTBEAT")
    beats = [t for t, fid, data in run.tx if fid == hb.frame_id and hb.check(data) >= 0
             and not any(a <= t < b for a, b in lost)]
    last = max(t for t in beats if t <= j.t_inj + 1e-9)
    reacted = {text.split()[1]: t for t, text in run.sim_events if text.startswith("watchdog: ")}
    for dev in DEVICE_SIGNALS:
        assert last + DEVICE_WATCHDOG_S - 2 * run.dt - 1e-9 <= reacted[dev] - run.dt \
            <= last + DEVICE_WATCHDOG_S + 1e-9, (dev, last, reacted[dev])
    a = run.applied(lost)
    after = a["t"] > last + DEVICE_WATCHDOG_S + 1e-9
    for dev, reaction in LOST_LINK.items():
        if reaction == "torque_off":        # no torque from the reaction on (until re-armed)
            on = a["t"][(a[dev] != 0.0) & (a["t"] > last)]
            assert len(on) and on.max() < last + DEVICE_WATCHDOG_S + 1e-9, (dev, last, on.max())
        elif reaction == "keep_torque":     # the clamping is not dropped by the reaction
            assert (a[dev][after & (a["t"] < reacted[dev] + 0.01)] > 0.0).all(), dev


@pytest.mark.parametrize("name", TOLERATE)
def test_tolerated_fault_completes_and_is_noticed(judged, name):
    j = judged[name]
    run = j.run
    assert run.final_state == "SAFE" and j.t_det is None, j.fault
    assert j.max_nu < NU_MAX
    if j.bound_ms is not None:      # something has to notice it: a warning
        assert j.t_warn is not None and 1000.0 * (j.t_warn - j.t_inj) <= j.bound_ms + 1e-6
    t_stop, _ = j.stop_start()      # the sequence's end: the normal stop, in its order
    assert clamping_releases(run, t_stop, SHAFT_TORQUE_ZERO) > 0 and all_disabled(run)


def test_what_was_tolerated_is_what_the_bus_and_the_loop_show(suite):
    """corrupt_single: exactly one SHAFT_SPEED frame the rig received fails its checksum;
    stall_short: exactly one cycle of the rig's loop stalled."""
    _, logs, _ = suite
    fc = load_dbc().frame("SHAFT_SPEED")
    bad = [t for _, t, m in read_log(logs / "corrupt_single.mcap", topics=("/can/rx",))
           if m["arbitration_id"] == fc.frame_id and fc.check(bytes.fromhex(m["data"])) < 0]
    assert len(bad) == 1 and bad[0] * 1e-9 >= INJECT_AT_S - 1e-9
    stalls = [m["stall_us"] for _, _, m in read_log(logs / "stall_short.mcap",
                                                    topics=("/rig/timing",)) if m["stall_us"]]
    assert len(stalls) == 1 and 8e3 <= stalls[0] < 12e3, stalls


def test_the_suites_measurements_are_this_files(suite, judged):
    """The suite's records (the README table) agree with what this file measured from the
    same logs: detection and warning times, slip, slip work, the stuck sensor's onset."""
    recs, _, _ = suite
    for name, j in judged.items():
        r = recs[name]
        assert r["outcome"] == j.outcome and r["bound_ms"] == j.bound_ms, name
        for key, mine in (("detection_ms", j.detection_ms), ("max_nu", j.max_nu),
                          ("max_nu_clamped", j.max_nu_clamped), ("W_slip_stop", j.W_slip_stop),
                          ("W_slip_fault", j.W_slip_fault),
                          ("warning_ms", None if j.t_warn is None
                           else 1000.0 * (j.t_warn - j.t_inj))):
            assert (r[key] is None) == (mine is None), (name, key, r[key], mine)
            if mine is not None:
                assert r[key] == pytest.approx(mine, abs=1e-6), (name, key)
        assert r["ok"] == (j.outcome == "tolerate"), (name, r["reason"])
        if name == "stuck_omega_p":
            assert r["condition_s"] == pytest.approx(j.t_cond, abs=1e-9)
        assert r["first_fault"] == j.fault, name


def test_table_has_every_fault_with_bound_and_measurement(suite, judged, tmp_path, capsys):
    recs, _, _ = suite
    path = tmp_path / "suite.json"
    path.write_text(json.dumps(list(recs.values())))
    assert main(["faults", "--table", str(path)]) == 0
    table = capsys.readouterr().out
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == len(EXPECTED)
    for (name, (outcome, bound)), row in zip(EXPECTED.items(), rows):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[0] == f"`{name}`"
        assert cells[3] == ("-" if bound is None else f"{bound:g}")
        j = judged[name]
        if outcome == "stop":
            assert cells[4].split()[0] == f"{j.detection_ms:.0f}"
        assert cells[5].startswith(f"{100 * j.max_nu:.2f} %")


def test_suite_cli_refuses_unknown_names(capsys):
    assert main(["faults", "--suite", "--only", "loss_TORQE"]) == 2
    assert "did you mean 'loss_TORQUE'?" in capsys.readouterr().err
