"""rig/safety/supervisor.py on a synthetic rig: transitions with reasons, soft clamps that
warn once, the safe stop's command profile, watchdogs firing at the right cycle, e-stops."""
import pytest

from plant.config import ConfigError, Section
from rig.can.dbc import load_dbc
from rig.safety.settings import SafeStopConfig, WatchdogConfig
from rig.safety.supervisor import State

from support.synth import DT, LIMIT_S, Synth, make

THR = 5.0  # safe_stop.shaft_torque_zero_Nm in configs/rig.yaml


def states(s):
    return [d.state.name for _, d, _, _ in s.log]


def transitions(s):
    return [e.text for e in s.events() if " -> " in e.text]


# -- the state machine ------------------------------------------------------------------
def test_normal_run_idle_armed_running_stopping_safe():
    s = Synth(make())
    d, cmd = s.step()
    assert d.state == State.IDLE and not any(d.enables.values()) and cmd["T_d"] == 0
    d, cmd = s.step(start=True)
    assert d.state == State.ARMED and all(d.enables.values()) and not d.passthrough
    assert cmd["T_d"] == cmd["T_ms"] == 0.0          # nothing moving while armed
    d, cmd = s.step()
    assert d.state == State.RUNNING and d.passthrough and cmd["T_d"] == 120.0
    s.run(300)
    d, _ = s.step(stop=True)
    assert d.state == State.STOPPING and d.override is not None
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.SAFE and d.ok and not any(d.enables.values())
    assert transitions(s) == [
        "IDLE -> ARMED: start: devices answering, enabling amplifiers",
        "ARMED -> RUNNING: amplifiers enabled",
        "RUNNING -> STOPPING: stop requested",
        "STOPPING -> SAFE: safe stop complete (stop requested)"]
    assert not any(e.level == "fault" for e in s.events())


def test_sequence_done_stops_to_safe_and_a_new_run_can_start():
    s = Synth(make())
    s.to_running()
    s.step(done=True)
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.SAFE and "RUNNING -> STOPPING: sequence done" in transitions(s)
    d, _ = s.step(start=True)
    assert d.state == State.ARMED and "SAFE -> IDLE: new run requested" in transitions(s)


def test_start_waits_for_devices_then_faults_after_arm_timeout():
    s = Synth(make())
    s.stale = {"Torques"}
    d, _ = s.step(start=True)
    assert d.state == State.IDLE                      # pending, not armed
    d, _ = s.until(lambda d, c: d.state != State.IDLE)
    assert d.state == State.FAULT and s.t == pytest.approx(0.501)
    assert "start failed after 500 ms: frames not answering: Torques" in transitions(s)[-1]
    assert d.finished and not d.ok and not any(d.enables.values())
    d, _ = s.step(start=True)
    assert d.state == State.FAULT and "start refused: in FAULT (reset first)" in s.texts()[-1]
    d, _ = s.step(reset=True)
    assert d.state == State.IDLE and transitions(s)[-1] == "FAULT -> IDLE: reset by the operator"


def test_start_arms_as_soon_as_the_frames_arrive():
    s = Synth(make())
    s.stale = {"Drive"}
    s.step(start=True)
    s.run(20)
    s.stale = set()
    d, _ = s.step()
    assert d.state == State.ARMED


def test_fault_from_idle_has_no_stop_and_fault_from_armed_stops():
    s = Synth(make())
    s.over["estop"] = True
    d, _ = s.step()
    assert d.state == State.FAULT and d.finished and d.override is None
    assert "IDLE -> FAULT: fault: e-stop frame received on the bus" in transitions(s)
    s = Synth(make())
    s.step(start=True)
    s.stale = {"ServoS"}
    d, _ = s.step()
    assert d.state == State.FAULT and not d.finished and d.override["T_ms"] == 0.0
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.FAULT


def test_reset_refused_while_the_stop_runs():
    s = Synth(make())
    s.to_running()
    s.step(estop="SIGTERM")
    d, _ = s.step(reset=True)
    assert d.state == State.FAULT and "reset refused: safe stop in progress" in s.texts()
    d, _ = s.until(lambda d, c: d.finished)
    d, _ = s.step(reset=True)
    assert d.state == State.IDLE


# -- soft limits ------------------------------------------------------------------------
def test_soft_clamp_warns_once_per_episode():
    s = Synth(make())
    s.to_running()
    s.ctrl["T_mp"] = 5.0
    s.run(200)
    assert s.cmd["T_mp"] == 3.5
    warns = [t for t in s.texts() if "T_mp clamped" in t]
    assert warns == ["warning: T_mp clamped from 5 to 3.5 (soft limit 3.5)"]
    s.ctrl["T_mp"] = 1.0
    s.run(1100)                       # the episode ends after WARN_REARM_S
    s.ctrl["T_mp"] = 4.0
    s.run(10)
    assert len([t for t in s.texts() if "T_mp clamped" in t]) == 2
    assert s.sup.state == State.RUNNING


def test_soft_measurement_limit_warns_once_hard_limit_faults():
    s = Synth(make())
    s.to_running()
    s.est["F_s_est"] = 31000.0
    s.run(300)
    assert [t for t in s.texts() if "F_s" in t] == [
        "warning: F_s = 31000 N over its soft limit 30000 N"]
    s.est["F_s_est"] = 34000.0
    d, _ = s.step()
    assert d.state == State.FAULT
    assert transitions(s)[-1] == "RUNNING -> FAULT: fault: F_s = 34000 N over its hard limit 33000 N"


def test_slip_over_hard_limit_faults_only_when_turning():
    s = Synth(make(), omega=3.0)
    s.to_running()
    s.est["nu"] = 0.2
    s.run(50)
    assert s.sup.state == State.RUNNING
    s.omega = 50.0
    # one noisy sample is no slip: nu over its hard limit for watchdogs.slip_hold_ms (3 ms)
    # while turning is the fault, not a cycle sooner
    hold_s = s.sup.wcfg.slip_hold_ms / 1000.0
    d, _ = s.step()
    t_over = s.log[-1][0]
    assert d.state == State.RUNNING
    d, _ = s.until(lambda d, c: d.state != State.RUNNING)
    assert s.log[-1][0] - t_over == pytest.approx(hold_s, abs=1e-9)
    assert d.state == State.FAULT and "nu = 0.2 over its hard limit 0.05" in transitions(s)[-1]


# -- the safe stop ----------------------------------------------------------------------
def stop_profile(s):
    """After a stop began: the list of (t, T_d, T_l, T_ms, T_in, T_ds, phase)."""
    return [(t, c["T_d"], c["T_l"], c["T_ms"], m["T_in"], m["T_ds"], d.phase)
            for t, d, c, m in s.log if d.override is not None or d.phase == "done"]


def test_hard_limit_stop_ramps_torques_holds_clamping_then_releases():
    s = Synth(make(), tau=0.08)
    s.to_running()
    last = dict(s.cmd)
    s.over["T_d_act"] = 300.0                 # over the 267 N m hard limit
    s.until(lambda d, c: d.finished)
    assert "T_d = 300 N m over its hard limit 267 N m" in transitions(s)[-1]
    prof = stop_profile(s)
    ramp = 400.0 * DT
    # no step: the first override command is one ramp step from the last command
    assert prof[0][1] == pytest.approx(last["T_d"] - ramp)
    assert prof[0][2] == pytest.approx(last["T_l"] + ramp)
    for (_, d0, l0, *_), (_, d1, l1, *_) in zip(prof, prof[1:]):
        assert abs(d1 - d0) <= ramp + 1e-9 and abs(l1 - l0) <= ramp + 1e-9
    # T_d reaches zero at 400 N m/s: 120 N m in 0.3 s
    t0 = prof[0][0]
    t_zero = next(t for t, d, l, *_ in prof if d == 0.0 and l == 0.0)
    assert t_zero - t0 == pytest.approx(120.0 / 400.0 - DT, abs=1.5 * DT)
    # clamping held at max(hold_T_ms, last) = 0.4 until the shafts carry no torque
    held = [p for p in prof if p[6] in ("ramp", "hold")]
    assert all(p[3] == pytest.approx(0.4) for p in held)
    # never a cycle where T_ms drops while a shaft torque exceeds the threshold
    for prev, cur in zip(prof, prof[1:]):
        if cur[3] < prev[3]:
            assert abs(cur[4]) <= THR and abs(cur[5]) <= THR
    # the release begins only after the torques have been small for debounce_s
    t_rel = next(p[0] for p in prof if p[6] == "release")
    below = [p for p in prof if p[0] < t_rel and abs(p[4]) <= THR and abs(p[5]) <= THR]
    assert below and t_rel - below[-1][0] < 2 * DT
    assert max(abs(p[4]) for p in prof if p[0] >= t_rel) <= THR
    # then T_ms ramps down (2 N m/s) and the amplifiers are disabled
    t_done = next(p[0] for p in prof if p[6] == "done")
    assert t_done - t_rel == pytest.approx(0.4 / 2.0, abs=3 * DT)
    d_last = s.log[-1][1]
    assert d_last.state == State.FAULT and not any(d_last.enables.values())


def test_hold_uses_hold_T_ms_when_the_last_command_was_lower():
    s = Synth(make())
    s.ctrl["T_ms"] = 0.1
    s.to_running()
    s.step(stop=True)
    # toward safe_stop.hold_T_ms (0.3 N m) from the last 0.1 at clamp_rise_Nm_per_s (no
    # step: it would overshoot F_s), then held there
    rise = s.sup.scfg.clamp_rise_Nm_per_s * DT
    assert s.cmd["T_ms"] == pytest.approx(0.1 + rise)
    prof = [c["T_ms"] for _, _, c, _ in s.log[-1:]] + [s.step()[1]["T_ms"] for _ in range(40)]
    assert all(b - a == pytest.approx(rise) or b == pytest.approx(0.3) for a, b in
               zip(prof, prof[1:]))
    assert prof[-1] == pytest.approx(0.3) and max(prof) == pytest.approx(0.3)


def test_torque_returning_during_release_holds_clamping_again():
    s = Synth(make())
    s.to_running()
    s.step(stop=True)
    s.until(lambda d, c: d.phase == "release")
    s.run(20)
    s.over["T_in"] = 20.0
    _, released = s.step()
    # the release pauses (T_ms never falls while a shaft carries torque); torque that
    # persists for safe_stop.debounce_s is torque again: back to the hold, rising to 0.4
    debounce_n = round(s.sup.scfg.debounce_s / DT)
    for _ in range(debounce_n - 1):
        d, cmd = s.step()
        assert d.phase == "release" and cmd["T_ms"] == pytest.approx(released["T_ms"])
    d, cmd = s.step()
    assert d.phase == "hold" and "torque returned" in s.texts()[-1]
    d, cmd = s.run(round((0.4 - cmd["T_ms"]) / (s.sup.scfg.clamp_rise_Nm_per_s * DT)) + 2)
    assert d.phase == "hold" and cmd["T_ms"] == pytest.approx(0.4)
    del s.over["T_in"]
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.SAFE


def test_stale_torque_sensors_release_by_time():
    s = Synth(make())
    s.to_running()
    s.stale = {"Torques"}
    d, _ = s.step()
    assert d.state == State.FAULT and "frame Torques stale" in transitions(s)[-1]
    prof = stop_profile(s)
    s.until(lambda d, c: d.finished)
    prof = stop_profile(s)
    t_zero = next(p[0] for p in prof if p[1] == 0.0 and p[2] == 0.0)
    t_rel = next(p[0] for p in prof if p[6] == "release")
    assert t_rel - t_zero == pytest.approx(0.5, abs=1.5 * DT)      # settle_s
    assert "torque sensors stale, 0.5 s after the ramp" in " ".join(s.texts())


def test_timeout_releases_anyway_with_a_fault():
    s = Synth(make())
    s.to_running()
    s.over["T_ds"] = 50.0                    # the driveshaft never unloads
    s.step(stop=True)
    t0 = s.log[-1][0]                        # the stop's first cycle
    d, _ = s.until(lambda d, c: d.phase == "release")
    assert s.t - DT - t0 == pytest.approx(5.0, abs=1.5 * DT)
    assert d.state == State.FAULT
    assert any("fault: safe stop timeout after 5 s (T_in" in t for t in s.texts())
    d, _ = s.until(lambda d, c: d.finished)
    assert not d.ok


def test_stale_primary_feedback_freezes_T_mp_secondary_stale_keeps_open_loop_T_ms():
    s = Synth(make())
    s.to_running()
    s.ctrl["T_mp"] = 0.7
    s.run(2)
    s.stale = {"ServoP"}
    d, cmd = s.step()
    assert d.override["T_mp"] == pytest.approx(0.7)       # frozen, the controller is blind
    s.ctrl["T_mp"] = 2.0
    d, cmd = s.step()
    assert cmd["T_mp"] == pytest.approx(0.7)
    s2 = Synth(make())
    s2.to_running()
    s2.stale = {"ServoS"}
    d, cmd = s2.step()
    assert d.override["T_mp"] is None and d.r_g_hold == 1.0   # ratio controller holds r_g
    assert cmd["T_ms"] == pytest.approx(0.4)
    s2.until(lambda d, c: d.finished)
    assert all(p[3] == pytest.approx(0.4) for p in stop_profile(s2) if p[6] != "release" and p[6] != "done")


# -- watchdogs --------------------------------------------------------------------------
def test_stale_frame_fires_at_the_first_cycle_over_its_limit():
    s = Synth(make())
    s.to_running()
    age = {"v": 0.0}
    orig = s.ages

    def ages():
        a = orig()
        a["Shafts"] = (age["v"], LIMIT_S)
        age["v"] = round(age["v"] + DT, 9)
        return a
    s.ages = ages
    d, _ = s.until(lambda d, c: d.state == State.FAULT)
    assert "frame Shafts stale (age 6.0 ms > limit 5.0 ms)" in transitions(s)[-1]
    assert sum(1 for x in states(s) if x == "RUNNING") == 503 + 6   # to_running gives 503 RUNNING cycles; age 5 ms still fine


def test_overrun_budget_per_window():
    s = Synth(make())
    s.to_running()
    for i in range(50):
        s.health["overruns"] += 1
        s.step()
    assert s.sup.state == State.RUNNING
    s.run(1000)                       # the window slides
    for i in range(50):
        s.health["overruns"] += 1
        s.step()
    assert s.sup.state == State.RUNNING
    s.health["overruns"] += 1
    d, _ = s.step()
    assert d.state == State.FAULT and "51 loop overruns in 1 s (budget 50)" in transitions(s)[-1]


def test_long_stall_faults_short_stall_is_tolerated():
    s = Synth(make())
    s.to_running()
    s.health["stall_s"] = 0.020
    s.run(100)
    assert s.sup.state == State.RUNNING and s.sup.watchdogs.counts["stalls"] == 1
    assert [t for t in s.texts() if "stall" in t] == [
        "warning: loop stalled 20.0 ms, tolerated (limit 50 ms)"]
    s.health["stall_s"] = 0.060
    d, _ = s.step()
    assert d.state == State.FAULT and "loop stalled 60.0 ms (limit 50 ms)" in transitions(s)[-1]


def test_bus_off_and_bus_errors():
    s = Synth(make())
    s.to_running()
    s.health["bus_off"] = True
    d, _ = s.step()
    assert d.state == State.FAULT and "CAN bus-off" in transitions(s)[-1]
    s = Synth(make())
    s.to_running()
    s.health["bus_errors"] = 20
    d, _ = s.step()
    assert d.state == State.RUNNING
    s.health["bus_errors"] = 21
    d, _ = s.step()
    assert d.state == State.FAULT and "21 bus errors in 1 s" in transitions(s)[-1]


def test_single_rejected_frame_tolerated_burst_faults():
    s = Synth(make())
    s.to_running()
    s.health["rejected"] = {"checksum": 1}
    s.run(200)
    s.health["rejected"] = {"checksum": 2}
    s.run(200)
    assert s.sup.state == State.RUNNING and s.sup.watchdogs.counts["rejected"] == 2
    assert [t for t in s.texts() if "rejected" in t] == [
        "warning: rejected frame tolerated (checksum: 1); 1 so far"]    # once per episode
    for n in range(3, 8):
        s.health["rejected"] = {"checksum": n}
        d, _ = s.step()
    assert d.state == State.FAULT
    assert "burst of 5 rejected frames within 100 ms (checksum: 7)" in transitions(s)[-1]


def test_amplifier_trip_and_device_watchdog_status():
    s = Synth(make())
    s.to_running()
    s.over["ms_status"] = 0x05
    d, _ = s.step()
    assert d.state == State.FAULT
    assert "amplifier ms tripped: hardware protection (status 0x5)" in transitions(s)[-1]
    s = Synth(make())
    s.to_running()
    s.over["mp_status"] = 0x03
    d, _ = s.step()
    assert "amplifier mp reports a fault (status 0x3)" in transitions(s)[-1]
    assert d.override["T_mp"] is not None          # no primary servo: T_mp frozen
    s = Synth(make())
    s.to_running()
    s.over["d_status"] = 0x0A          # heartbeat lost: fault + watchdog bits (rig/sim): the inverter dropped torque
    d, _ = s.step()
    assert "amplifier d dropped torque: device watchdog" in transitions(s)[-1]


def test_amplifier_that_disables_itself_faults():
    s = Synth(make())
    s.to_running()
    s.over["l_status"] = 0
    d, _ = s.until(lambda d, c: d.state == State.FAULT)
    assert "amplifier l not enabled" in transitions(s)[-1]


def test_torque_feedback_not_following_faults_after_tracking_ms():
    s = Synth(make())
    s.to_running()
    s.over["T_d_act"] = 0.0
    t0 = s.t
    d, _ = s.until(lambda d, c: d.state == State.FAULT)
    assert s.t - DT - t0 == pytest.approx(0.2, abs=1.5 * DT)
    assert "T_d_act = 0 N m does not follow the command 120 N m" in transitions(s)[-1]


def test_stuck_shaft_speed_found_by_plausibility():
    s = Synth(make())
    s.to_running()
    s.over["omega_p"] = 100.0
    s.omega = 100.0
    s.run(200)
    assert s.sup.state == State.RUNNING              # frozen at the true value: harmless
    s.omega = 120.0                                  # the motor moves, the sensor does not
    t0 = s.t
    d, _ = s.until(lambda d, c: d.state == State.FAULT)
    assert s.t - DT - t0 == pytest.approx(0.1, abs=1.5 * DT)
    assert "omega_p = 100 rad/s implausible: omega_d says 120 rad/s" in transitions(s)[-1]


def test_secondary_speed_plausibility_uses_the_load_ratio():
    s = Synth(make(load_ratio=2.0))
    s.over["omega_l"] = 200.0
    s.to_running()
    s.run(300)
    assert s.sup.state == State.RUNNING
    s.over["omega_l"] = 300.0
    d, _ = s.until(lambda d, c: d.state == State.FAULT)
    assert "omega_s = 100 rad/s implausible" in transitions(s)[-1]


def test_rig_state_codes_follow_the_dbc():
    import cantools
    db = cantools.database.load_file("configs/empact.dbc")
    names = {v: str(k) for v, k in db.get_message_by_name("RIG_HEARTBEAT")
             .get_signal_by_name("rig_state").choices.items()}
    s = Synth(make())
    s.step()
    codes = [s.sup.rig_state()]                        # IDLE
    s.step(start=True)
    s.run(20)
    codes.append(s.sup.rig_state())                    # RUNNING
    s.step(estop="SIGINT")
    codes.append(s.sup.rig_state())                    # stopping
    s.until(lambda d, c: d.finished)
    codes.append(s.sup.rig_state())                    # after the e-stop's stop
    assert [names[c] for c in codes] == ["IDLE", "RUN", "SAFE_STOP", "ESTOP"]


# -- e-stops ----------------------------------------------------------------------------
@pytest.mark.parametrize("req, meas, text", [
    ({"estop": "SIGINT"}, {}, "e-stop requested (SIGINT)"),
    ({"estop": True}, {}, "e-stop requested (operator)"),
    ({}, {"estop": True}, "e-stop frame received on the bus"),
    ({"abort": "nu above 0.03 for 0.2 s"}, {}, "sequence aborted: nu above 0.03 for 0.2 s"),
])
def test_estop_paths_go_through_the_safe_stop(req, meas, text):
    s = Synth(make())
    s.to_running()
    s.over.update(meas)
    d, cmd = s.step(**req)
    assert d.state == State.FAULT and d.override is not None and d.phase == "ramp"
    assert transitions(s)[-1] == f"RUNNING -> FAULT: fault: {text}"
    assert cmd["T_d"] == pytest.approx(120.0 - 0.4) and cmd["T_ms"] == pytest.approx(0.4)
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.FAULT and not d.ok and s.sup.faults[0] == text


def test_fault_during_a_normal_stop_turns_it_into_a_fault_stop_without_a_step():
    s = Synth(make())
    s.to_running()
    s.step(stop=True)
    s.run(100)
    before = s.cmd["T_d"]
    d, cmd = s.step(estop="SIGTERM")
    assert d.state == State.FAULT and cmd["T_d"] == pytest.approx(before - 0.4)
    assert transitions(s)[-1] == "STOPPING -> FAULT: fault: e-stop requested (SIGTERM)"


# -- config readers ---------------------------------------------------------------------
def test_readers_of_watchdogs_and_safe_stop():
    rig = Section.load("configs/rig.yaml")
    w = WatchdogConfig.from_section(rig.section("watchdogs"))
    assert (w.overrun_budget, w.stall_ms) == (50, 50.0)
    s = SafeStopConfig.from_section(rig.section("safe_stop"))
    assert (s.torque_ramp_Nm_per_s, s.shaft_torque_zero_Nm, s.hold_T_ms, s.timeout_s) == (400, 5, 0.3, 5)
    with pytest.raises(ConfigError, match=r"w.yaml:3: watchdogs.stall: unknown key"):
        WatchdogConfig.from_section(Section.from_text(
            "watchdogs:\n  overrun_budget: 5\n  stall: 3\n  stall_ms: 50\n",
            "w.yaml").section("watchdogs"))
    with pytest.raises(ConfigError, match="safe_stop.timeout_s: must be > 0"):
        SafeStopConfig.from_section(Section.from_text(
            "safe_stop:\n  torque_ramp_Nm_per_s: 100\n  shaft_torque_zero_Nm: 1\n  hold_T_ms: 0\n  timeout_s: 0\n",
            "s.yaml").section("safe_stop"))


def test_from_config_uses_the_dbc_frames():
    from rig.safety.supervisor import Supervisor
    sup = Supervisor.from_config(Section.load("configs/rig.yaml"), DT)
    assert sup.watchdogs.frame_signals["TORQUE"] == {"T_in", "T_ds", "T_lm"}
    assert set(sup.watchdogs.frame_signals) == {"AMP_P_FB", "AMP_S_FB", "SHAFT_SPEED",
                                                "INV_D_FB", "INV_L_FB", "TORQUE"}


# -- property: the belt rule holds for any shaft torque trace ------------------------------
import itertools  # noqa: E402

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

BELT_TIMEOUT_S = 1.5
BELT_EXAMPLES: list = []      # per example: (cycles judged, T_ms decreases judged, timed out)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(1, 400), st.floats(-40, 40)), min_size=1, max_size=12),
       st.floats(0.0, 0.6))
def test_clamping_never_drops_while_a_shaft_carries_torque(trace, T_ms):
    """Whatever the measured shaft torques do during a stop (held segments of random
    length and level, repeated; every reading fresh), T_ms never decreases in a cycle with
    |T_in| or |T_ds| over the threshold before the stop's timeout, and the stop ends
    (timeout at the latest) with T_ms = 0. The timeout is read from the supervisor's own
    events (its fault 'safe stop timeout'), the torques from what the synthetic rig fed it.
    (Stale torque sensors in the stop: test_safety_supervisor_inputs.py.)"""
    s = Synth(make(safe_stop={"timeout_s": BELT_TIMEOUT_S}))
    s.ctrl["T_ms"] = T_ms
    s.to_running()
    d, cmd = s.step(stop=True)
    assert d.state == State.STOPPING
    prev, timed_out, judged, decreases = cmd["T_ms"], False, 0, 0
    n_max = round((BELT_TIMEOUT_S + 2.0) / DT)             # the release takes < 0.5 s
    for n, v in itertools.cycle(trace):
        for _ in range(n):
            s.T_in, s.T_ds = v, -v / 2
            d, cmd = s.step()
            timed_out = timed_out or any("safe stop timeout" in e.text for e in d.events)
            if not timed_out:
                judged += 1
                if cmd["T_ms"] < prev:
                    decreases += 1
                    assert abs(v) <= THR and abs(v / 2) <= THR, (s.t, v, prev, cmd["T_ms"])
            prev = cmd["T_ms"]
            if d.finished or len(s.log) > n_max + 600:
                break
        if d.finished or len(s.log) > n_max + 600:
            break
    assert d.finished and cmd["T_ms"] == 0.0, (d.phase, cmd)
    assert judged > 0
    BELT_EXAMPLES.append((judged, decreases, timed_out))


def test_the_belt_rule_property_saw_releases_and_timeouts():
    """The property above must not pass by timing out in every example (then no decrease
    of T_ms is ever judged) nor by never meeting a trace that keeps torque on."""
    if len(BELT_EXAMPLES) < 100:
        test_clamping_never_drops_while_a_shaft_carries_torque()
    released = sum(1 for _, dec, out in BELT_EXAMPLES if dec > 0 and not out)
    timeouts = sum(1 for *_, out in BELT_EXAMPLES if out)
    assert len(BELT_EXAMPLES) >= 100
    assert released >= 20 and timeouts >= 5, (released, timeouts, len(BELT_EXAMPLES))


def test_a_nan_controller_command_is_held_and_faults():
    s = Synth(make())
    s.to_running()
    s.ctrl["T_ms"] = float("nan")
    d, cmd = s.step()
    assert cmd["T_ms"] == pytest.approx(0.4)                 # last finite value held
    d, cmd = s.step()
    assert d.state == State.FAULT and cmd["T_ms"] == pytest.approx(0.4)
    assert transitions(s)[-1] == "RUNNING -> FAULT: fault: controller command T_ms not finite: last value held"


@pytest.mark.parametrize("when", ["at the fault", "during the stop"])
def test_secondary_servo_down_cuts_drive_torque_at_the_unclamped_rate(when):
    """No clamping left: the belt slips for every cycle of torque, so T_d and T_l go out at
    safe_stop.unclamped_ramp_Nm_per_s (4000 N m/s: 120 N m in 30 ms), not 400 N m/s."""
    s = Synth(make())
    s.to_running()
    if when == "at the fault":
        s.over["ms_status"] = 0x07                    # enabled + fault + tripped
    else:
        s.step(stop=True)
        s.run(50)                                     # 50 ms into the 400 N m/s ramp
        assert s.cmd["T_d"] == pytest.approx(120.0 - 400.0 * 0.051, abs=0.5)
        s.over["ms_status"] = 0x07
    t0 = s.t
    s.until(lambda d, c: c["T_d"] == 0.0 and c["T_l"] == 0.0)
    assert s.t - t0 < (120.0 / 4000.0) + 3 * DT
    warn = [t for t in s.texts() if "no clamping, T_d and T_l cut at 4000 N m/s" in t]
    assert len(warn) == 1 and "secondary servo amplifier down (status 7)" in warn[0]


def test_a_normal_stop_keeps_the_gentle_ramp_and_says_why_t_mp_froze():
    s = Synth(make())
    s.to_running()
    s.step(stop=True)
    s.over["mp_status"] = 0x03                        # primary servo lost during the stop
    s.until(lambda d, c: c["T_d"] == 0.0)
    assert not any("no clamping" in t for t in s.texts())
    assert any("primary feedback lost, T_mp frozen" in t for t in s.texts())


@pytest.mark.parametrize("old, new, message", [
    ("hold_T_ms: 0.3", "hold_T_ms: 0.9", "safe_stop.hold_T_ms: 0.9 N m is above the T_ms limit"),
    ("torque_ramp_Nm_per_s: 400", "torque_ramp_Nm_per_s: 40",
     "safe_stop.torque_ramp_Nm_per_s: 40 N m/s takes 6.25 s to ramp 250 N m"),
    ("shaft_torque_zero_Nm: 5 ", "shaft_torque_zero_Nm: 1.0e300 ", "safe_stop.shaft_torque_zero_Nm"),
    ("timeout_s: 5 ", "timeout_s: 1.0e300 ", "safe_stop.timeout_s"),
    ("stall_ms: 50", "stall_ms: 1.0e300", "watchdogs.stall_ms"),
    ("overrun_budget: 50", "overrun_budget: 10000000000000000000", "watchdogs.overrun_budget"),
])
def test_a_protection_configured_away_is_refused(tmp_path, old, new, message):
    """A value that would switch a watchdog or the stop off while looking configured."""
    from rig.can.config import default_config_path
    from rig.can.dbc import default_dbc_path
    from rig.rigconfig import load_rig_config
    text = default_config_path().read_text()
    assert old in text
    (tmp_path / "empact.dbc").write_text(default_dbc_path().read_text())
    bad = tmp_path / "rig.yaml"
    bad.write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_rig_config(bad)
