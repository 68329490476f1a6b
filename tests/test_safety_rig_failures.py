"""The rig's own code failing mid-run, on the whole simulated rig (lockstep,
configs/sequences/faults.yaml: 150 rad/s under an 80 N m load, T_ms 0.3 N m): a controller
that raises, any other exception in the cycle, a run that outlives its time limit, a log
writer that dies. Each must end in the safe stop the rig does itself (clamping kept while
the pulleys carry torque, drives disabled at the end), never in the devices' watchdogs
dropping everything at once (which drops the clamping under torque). Judged from the
run's log: what the simulated devices were sent and applied, what the plant did
(tests/support/runlog.py).

The failures are provoked through the code a user edits and the rig loads, the
controllers package (controllers/): a controller that raises is what an edit there can
do, and everything the rig's cycle does calls into it, whatever the cycle looks like.
"""
import json
import os
import signal
from pathlib import Path

from controllers.estimate import Estimator
from controllers.speed import SpeedController
from rig.cli import main
from rig.log import read_log
from rig.session import Session

from support.cli import run_and_act
from support.runlog import RunLog, all_disabled, clamping_releases

SEQ = "configs/sequences/faults.yaml"
THR = 5.0          # safe_stop.shaft_torque_zero_Nm
AFTER = 5000       # calls (one a 1 ms cycle): well into the loaded hold


def _raising_after(monkeypatch, cls, name, n, exc):
    """``cls.name`` raises ``exc`` from its (n+1)-th call on; the calls so far in a list."""
    real, calls = getattr(cls, name), [0]

    def method(self, *a, **kw):
        calls[0] += 1
        if calls[0] > n:
            raise exc
        return real(self, *a, **kw)

    monkeypatch.setattr(cls, name, method)
    return calls


def _run(tmp_path, **kw):
    log = tmp_path / "run.mcap"
    res = Session(SEQ, bus="sim", fast=True, log=log, **kw).run()
    return res, RunLog(log)


def _check_stopped_by_the_rig(res, run):
    assert not res.ok and run.final_state == "FAULT", res.reason
    t_fail = run.first_event("fault")[0]
    tr = run.truth
    i = int((tr["log_t"] < t_fail - 1e-9).sum())
    # the pulleys carried torque when the failure came (the check below means something)
    assert abs(tr["T_s"][i]) > 20.0, tr["T_s"][i]
    assert clamping_releases(run, t_fail, THR) > 0       # released by the rig, in order
    assert run.device_watchdogs() == []                  # not by the devices' watchdogs
    assert all_disabled(run), run.last_frames()
    assert any("safe stop done" in x for x in run.texts())


def test_a_controller_that_raises_is_a_fault_and_a_safe_stop(monkeypatch, tmp_path):
    # the speed loop is part of every controller step (controllers/rig_controllers.py)
    _raising_after(monkeypatch, SpeedController, "update", AFTER,
                   ZeroDivisionError("float division by zero"))
    res, run = _run(tmp_path)
    _check_stopped_by_the_rig(res, run)
    assert "controllers raised ZeroDivisionError: float division by zero" in res.reason


def test_any_other_exception_in_the_cycle_hands_over_to_the_emergency_stop(monkeypatch,
                                                                           tmp_path):
    # the rig's cycle updates the shared estimates itself, outside the controllers' step
    # (the supervisor reads them): an exception there is one in the cycle
    _raising_after(monkeypatch, Estimator, "update", AFTER, KeyError("omega_x"))
    res, run = _run(tmp_path)
    _check_stopped_by_the_rig(res, run)
    assert res.reason.startswith("internal error in the rig's cycle: KeyError: 'omega_x' at ")


def test_a_run_past_its_time_limit_is_stopped_not_cut_off(tmp_path):
    res, run = _run(tmp_path, max_sim_s=AFTER / 1000.0)
    _check_stopped_by_the_rig(res, run)
    assert "rig time limit of 5 s reached" in res.reason


def _writer_pid(log: Path) -> int | None:
    """The log writer of ``log`` (``python -m rig.log.writer ... PATH ...``)."""
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"rig.log.writer" in argv and any(str(log).encode() in a for a in argv):
            return int(d.name)
    return None


def test_a_log_writer_that_dies_stops_the_run(tmp_path):
    """No evidence, no test: the writer killed mid-run is a fault and a safe stop; the
    summary says the log is incomplete; what was written before is still readable.
    (`rig run` as an operator starts it, paced to the wall clock; the writer is killed
    from outside once the rig runs. What the devices did after that is in no log.)"""
    log = tmp_path / "run.mcap"

    def kill_the_writer(_):
        pid = _writer_pid(log)
        assert pid is not None, "no writer process for the log"
        os.kill(pid, signal.SIGKILL)

    status, out, err = run_and_act([SEQ, "--log", log, "--json"], kill_the_writer)
    assert status == 1, out + err
    summary = json.loads(out)
    assert not summary["ok"] and summary["log_problem"]
    assert "log lost: log " in summary["reason"] and "the writer process exited" in summary["reason"]
    assert "Traceback" not in err
    problems: list = []
    assert sum(1 for _ in read_log(log, topics=("/rig/commands",), problems=problems)) > 0


def test_replay_of_a_run_whose_controllers_raised_says_so(monkeypatch, tmp_path, capsys):
    calls = _raising_after(monkeypatch, SpeedController, "update", AFTER,
                           ZeroDivisionError("float division by zero"))
    res, _ = _run(tmp_path)
    assert "controllers raised ZeroDivisionError" in res.reason
    calls[0] = 0                           # the replay's controllers raise where the rig's did
    assert main(["replay", str(tmp_path / "run.mcap"), "--controllers", "--json",
                 "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    # the replayed rig faults where the run did and follows its stop to the end
    assert rep["identical"] and rep["cycles_compared"] == rep["cycles"] > AFTER
    assert any(n.startswith("the controllers raise ZeroDivisionError: float division by "
                            "zero at ") for n in rep["notes"]), rep["notes"]
