"""The paper's validation run (section 5.2) on the simulated rig: what Figures 8 and 9 show.

One lockstep run of configs/sequences/paper_validation.yaml, then the figures the paper
reports, each read from the log over the step of the sequence where the paper states it:
r_g 0.5 -> 2.0 -> 0.5 at 2 mm/s sheave speed; F_s about 10 kN at T_ms = 0.2 N m and about
18 kN, not 20, at 0.4 N m (actuation friction); T_mp near 0 N m while not shifting
(friction holds the worm); nu under 5 %.
"""
import re

import numpy as np
import pytest

from rig.commands.plot import load_series
from rig.log import read_log
from rig.session import Session

SEQ = "configs/sequences/paper_validation.yaml"
STEP = re.compile(r"step (\d+)/(\d+) '(.+)' started")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    log = tmp_path_factory.mktemp("pv") / "pv.mcap"
    res = Session(SEQ, fast=True, log=log).run()
    steps = {}
    for topic, t_ns, m in read_log(log, topics=("/rig/events",)):
        hit = STEP.search(m["text"])
        if hit:
            steps[hit.group(3)] = m["t"]
    series = load_series(str(log), topics=("/plant/truth", "/rig/sensors", "/rig/setpoints"),
                         fields={"/rig/setpoints": {"r_g"}})
    return res, steps, series


def _times(steps, name):
    names = list(steps)
    i = names.index(name)
    return steps[name], steps[names[i + 1]] if i + 1 < len(names) else None


def test_run_completes(run):
    res, steps, _ = run
    assert res.ok, res.reason
    assert {"shift up", "clamp 0.4", "settle at 0.4 N m", "shift down"} <= set(steps)


def test_ratio_and_sheave_speed(run):
    _, steps, s = run
    tr = s["/plant/truth"]
    assert tr["r_g"].max() == pytest.approx(2.0, abs=0.03)
    a, b = _times(steps, "shift up")
    t, x_p = tr["log_t"], tr["x_p"]
    m = (t > a + 0.5) & (t < b - 0.5)
    speed = np.polyfit(t[m], x_p[m], 1)[0]
    assert speed == pytest.approx(0.002, rel=0.05)     # the commanded 2 mm/s
    assert tr["r_g"][-1] == pytest.approx(0.5, abs=0.02)


def _steady(s, steps, name, key, topic="/plant/truth", last=1.0):
    a, b = _times(steps, name)
    d = s[topic]
    m = (d["log_t"] >= b - last) & (d["log_t"] < b)
    return float(np.median(d[key][m]))


def test_clamping_force_10kN_then_18_not_20(run):
    _, steps, s = run
    F_02 = _steady(s, steps, "settle", "F_s")
    F_04 = _steady(s, steps, "settle at 0.4 N m", "F_s")
    assert 9.0e3 < F_02 < 11.0e3
    assert 16.5e3 < F_04 < 19.5e3        # friction takes its share: about 18 kN, not 20


def test_primary_servo_torque_near_zero_while_not_shifting(run):
    _, steps, s = run
    for name in ("settle", "settle at 0.4 N m", "settle at 90 N m", "settle at LOW"):
        T = abs(_steady(s, steps, name, "T_mp_act", topic="/rig/sensors"))
        assert T < 0.3, (name, T)


HOLDS = ("settle", "settle at 0.4 N m", "settle at 90 N m", "settle at LOW",
         "settle at 200 N m")


def test_ratio_held_within_half_a_percent(run):
    """The worm friction holds the ratio with T_mp ~ 0: the true ratio stays within 0.5 %
    of the setpoint over the last second of every hold."""
    _, steps, s = run
    tr, sp = s["/plant/truth"], s["/rig/setpoints"]
    for name in HOLDS:
        a, b = _times(steps, name)
        m = (tr["log_t"] >= b - 1.0) & (tr["log_t"] < b)
        ref = np.interp(tr["log_t"][m], sp["log_t"], sp["r_g"])
        err = np.abs(tr["r_g"][m] / ref - 1.0).max()
        assert err < 0.005, (name, err)


def test_slip_under_5_percent(run):
    _, _, s = run
    tr = s["/plant/truth"]
    assert np.abs(tr["nu"][tr["omega_p"] > 20]).max() < 0.05


@pytest.fixture(scope="module")
def slip_run(tmp_path_factory):
    log = tmp_path_factory.mktemp("pvs") / "pvs.mcap"
    res = Session("configs/sequences/paper_validation_slip.yaml", fast=True, log=log).run()
    steps = {}
    for topic, t_ns, m in read_log(log, topics=("/rig/events",)):
        hit = STEP.search(m["text"])
        if hit:
            steps[hit.group(3)] = m["t"]
    return res, load_series(str(log), topics=("/plant/truth", "/rig/setpoints",
                                              "/rig/controllers"),
                            fields={"/rig/controllers": {"nu_ref", "clamp_mode"}}), steps


def _mean_F_s(series):
    tr = series["/plant/truth"]
    return float(tr["F_s"][tr["omega_p"] > 100].mean())


def test_slip_control_lowers_clamping_by_30_percent(run, slip_run):
    res, s_sl, _ = slip_run
    assert res.ok, res.reason
    F_ol, F_sl = _mean_F_s(run[2]), _mean_F_s(s_sl)
    assert F_sl < 0.7 * F_ol, (F_ol, F_sl)
    tr = s_sl["/plant/truth"]
    assert np.abs(tr["nu"][tr["omega_p"] > 20]).max() < 0.05
    assert np.nanmax(s_sl["/rig/setpoints"]["nu"]) == pytest.approx(0.02)   # logged as nu


def test_slip_control_steady_state_within_half_a_point(slip_run):
    """Where the clamping floor (F_s_min) does not bind, i.e. at 90 and 200 N m and at LOW
    after the shift back, the true slip settles within 0.5 %-points of the (per ratio
    limited) reference over the last second of the hold. At 20 N m the floor holds more
    clamping than the reference slip needs and nu stays below it, as designed."""
    res, s, steps = slip_run
    assert res.ok, res.reason
    tr, c = s["/plant/truth"], s["/rig/controllers"]
    for name in ("settle at 90 N m", "settle at LOW", "settle at 200 N m"):
        a, b = _times(steps, name)
        m = (tr["log_t"] >= b - 1.0) & (tr["log_t"] < b)
        mc = (c["log_t"] >= b - 1.0) & (c["log_t"] < b)
        assert (c["clamp_mode"][mc] == 1.0).all(), name           # the slip loop, no guard
        ref = np.interp(tr["log_t"][m], c["log_t"], c["nu_ref"])
        err = np.abs(tr["nu"][m] - ref).max()
        assert err < 0.005, (name, err)
