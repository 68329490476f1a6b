"""The paper's validation run (section 5.2) on the simulated rig: what Figures 8 and 9 show.

One lockstep run of configs/sequences/paper_validation.yaml, then the figures the paper
reports, each read from the log over the step of the sequence where the paper states it:
r_g 0.5 -> 2.0 -> 0.5 at 2 mm/s sheave speed; F_s about 10 kN at T_ms = 0.2 N m and about
18 kN, not 20, at 0.4 N m (actuation friction); T_mp near 0 N m while not shifting
(friction holds the worm); small slip.

Each figure is held at the precision the model reaches, with the margin stated beside it
(the lockstep run is deterministic: the margin is for legitimate changes of controller or
model, not for noise). Where a figure is the evidence of a mechanism, the same run with
that mechanism taken out of the parameter file (tests/support/configs.py) moves the figure
beyond its tolerance: without the worm's friction T_mp carries the ring torque in the
holds; without the secondary spindle's and gears' friction F_s is the friction-free
T_ms * clamp_gain (plant/kinematics.py), 10.05 and 20.11 kN.

Measured by `python3 -m rig.cli run configs/sequences/paper_validation.yaml --fast` (and
`--params` with the file of params_without, and paper_validation_slip.yaml), read as below:
F_s 9.47 kN at 0.2 N m and 18.87 kN at 0.4 N m (without the clamping path's friction
10.06 and 20.11 kN); |T_mp| <= 0.004 N m (one step of T_mp_act) in every hold (without the
worm's friction 0.15, 1.21, 1.47, 0.00, 0.12 N m); max |nu| 1.44 % (2.75 % with slip
control); mean F_s above 100 rad/s 16.10 kN (8.09 kN with slip control).
"""
import re

import numpy as np
import pytest

from plant.kinematics import Kinematics
from plant.params import load_params
from rig.commands.plot import load_series
from rig.log import read_log
from rig.session import Session

from support.configs import params_without

SEQ = "configs/sequences/paper_validation.yaml"
SEQ_SLIP = "configs/sequences/paper_validation_slip.yaml"
STEP = re.compile(r"step (\d+)/(\d+) '(.+)' started")
CLAMP_GAIN = Kinematics(load_params()).clamp_gain          # N per N m, friction-free

# the figures the model reaches (module docstring) and how far each may move
F_S_02, F_S_02_TOL = 9.47e3, 0.25e3        # N; friction-free 10.05 kN is 0.58 kN away
F_S_04, F_S_04_TOL = 18.87e3, 0.5e3        # N; friction-free 20.11 kN is 1.24 kN away
T_MP_HOLD = 0.05                           # N m; the model: one 0.004 N m step at most
NU_MAX, NU_MAX_SLIP, NU_TOL = 0.0144, 0.0275, 0.01   # max |nu|, within 1 %-point
F_S_MEAN_RATIO, F_S_MEAN_RATIO_TOL = 0.502, 0.05     # slip control / open loop, mean F_s
SLIP_HOLD_TOL = 0.002                      # nu - nu_ref in the holds: the model 0.09 %-points

HOLDS = ("settle", "settle at 0.4 N m", "settle at 90 N m", "settle at LOW",
         "settle at 200 N m")


def _validation(tmp_path_factory, seq, params=None):
    """One lockstep run: (RunResult, {step name: start time}, series of the log)."""
    log = tmp_path_factory.mktemp("pv") / "pv.mcap"
    res = Session(seq, fast=True, log=log, params=params and str(params)).run()
    steps = {}
    for topic, t_ns, m in read_log(log, topics=("/rig/events",)):
        hit = STEP.search(m["text"])
        if hit:
            steps[hit.group(3)] = m["t"]
    series = load_series(str(log), topics=("/plant/truth", "/rig/sensors", "/rig/setpoints",
                                           "/rig/controllers"),
                         fields={"/rig/setpoints": {"r_g", "nu"},
                                 "/rig/controllers": {"nu_ref", "clamp_mode"}})
    return res, steps, series


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _validation(tmp_path_factory, SEQ)


@pytest.fixture(scope="module")
def run_without_worm_friction(tmp_path_factory):
    params = params_without(tmp_path_factory.mktemp("params"), friction=("worm",))
    return _validation(tmp_path_factory, SEQ, params)


@pytest.fixture(scope="module")
def run_without_clamping_friction(tmp_path_factory):
    """The friction of the path from M_s to the secondary sheave: gearhead and chain
    (gears_s) and the secondary spindle (spindle_s)."""
    params = params_without(tmp_path_factory.mktemp("params"),
                            friction=("spindle_s", "gears_s"))
    return _validation(tmp_path_factory, SEQ, params)


@pytest.fixture(scope="module")
def slip_run(tmp_path_factory):
    return _validation(tmp_path_factory, SEQ_SLIP)


def _times(steps, name):
    names = list(steps)
    i = names.index(name)
    return steps[name], steps[names[i + 1]] if i + 1 < len(names) else None


def _steady(s, steps, name, key, topic="/plant/truth", last=1.0):
    """The median of ``key`` over the last ``last`` seconds of step ``name``."""
    a, b = _times(steps, name)
    d = s[topic]
    m = (d["log_t"] >= b - last) & (d["log_t"] < b)
    assert m.sum() >= 0.9 * last * 1000, (name, int(m.sum()))     # 1 kHz: the hold is there
    return float(np.median(d[key][m]))


def _clamping(run):
    _, steps, s = run
    return _steady(s, steps, "settle", "F_s"), _steady(s, steps, "settle at 0.4 N m", "F_s")


def _hold_torques(run):
    _, steps, s = run
    return {name: abs(_steady(s, steps, name, "T_mp_act", topic="/rig/sensors"))
            for name in HOLDS}


def _max_slip(series):
    tr = series["/plant/truth"]
    return float(np.abs(tr["nu"][tr["omega_p"] > 20]).max())


def test_run_completes(run):
    res, steps, _ = run
    assert res.ok, res.reason
    assert {"shift up", "clamp 0.4", "settle at 0.4 N m", "shift down"} <= set(steps)


def test_ratio_and_sheave_speed(run):
    _, steps, s = run
    tr = s["/plant/truth"]
    assert tr["r_g"].max() == pytest.approx(2.0, abs=0.01)       # the model: 2.0036
    a, b = _times(steps, "shift up")
    t, x_p = tr["log_t"], tr["x_p"]
    m = (t > a + 0.5) & (t < b - 0.5)
    speed = np.polyfit(t[m], x_p[m], 1)[0]
    assert speed == pytest.approx(0.002, rel=0.01)     # the commanded 2 mm/s; the model 0.1 %
    assert tr["r_g"][-1] == pytest.approx(0.5, abs=0.005)       # the model: 0.5011


def test_clamping_force_10kN_then_18_not_20(run):
    F_02, F_04 = _clamping(run)
    assert F_02 == pytest.approx(F_S_02, abs=F_S_02_TOL)
    assert F_04 == pytest.approx(F_S_04, abs=F_S_04_TOL)
    # friction takes its share: distinguishably below the friction-free force
    assert F_04 < 0.4 * CLAMP_GAIN - F_S_04_TOL and F_02 < 0.2 * CLAMP_GAIN - F_S_02_TOL


def test_without_the_clamping_paths_friction_the_force_is_the_friction_free_one(
        run_without_clamping_friction):
    """The control of the test above: the same run with gears_s and spindle_s taken out
    reaches T_ms * clamp_gain, outside both tolerances."""
    res = run_without_clamping_friction[0]
    assert res.ok, res.reason
    F_02, F_04 = _clamping(run_without_clamping_friction)
    assert F_02 == pytest.approx(0.2 * CLAMP_GAIN, rel=0.005)
    assert F_04 == pytest.approx(0.4 * CLAMP_GAIN, rel=0.005)
    assert abs(F_02 - F_S_02) > F_S_02_TOL and abs(F_04 - F_S_04) > F_S_04_TOL


def test_primary_servo_torque_near_zero_while_not_shifting(run):
    T = _hold_torques(run)
    assert max(T.values()) < T_MP_HOLD, T


def test_without_the_worms_friction_the_primary_servo_holds_the_ratio_ring(
        run_without_worm_friction):
    """The control of the test above: without the worm's friction nothing but M_p holds
    the ring torque s z (F_p - F_s) (paper 5.2: T_mp then depends on kappa), and the
    holds at r_g = 2 need well over the tolerance."""
    res = run_without_worm_friction[0]
    assert res.ok, res.reason
    T = _hold_torques(run_without_worm_friction)
    over = [name for name, v in T.items() if v >= T_MP_HOLD]
    assert len(over) >= 3, T
    assert T["settle at 0.4 N m"] > 10 * T_MP_HOLD and T["settle at 90 N m"] > 10 * T_MP_HOLD, T


def test_ratio_held_within_half_a_percent(run):
    """The worm friction holds the ratio with T_mp ~ 0: the true ratio stays within 0.5 %
    of the setpoint over the last second of every hold (the model: 0.45 % at most, at
    90 N m and r_g 2)."""
    _, steps, s = run
    tr, sp = s["/plant/truth"], s["/rig/setpoints"]
    for name in HOLDS:
        a, b = _times(steps, name)
        m = (tr["log_t"] >= b - 1.0) & (tr["log_t"] < b)
        ref = np.interp(tr["log_t"][m], sp["log_t"], sp["r_g"])
        err = np.abs(tr["r_g"][m] / ref - 1.0).max()
        assert err < 0.005, (name, err)


def test_slip_within_a_point_of_the_models_maximum(run):
    """1.44 %; the sequence's own abort threshold (5 %) would let a belt slip three times
    as much."""
    assert _max_slip(run[2]) == pytest.approx(NU_MAX, abs=NU_TOL)


def _mean_F_s(series):
    tr = series["/plant/truth"]
    return float(tr["F_s"][tr["omega_p"] > 100].mean())


def test_slip_control_halves_the_clamping(run, slip_run):
    res, _, s_sl = slip_run
    assert res.ok, res.reason
    F_ol, F_sl = _mean_F_s(run[2]), _mean_F_s(s_sl)
    assert F_sl / F_ol == pytest.approx(F_S_MEAN_RATIO, abs=F_S_MEAN_RATIO_TOL), (F_ol, F_sl)
    assert _max_slip(s_sl) == pytest.approx(NU_MAX_SLIP, abs=NU_TOL)
    assert np.nanmax(s_sl["/rig/setpoints"]["nu"]) == pytest.approx(0.02)   # logged as nu


def test_slip_control_steady_state_within_a_fifth_of_a_point(slip_run):
    """Where the clamping floor (F_s_min) does not bind, i.e. at 90 and 200 N m and at LOW
    after the shift back, the true slip settles within 0.2 %-points of the (per ratio
    limited) reference over the last second of the hold (the model: 0.09 %-points; the
    open-loop run is 0.5 to 1.1 %-points off the same reference). At 20 N m the floor
    holds more clamping than the reference slip needs and nu stays below it, as designed."""
    res, steps, s = slip_run
    assert res.ok, res.reason
    tr, c = s["/plant/truth"], s["/rig/controllers"]
    for name in ("settle at 90 N m", "settle at LOW", "settle at 200 N m"):
        a, b = _times(steps, name)
        m = (tr["log_t"] >= b - 1.0) & (tr["log_t"] < b)
        mc = (c["log_t"] >= b - 1.0) & (c["log_t"] < b)
        assert (c["clamp_mode"][mc] == 1.0).all(), name           # the slip loop, no guard
        ref = np.interp(tr["log_t"][m], c["log_t"], c["nu_ref"])
        err = np.abs(tr["nu"][m] - ref).max()
        assert err < SLIP_HOLD_TOL, (name, err)


# the end of the run (the spin-down's ramp rounded at its corners, round: 0.5 s; the speed
# loop's inertia feed-forward, controllers/speed.py): the model reaches T_d 0.52 N m at
# the ramp's end, omega_p >= -0.004 rad/s, |T_in| 0.53 and |T_ds| 0.85 N m peak (with their
# sensor noise of 0.2 / 0.3 N m)
T_D_AT_REST, OMEGA_P_FLOOR, SHAFT_PEAK = 1.0, -0.1, 2.0


def test_the_spin_down_ends_quietly(run):
    """When the spin-down's ramp ends (its step completes) the driving motor applies no
    torque (|T_d| < 1 N m: the rig is at rest, no braking torque left), the primary shaft
    never turned backwards (omega_p >= -0.1 rad/s from the spin-down's start), and from
    the ramp's end until the clamping is released the shafts carry no ringing torque
    (|T_in|, |T_ds| < 2 N m peak, sensor noise included): read from /rig/commands,
    /plant/truth, /rig/sensors and /rig/events."""
    res, steps, s = run
    events = [(m["t"], m["text"]) for _, _, m in read_log(res.log, topics=("/rig/events",))]
    t_ramp = next(t for t, text in events if "'spin down' completed" in text)
    t_release = next(t for t, text in events if "releasing clamping" in text)
    t_spin = steps["spin down"]
    cmd = [(t_ns * 1e-9, m["T_d"]) for _, t_ns, m in read_log(res.log, topics=("/rig/commands",))]
    T_d_end = next(T for t, T in cmd if t >= t_ramp - 1e-9)
    assert abs(T_d_end) < T_D_AT_REST, T_d_end
    tr = s["/plant/truth"]
    assert tr["omega_p"][tr["log_t"] >= t_spin].min() > OMEGA_P_FLOOR
    sen = s["/rig/sensors"]
    m = (sen["log_t"] >= t_ramp) & (sen["log_t"] <= t_release)
    assert m.sum() >= 10, (t_ramp, t_release)
    peak = max(np.abs(sen["T_in"][m]).max(), np.abs(sen["T_ds"][m]).max())
    assert peak < SHAFT_PEAK, peak
