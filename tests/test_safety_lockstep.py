"""The safety path on the whole simulated rig (lockstep, configs/sequences/faults.yaml:
150 rad/s, 80 N m load, T_ms 0.3 N m), judged from the run's log: every command the rig
sends is within its soft limit, and every stop (the e-stop button, a lost torque frame,
the sequence's end) keeps the clamping until the drive and load torques are zero and the
plant's pulleys carry no torque, as the simulated devices applied the commands they
received (tests/support/runlog.py), ending with every device disabled by the rig, not by
its own watchdog."""
import math

import pytest

from rig.session import Session

from support.runlog import RunLog, all_disabled, clamping_releases

SEQ = "configs/sequences/faults.yaml"
SOFT = {"T_mp": 3.5, "T_ms": 0.6, "T_d": 250.0, "T_l": 250.0}   # configs/rig.yaml limits
THR = 5.0                                                      # shaft_torque_zero_Nm
HOLD_T_MS = 0.3                                                # safe_stop.hold_T_ms


@pytest.mark.parametrize("inject, final", [
    (["estop_button@4.7"], "FAULT"),
    (["loss_TORQUE@4.7"], "FAULT"),
    ([], "SAFE"),
])
def test_stop_keeps_clamping_under_torque_and_commands_stay_in_limits(tmp_path, inject,
                                                                      final):
    log = tmp_path / "run.mcap"
    res = Session(SEQ, bus="sim", fast=True, log=log, inject=inject).run()
    run = RunLog(log)
    assert run.final_state == final, res.reason
    for c in run.commands:
        for k, lim in SOFT.items():
            assert math.isfinite(c[k]) and abs(c[k]) <= lim, (c["log_t"], k, c[k])
    stop = next(c for c in run.commands if c["state"] in ("STOPPING", "FAULT"))
    t_stop = stop["log_t"]
    assert stop["T_ms"] >= HOLD_T_MS - 1e-9           # held at max(hold_T_ms, last T_ms)
    if inject:                                        # a fault under load (the sequence's
        tr = run.truth                                # end comes with the load off)
        i = int((tr["log_t"] < t_stop - 1e-9).sum())
        assert abs(tr["T_s"][i]) > 20.0, tr["T_s"][i]  # the pulleys carried torque then
    # the clamping falls only after the stop says the shafts carry no torque, and then
    # only with the inverters at zero and the pulleys unloaded
    released = run.first_event("info", "releasing clamping", after=t_stop)
    assert released is not None
    assert clamping_releases(run, t_stop, THR) > 0
    assert clamping_releases(run, released[0], THR) == clamping_releases(run, t_stop, THR)
    assert run.first_event("info", "safe stop done", after=released[0]) is not None
    assert all_disabled(run), run.last_frames()
    assert run.device_watchdogs() == []
