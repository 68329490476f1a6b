"""The safety path (rig/safety) with inputs it should never get: Supervisor.update/commands
on the synthetic rig of tests/support/synth.py, fed what the device layer should never give but a
broken frame, a float-typed DBC signal or another integrator could: NaN/inf/None/bool
measurements, a status nibble that is no number, shaft torque sensors that go stale
while the belt still carries torque, inputs that are None, a frame that stops being aged.

Properties: commands() stays within the soft limits (and the power limit) for any
controller output; a stale frame stops the rig in every live state within its limit plus
one cycle; the safe stop keeps T_ms until the shafts are known (or long enough assumed)
to carry no torque."""
import math

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from rig.safety.supervisor import State

from support.synth import DT, FRAMES, LIMIT_S, Synth, make

NAN, INF = float("nan"), float("inf")
SOFT = {"T_mp": 3.5, "T_ms": 0.6, "T_d": 250.0, "T_l": 250.0}   # configs/rig.yaml
P_SOFT = 81000.0
SETTLE_S = 0.5          # safe_stop.settle_s default
HOLD_T_MS = 0.3         # safe_stop.hold_T_ms


def transitions(s):
    return [e.text for e in s.events() if " -> " in e.text]


def loaded_hold(s: Synth, n: int = 100) -> None:
    """Running, stop requested, ramp done, the driveshaft still loaded (50 N m): hold."""
    s.to_running()
    s.over["T_ds"] = 50.0
    s.step(stop=True)
    s.until(lambda d, c: d.phase == "hold")
    s.run(n)
    assert s.log[-1][1].phase == "hold" and s.cmd["T_ms"] == pytest.approx(0.4)


# -- question 3: clamping is kept while the shaft torque is unknown -------------------
@pytest.mark.parametrize("bad", [NAN, INF, -INF])
def test_non_finite_shaft_torque_is_unknown_not_zero(bad):
    """A NaN T_ds compares as 'not over the threshold'; taken as 'no torque' it would
    release the clamping after debounce_s with 50 N m on the driveshaft one cycle
    earlier. Unknown torque waits settle_s like a stale sensor."""
    s = Synth(make(), tau=0.08)
    loaded_hold(s)
    s.over["T_ds"] = bad
    t0 = s.t
    s.until(lambda d, c: c["T_ms"] < 0.4 - 1e-12)
    assert s.t - DT - t0 >= SETTLE_S - 1e-9


def test_non_finite_shaft_torque_at_the_stop_start_holds_at_least_hold_T_ms():
    """With the motors at zero torque and T_in NaN, the stop's hold torque is
    max(hold_T_ms, last T_ms), not the last T_ms (0.1 N m): NaN is no proof that no torque
    flows."""
    s = Synth(make())
    s.ctrl.update(T_d=0.0, T_l=0.0, T_ms=0.1)
    s.to_running()
    s.over["T_in"] = NAN
    d, cmd = s.step(stop=True)
    # the hold is HOLD_T_MS, reached from 0.1 at safe_stop.clamp_rise_Nm_per_s
    assert d.state == State.STOPPING and s.sup.stop.T_ms_hold == pytest.approx(HOLD_T_MS)
    assert cmd["T_ms"] > 0.1
    d, cmd = s.run(round((HOLD_T_MS - 0.1) / (s.sup.scfg.clamp_rise_Nm_per_s * 1e-3)) + 2)
    assert d.state == State.STOPPING and cmd["T_ms"] == pytest.approx(HOLD_T_MS)


def test_torque_sensor_stale_after_torque_was_seen_waits_settle_s_from_then():
    """The torque frame goes stale in the hold while the last fresh T_ds said 50 N m,
    more than settle_s after the ramp ended: settle_s runs from the last cycle a shaft
    was seen carrying torque, not from the ramp's end (which would release at once)."""
    s = Synth(make(), tau=0.08)
    loaded_hold(s, n=800)                    # > settle_s after the ramp, still loaded
    s.stale = {"Torques"}
    t0 = s.t
    s.until(lambda d, c: c["T_ms"] < 0.4 - 1e-12)
    assert s.t - DT - t0 >= SETTLE_S - 2 * DT
    d, _ = s.until(lambda d, c: d.finished)
    assert d.state == State.FAULT and "frame Torques stale" in " ".join(s.texts())


def test_stale_gap_does_not_count_as_time_below_the_threshold():
    """debounce_s means the torques stayed below the threshold that long: a stale gap
    between two fresh low readings is not evidence of it (release must wait debounce_s
    of fresh readings after the gap, settle_s not being over yet)."""
    s = Synth(make(safe_stop={"debounce_s": 0.05, "settle_s": 1.0}), tau=0.08)
    loaded_hold(s)
    s.over.update(T_in=0.0, T_ds=0.0)
    s.step()                                 # one fresh low reading: t_below starts
    # (t_below, the debounce's start, is shown nowhere outside the stop)
    assert s.log[-1][1].phase == "hold" and s.sup.stop.t_below is not None
    s.stale = {"Torques"}
    s.run(60)                                # stale for 60 ms > debounce_s
    s.stale = set()
    d, cmd = s.step()
    assert cmd["T_ms"] == pytest.approx(0.4) and d.phase == "hold"
    d, _ = s.until(lambda d, c: d.phase == "release")
    assert d.state == State.FAULT


# -- question 4: no exception on unusual measurements ----------------------------------
@pytest.mark.parametrize("bad", [NAN, INF, -INF, "x", 2.5, -1, None])
def test_status_that_is_no_number_faults_instead_of_raising(bad):
    """A status that int() refuses (NaN: ValueError, inf: OverflowError) is a fault and a
    stop, not an exception out of update (which would leave the amplifiers enabled with
    the last torques held by the devices)."""
    s = Synth(make())
    s.to_running()
    s.over["ms_status"] = bad
    d, cmd = s.step()
    assert d.state == State.FAULT and d.override is not None
    assert any("amplifier ms" in t for t in transitions(s))
    s.over.pop("ms_status")
    d, _ = s.until(lambda d, c: d.finished)
    assert not any(d.enables.values())


@pytest.mark.parametrize("bad", [NAN, INF, None])
def test_status_that_is_no_number_while_arming_does_not_raise(bad):
    """(None is no 'enabled' either: the rig must not stay ARMED for ever with the
    amplifiers enabled)"""
    s = Synth(make())
    s.over["d_status"] = bad
    s.step(start=True)
    d, _ = s.run(5)
    assert d.state == State.FAULT and any("amplifier d" in t for t in transitions(s))
    d, _ = s.until(lambda d, c: d.finished)
    assert not any(d.enables.values())


@pytest.mark.parametrize("bad", [NAN, INF, -INF, True, None, 1e308])
def test_every_measurement_unusual_does_not_raise_and_stays_in_limits(bad):
    s = Synth(make())
    s.to_running()
    for k in s.meas():
        if k != "estop":
            s.over[k] = bad
    for _ in range(50):
        d, cmd = s.step()
        for k, lim in SOFT.items():
            assert math.isfinite(cmd[k]) and abs(cmd[k]) <= lim
    assert d.state == State.FAULT and d.override is not None      # stopped, not blind


def test_nan_ratio_estimate_freezes_T_mp_instead_of_holding_r_g_nan():
    """A NaN ratio estimate is no setpoint to hold for the whole stop: T_mp is frozen."""
    s = Synth(make())
    s.to_running()
    s.est["r_g"] = NAN
    d, _ = s.step(stop=True)
    assert d.r_g_hold is None and d.override["T_mp"] == pytest.approx(0.5)


@pytest.mark.parametrize("which", ["meas", "ages", "health"])
def test_none_inputs_do_not_raise(which):
    s = Synth(make())
    s.to_running()
    args = dict(t=s.t, meas=s.meas(), est=dict(s.est), ages=s.ages(),
                health=dict(s.health), requests={})
    args[which] = None
    d = s.sup.update(**args)
    cmd = s.sup.commands(d, dict(s.ctrl), args["meas"])
    assert all(abs(cmd[k]) <= lim for k, lim in SOFT.items())


# -- question 2: a stale frame stops the rig in every live state -------------------------
def test_a_frame_no_longer_aged_is_stale():
    """ages is the only view of staleness: a frame that was judged and then is left out
    (or ages = None) is stale, or the rig would run on its last values."""
    s = Synth(make())
    s.to_running()
    orig = s.ages
    s.ages = lambda: {f: a for f, a in orig().items() if f != "Torques"}
    d, _ = s.step()
    assert d.state == State.FAULT and "frame Torques" in transitions(s)[-1]
    s2 = Synth(make())
    s2.to_running()
    m = s2.meas()
    d = s2.sup.update(s2.t, m, dict(s2.est), None, dict(s2.health), {})
    assert d.state == State.FAULT


def _aging(s: Synth, frame: str, age0: float = 0.0, never: bool = False):
    """From now on ``frame`` is no longer received: its age grows by DT a cycle (or it
    was never received: age inf)."""
    orig = s.ages
    age = {"v": age0}

    def ages():
        a = orig()
        a[frame] = (INF if never else age["v"], LIMIT_S)
        age["v"] = round(age["v"] + DT, 9)
        return a
    s.ages = ages


def _cycles_to_fault(s: Synth) -> int:
    n = 0
    while s.sup.state != State.FAULT:
        s.step()
        n += 1
        assert n < 100
    return n


@pytest.mark.parametrize("frame", sorted(FRAMES))
@pytest.mark.parametrize("where", ["ARMED", "RUNNING", "STOPPING", "FAULT-stop"])
def test_stale_frame_stops_in_every_live_state_within_limit_plus_one_cycle(frame, where):
    s = Synth(make(watchdogs={"arm_timeout_ms": 2000}))
    if where == "ARMED":
        s.over["ms_status"] = 0             # the secondary does not report enabled yet
        d, _ = s.step(start=True)
        assert d.state == State.ARMED
    else:
        s.to_running()
    if where == "STOPPING":
        d, _ = s.step(stop=True)
        assert d.state == State.STOPPING
    if where == "FAULT-stop":
        d, _ = s.step(abort="test")
        assert d.state == State.FAULT and not d.finished
        _aging(s, frame, age0=DT)
        n = 0
        while not any(f"frame {frame} stale" in t for t in s.texts()):
            s.step()
            n += 1
            assert n < 100
        assert n * DT <= LIMIT_S + DT + 1e-9
        return
    _aging(s, frame, age0=DT)
    n = _cycles_to_fault(s)
    assert n * DT <= LIMIT_S + DT + 1e-9
    assert f"frame {frame} stale" in transitions(s)[-1]
    assert s.log[-1][1].override is not None           # through the safe stop


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_never_received_frame_blocks_arming_and_stops_a_live_rig(frame):
    s = Synth(make())
    _aging(s, frame, never=True)
    d, cmd = s.step(start=True)
    assert d.state == State.IDLE and not any(d.enables.values())
    d, _ = s.until(lambda d, c: d.state != State.IDLE)
    assert d.state == State.FAULT and f"frames not answering: {frame}" in transitions(s)[-1]
    assert not any(d.enables.values()) and d.finished
    s = Synth(make())                        # live: a frame lost for good (age inf)
    s.to_running()
    _aging(s, frame, never=True)
    d, _ = s.step()
    assert d.state == State.FAULT and f"frame {frame} stale (never received" in transitions(s)[-1]


# -- question 1: commands() never exceed the soft limits ---------------------------------
any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([NAN, INF, -INF, 0.0, -0.0, 1e308, -1e308, 5e-324]))
ctrl_st = st.fixed_dictionaries({k: st.one_of(st.none(), any_float, st.booleans())
                                 for k in SOFT})


def _prepared(where: str) -> Synth:
    s = Synth(make())
    if where == "ARMED":
        s.over["ms_status"] = 0
        s.step(start=True)
    elif where != "IDLE":
        s.to_running()
    if where == "STOPPING":
        s.step(stop=True)
    elif where == "STOPPING-frozen":
        s.stale = {"ServoP"}
        s.step()
    elif where == "SAFE":
        s.step(stop=True)
        s.until(lambda d, c: d.finished)
    return s


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["IDLE", "ARMED", "RUNNING", "STOPPING", "STOPPING-frozen", "SAFE"]),
       st.lists(st.tuples(ctrl_st, any_float, any_float), min_size=1, max_size=8))
def test_commands_always_within_the_soft_and_power_limits(where, steps):
    s = _prepared(where)
    for ctrl, w_d, w_l in steps:
        s.ctrl = ctrl
        s.over.update(omega_d=w_d, omega_l=w_l)
        d, cmd = s.step()
        for k, lim in SOFT.items():
            v = cmd[k]
            assert type(v) is float and math.isfinite(v) and abs(v) <= lim, (k, v)
        for k, w in (("T_d", w_d), ("T_l", w_l)):
            if math.isfinite(w) and w != 0.0:
                assert abs(cmd[k] * w) <= P_SOFT * (1 + 1e-12), (k, cmd[k], w)
        if not d.passthrough and d.override is None:
            assert all(cmd[k] == 0.0 for k in SOFT)
