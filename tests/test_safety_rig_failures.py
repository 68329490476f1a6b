"""The rig's own code failing mid-run, on the whole simulated rig (lockstep,
configs/sequences/faults.yaml: 150 rad/s under an 80 N m load, T_ms 0.3 N m): a controller
that raises, any other exception in the cycle, a run that outlives its time limit. Each
must end in the safe stop the rig does itself (clamping kept while the pulleys carry
torque, drives disabled at the end), never in the devices' watchdogs dropping everything
at once (which drops the clamping under torque)."""
import pytest

from controllers.rig_controllers import RigControllers
from rig.safety.supervisor import Supervisor
from rig.session import Session
from rig.sim.node import SimNode

SEQ = "configs/sequences/faults.yaml"
THR = 5.0          # safe_stop.shaft_torque_zero_Nm
AFTER = 5000       # calls (1 ms cycles): well into the loaded hold


def _run(monkeypatch, **kw):
    """The run, and per plant step the torques the devices applied and the pulleys'."""
    steps = []
    adv = SimNode.advance

    def advance(self):
        applied = self.devices.torques()                 # (T_mp, T_ms, T_d, T_l) obeyed
        adv(self)
        tr = self.plant.truth
        steps.append((self.t, applied, tr["T_p"], tr["T_s"]))

    monkeypatch.setattr(SimNode, "advance", advance)
    res = Session(SEQ, bus="sim", fast=True, no_log=True, **kw).run()
    return res, steps


def _check_stopped_by_the_rig(res, steps):
    assert res.rig.finished and not res.ok
    t_fail = next(t for t, level, _ in res.rig.events if level == "fault")
    after = [s for s in steps if s[0] >= t_fail]
    # the pulleys carried torque when the failure came (the check below means something)
    assert abs(after[0][3]) > 20.0, after[0]
    prev = None
    for t, (T_mp, T_ms, T_d, T_l), T_p, T_s in after:
        if prev is not None and T_ms < prev[0] - 1e-12:
            # clamping falls only once drive and load are off and the pulleys unloaded
            assert T_d == T_l == 0.0, (t, T_d, T_l)
            assert abs(prev[1]) <= THR and abs(prev[2]) <= THR, (t, prev)
        prev = (T_ms, T_p, T_s)
    events = " ".join(res.sim.events)
    assert "watchdog" not in events, events          # the rig stopped them, not their watchdogs
    devs = res.sim.devices.devices.values()
    assert not any(d.enabled for d in devs) and all(d.torque_ref == 0.0 for d in devs)


def test_a_controller_that_raises_is_a_fault_and_a_safe_stop(monkeypatch):
    step, calls = RigControllers.step, [0]

    def broken(self, meas, sp, estimated=False):
        calls[0] += 1
        if calls[0] > AFTER:
            return {"T_mp": 1.0 / 0.0}
        return step(self, meas, sp, estimated=estimated)

    monkeypatch.setattr(RigControllers, "step", broken)
    res, steps = _run(monkeypatch)
    _check_stopped_by_the_rig(res, steps)
    assert "controllers raised ZeroDivisionError: float division by zero" in res.reason
    assert res.rig.decision.state.name == "FAULT" and res.rig.decision.phase == "done"


def test_any_other_exception_in_the_cycle_hands_over_to_the_emergency_stop(monkeypatch):
    update, calls = Supervisor.update, [0]

    def broken(self, *a, **kw):
        calls[0] += 1
        if calls[0] > AFTER:
            raise KeyError("omega_x")
        return update(self, *a, **kw)

    monkeypatch.setattr(Supervisor, "update", broken)
    res, steps = _run(monkeypatch)
    _check_stopped_by_the_rig(res, steps)
    assert res.reason.startswith("internal error in the rig's cycle: KeyError: 'omega_x' at ")
    texts = [text for _, _, text in res.rig.events]
    assert any("safe stop done" in x for x in texts)


def test_a_run_past_its_time_limit_is_stopped_not_cut_off(monkeypatch):
    res, steps = _run(monkeypatch, max_sim_s=AFTER / 1000.0)
    _check_stopped_by_the_rig(res, steps)
    assert "rig time limit of 5 s reached" in res.reason
    assert res.rig.decision.phase == "done"


def test_a_log_writer_that_dies_stops_the_run(monkeypatch, tmp_path):
    """No evidence, no test: the writer killed mid-run is a fault and a safe stop (the
    run used to go on unrecorded); the summary says the log is incomplete."""
    import os
    import signal

    from rig.log.tap import LogTap
    taps = []
    init = LogTap.__init__

    def capture(self, *a, **kw):
        init(self, *a, **kw)
        taps.append(self)

    adv = SimNode.advance

    def advance(self):
        adv(self)
        if abs(self.t - AFTER / 1000.0) < 1e-9:
            os.kill(taps[0].writer_pid, signal.SIGKILL)

    monkeypatch.setattr(LogTap, "__init__", capture)
    monkeypatch.setattr(SimNode, "advance", advance)
    res = Session(SEQ, bus="sim", fast=True, log=tmp_path / "run.mcap").run()
    assert res.rig.finished and not res.ok
    assert "log lost: log " in res.reason and "the writer process exited" in res.reason
    assert res.rig.decision.state.name == "FAULT" and res.rig.decision.phase == "done"
    assert res.log_problem
    devs = res.sim.devices.devices.values()
    assert not any(d.enabled for d in devs)


def test_replay_of_a_run_whose_controllers_raised_says_so(monkeypatch, tmp_path):
    from rig.replay import replay_controllers
    step, calls = RigControllers.step, [0]

    def broken(self, meas, sp, estimated=False):
        calls[0] += 1
        if calls[0] % 100000 > 2000:
            raise ZeroDivisionError("float division by zero")
        return step(self, meas, sp, estimated=estimated)

    monkeypatch.setattr(RigControllers, "step", broken)
    log = tmp_path / "run.mcap"
    res = Session(SEQ, bus="sim", fast=True, log=log).run()
    assert "controllers raised ZeroDivisionError" in res.reason
    calls[0] = 100000                       # the replay's controllers raise where the rig's did
    rep = replay_controllers(str(log))
    assert rep["identical"] and rep["cycles_compared"] == 2000
    assert any("the controllers raise ZeroDivisionError: float division by zero at "
               in n and "the comparison ends there" in n for n in rep["notes"])
