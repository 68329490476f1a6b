"""The safe stop's profile by its cause (rig/safety/safestop.py, the table
rig.safety.supervisor.profile_for), checked from the simulated devices' side: in each
stop the clamping servo's torque rises (a slip fault: to safe_stop.slip_T_ms) or is held
high (the slip estimate lost: safe_stop.sensor_T_ms) before the inverters' torques are
off, and never falls while a shaft carries torque. One lockstep run per profile through
configs/sequences/faults.yaml (150 rad/s, 80 N m, r_g 0.6, T_ms 0.3 N m) with the fault
injected in its loaded hold."""
import numpy as np
import pytest

from rig.cli import main
from rig.rigconfig import load_rig_config
from rig.safety.safestop import SafeStop
from rig.safety.supervisor import profile_for
from rig.safety.watchdogs import frame_signals

from support.runlog import RunLog, clamping_releases

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SEQ = str(ROOT / "configs" / "sequences" / "faults.yaml")
AT = 4.7
RC = load_rig_config()
SS = RC.safe_stop
SHAFT_ZERO = SS.shaft_torque_zero_Nm
HOLD = SS.hold_T_ms        # 0.3 N m: the sequence's own T_ms too


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    tmp = tmp_path_factory.mktemp("profiles")
    for fault in ("gross_slip", "loss_SHAFT_SPEED", "loss_TORQUE"):
        log = tmp / f"{fault}.mcap"
        assert main(["run", SEQ, "--fast", "--quiet", "--log", str(log),
                     "--inject", f"{fault}@{AT}"]) == 1
        out[fault] = RunLog(log)
    return out


def _stop(run: RunLog):
    """(t of the stop's start, its event text) from /rig/events."""
    t, _, text = run.first_event("info", "safe stop (", after=AT)
    return t, text


def _clamp_before_unloaded(run: RunLog, t0: float) -> tuple[float, float]:
    """(the clamping servo's highest applied torque from t0 until both inverters apply
    no torque, the time they first both do)."""
    a = run.applied()
    t = a["t"]
    k0 = int(np.searchsorted(t, t0 - 1e-9))
    off = np.nonzero((a["INV_D"][k0:] == 0.0) & (a["INV_L"][k0:] == 0.0))[0]
    k1 = k0 + int(off[0])
    return float(a["AMP_S"][k0:k1 + 1].max()), float(t[k1])


@pytest.mark.slow
def test_a_slip_fault_raises_the_clamping_before_the_torques_are_off(runs):
    run = runs["gross_slip"]
    t0, text = _stop(run)
    assert "slip profile" in text and "gross slip" in run.first_event("fault", after=AT)[2]
    peak, t_off = _clamp_before_unloaded(run, t0)
    # T_ms rises from the held 0.3 N m toward 0.55 at safe_stop.clamp_rise_Nm_per_s
    # (a step would overshoot F_s) for as long as the driveline is loaded
    rise = min(SS.slip_T_ms, HOLD + SS.clamp_rise_Nm_per_s * (t_off - t0))
    assert rise - 2e-3 <= peak <= SS.slip_T_ms + 1e-9, (peak, rise, t_off - t0)
    a = run.applied()
    k = (a["t"] >= t0 - 1e-9) & (a["t"] <= t_off + 1e-9)
    assert (np.diff(a["AMP_S"][k]) >= -1e-9).all()          # never falling while loaded
    # the slip profile unloads the driveline at its fast ramp: 80 N m in 20 ms + transport
    assert t_off - t0 < 80.0 / SS.slip_ramp_Nm_per_s + 0.02, t_off - t0
    assert clamping_releases(run, t0, SHAFT_ZERO) > 0


@pytest.mark.slow
def test_a_lost_speed_sensor_holds_the_clamping_high(runs):
    run = runs["loss_SHAFT_SPEED"]
    t0, text = _stop(run)
    assert "sensor profile" in text
    peak, t_off = _clamp_before_unloaded(run, t0)
    rise = min(SS.sensor_T_ms, HOLD + SS.clamp_rise_Nm_per_s * (t_off - t0))
    assert rise - 2e-3 <= peak <= SS.sensor_T_ms + 1e-9, (peak, rise)   # toward 0.45
    assert clamping_releases(run, t0, SHAFT_ZERO) > 0


@pytest.mark.slow
def test_other_faults_hold_the_clamping_where_it_was(runs):
    run = runs["loss_TORQUE"]
    t0, text = _stop(run)
    assert "profile" not in text
    peak, _ = _clamp_before_unloaded(run, t0)
    assert peak == pytest.approx(HOLD, abs=1e-3)
    assert clamping_releases(run, t0, SHAFT_ZERO) > 0


def test_the_table_from_fault_to_profile():
    fs = frame_signals(RC.can.db)
    assert profile_for("limit:nu", fs) == profile_for("slip_rate", fs) == "slip"
    assert profile_for("stale:SHAFT_SPEED", fs) == profile_for("plaus:omega_p", fs) == "sensor"
    for key in ("stale:TORQUE", "stale:AMP_S_FB", "bus_off", "estop", "amp:d", "stall"):
        assert profile_for(key, fs) == "normal", key


def test_a_stop_is_raised_by_a_later_slip_fault_and_never_weakened():
    s = SafeStop.start(SS, 0.0, "frame TORQUE stale", {"T_d": 50.0, "T_l": -80.0,
                                                       "T_ms": 0.3}, True, 0.6, True)
    for k in range(1, 11):
        s.step(k * 1e-3, 1e-3, None, None)
    assert s.profile == "normal" and s.T_ms == pytest.approx(0.3)
    T_d = s.T_d
    s.escalate("slip", "slip |nu| rising")
    s.escalate("sensor", "a speed lost")                       # weaker: no effect
    assert s.profile == "slip" and s.T_ms_hold == pytest.approx(SS.slip_T_ms)
    prev = s.T_ms
    for k in range(11, 40):
        s.step(k * 1e-3, 1e-3, None, None)
        assert s.T_ms >= prev - 1e-12                          # rising, never falling
        prev = s.T_ms
    assert s.T_ms == pytest.approx(SS.slip_T_ms)
    assert s.T_d == 0.0 and T_d - 0.0 > 10 * 1e-3 * SS.torque_ramp_Nm_per_s
