"""Adversarial review of the safety path, on the whole simulated rig (lockstep, the
runner's cycle, configs/sequences/faults.yaml: 150 rad/s, 80 N m load, T_ms 0.3 N m):
every command the rig sends is within its soft limit, and every stop (the e-stop button,
a lost torque frame, the sequence's end) keeps the clamping until the drive and load
torques are zero and the plant's pulleys carry no torque, ending with every simulated
device disabled and torque-free (the runner's last word)."""
import math

import pytest

from rig.safety.supervisor import Supervisor
from rig.session import Session
from rig.sim.node import SimNode

SEQ = "configs/sequences/faults.yaml"
SOFT = {"T_mp": 3.5, "T_ms": 0.6, "T_d": 250.0, "T_l": 250.0}   # configs/rig.yaml limits
THR = 5.0                                                      # shaft_torque_zero_Nm


def _run(monkeypatch, inject):
    rec, truth = [], {}
    cmds = Supervisor.commands

    def commands(self, d, ctrl=None, meas=None):
        out = cmds(self, d, ctrl, meas)
        rec.append((self._t, d.state.name, d.phase, dict(out), meas["T_in"], meas["T_ds"]))
        return out

    adv = SimNode.advance

    def advance(self):
        adv(self)
        tr = self.plant.truth
        truth[round(self.t, 6)] = (tr["T_p"], tr["T_s"])

    monkeypatch.setattr(Supervisor, "commands", commands)
    monkeypatch.setattr(SimNode, "advance", advance)
    res = Session(SEQ, bus="sim", fast=True, no_log=True, inject=inject).run()
    return res, rec, truth


@pytest.mark.parametrize("inject, final", [
    (["estop_button@4.7"], "FAULT"),
    (["loss_TORQUE@4.7"], "FAULT"),
    ([], "SAFE"),
])
def test_stop_keeps_clamping_under_torque_and_commands_stay_in_limits(monkeypatch, inject,
                                                                      final):
    res, rec, truth = _run(monkeypatch, inject)
    assert res.rig.finished and res.rig.decision.state.name == final, res.reason
    for t, _, _, cmd, _, _ in rec:
        for k, lim in SOFT.items():
            assert math.isfinite(cmd[k]) and abs(cmd[k]) <= lim, (t, k, cmd[k])
    stop = [r for r in rec if r[2]]                 # the cycles of the safe stop
    assert stop and stop[-1][2] == "done"
    prev = stop[0][3]["T_ms"]
    assert prev >= 0.3 - 1e-9                       # held at max(hold_T_ms, last T_ms)
    released = 0
    for t, _, phase, cmd, T_in, T_ds in stop[1:]:
        if cmd["T_ms"] < prev:
            released += 1
            assert phase in ("release", "done") and cmd["T_d"] == cmd["T_l"] == 0.0, t
            T_p, T_s = truth[round(t + 0.001, 6)]   # the plant step this command drove
            assert abs(T_p) <= THR and abs(T_s) <= THR, (t, T_p, T_s)
        prev = cmd["T_ms"]
    assert released
    devs = res.sim.devices.devices.values()
    assert not any(d.enabled for d in devs) and all(d.torque_ref == 0.0 for d in devs)
