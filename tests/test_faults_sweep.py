"""The fault envelope (rig faults --suite --sweep): faults injected at points spread over
the paper's validation run, each run judged by the suite and, from its log, by this file
alone (tests/support/runlog.py). A reduced sweep for CI: the gross slip, a lost link and
a lost speed sensor (the three stop profiles) at 3 points; the full sweep's figures are
in docs/faults.md."""
import json

import numpy as np
import pytest

from rig.cli import main
from rig.faults.suite import sweep_points

from support.runlog import RunLog

pytestmark = pytest.mark.slow

SEQ = "configs/sequences/paper_validation.yaml"
FAULTS = ("gross_slip", "heartbeat_loss", "loss_SHAFT_SPEED")
POINTS = 3
NU_MAX = 0.05            # -, limits.nu.hard: no fault may let the belt slip more
OMEGA_P_MIN = 20.0       # rad/s, slip is judged while the primary turns faster
F_S_HARD = 33e3          # N, limits.F_s.hard: the sheaves' protection


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    out = tmp / "sweep.json"
    import contextlib, io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        status = main(["faults", "--suite", "--sweep", SEQ, "--points", str(POINTS),
                       "--jobs", "2", "--logs", str(tmp / "logs"), "--json",
                       *[a for f in FAULTS for a in ("--only", f)]])
    out.write_text(buf.getvalue())
    return status, json.loads(buf.getvalue()), tmp / "logs"


def test_points_are_spread_over_the_run_as_run(sweep):
    _, recs, _ = sweep
    times = sorted({r["inject_s"] for r in recs})
    total = times[0] * 2 * POINTS            # the first point is in the middle of its share
    # (times rounded to 1 ms: total known to 6 ms from the first)
    assert times == pytest.approx([total * (k + 0.5) / POINTS for k in range(POINTS)],
                                  abs=6e-3)
    assert sweep_points(SEQ, points=POINTS, duration=total) == pytest.approx(times, abs=6e-3)
    # every point inside the run as run: injected, and the run goes on after it
    assert all(r["injected"] and r["sim_time_s"] > r["inject_s"] for r in recs)


CAP = "over 4 % (the slip floor"       # the judge's gross-slip cap: floor + 1 point


def test_every_fault_at_every_point_is_handled(sweep):
    """Detected within its bound, FAULT through the safe stop, every amplifier disabled,
    |nu| under 5 % and F_s under its hard limit, at every point (the gross slip's own
    tighter cap is the next test)."""
    status, recs, _ = sweep
    assert [(r["name"]) for r in recs] == [f for f in FAULTS for _ in range(POINTS)]
    assert all(r["injected"] for r in recs)
    assert [[p for p in r["problems"] if CAP not in p] for r in recs] == [[]] * len(recs)
    assert status == (1 if any(r["problems"] for r in recs) else 0)


@pytest.mark.xfail(strict=True, reason="gross slip at 200 N m, r_g 0.5 (the paper run's "
                   "loaded underdrive) peaks at 4.85 %, over the floor + 1 point: "
                   "docs/faults.md, 'The envelope'")
def test_gross_slip_is_arrested_within_a_point_of_its_floor_at_every_point(sweep):
    _, recs, _ = sweep
    assert not [r for r in recs if any(CAP in p for p in r["problems"])]


def test_the_logs_show_the_belt_held_at_every_point(sweep):
    _, recs, logs = sweep
    for r in recs:
        run = RunLog(logs / f"{r['name']}@{r['inject_s']:g}" / f"{r['name']}.mcap")
        inj = run.first_event("inject", f"inject: {r['name']} at ")
        assert inj is not None and inj[0] == pytest.approx(r["inject_s"], abs=1e-9)
        tr = run.truth
        after = tr["log_t"] >= inj[0] - 1e-9
        turning = after & (np.abs(tr["omega_p"]) > OMEGA_P_MIN)
        nu = float(np.abs(tr["nu"][turning]).max()) if turning.any() else 0.0
        assert nu < NU_MAX, (r["name"], r["inject_s"], nu)
        assert nu == pytest.approx(r["max_nu"], abs=1e-9)    # the suite measures the same
        assert float(tr["F_s"][after].max()) < F_S_HARD, (r["name"], r["inject_s"])
        assert run.final_state == "FAULT", (r["name"], r["inject_s"])


def test_a_point_after_the_run_is_reported_not_injected(tmp_path):
    """faults.yaml ends (its nominal 6.67 s and the stop) before 8.5 s, which its worst
    case (9.2 s) still allows: the run is made, the record says nothing was injected."""
    import contextlib, io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        status = main(["faults", "--suite", "--only", "heartbeat_loss", "--at", "8.5",
                       "--json"])
    rec = json.loads(buf.getvalue())[0]
    assert status == 1 and not rec["injected"]
    assert rec["problems"][0].startswith("not injected: the run ended at")
