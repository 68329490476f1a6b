"""rig/safety/limits.py: reading configs/rig.yaml limits, clamping commands, hard limits."""
import math

import pytest

from plant.config import ConfigError, Section
from rig.safety.limits import Limits


@pytest.fixture(scope="module")
def lim():
    return Limits.from_section(Section.load("configs/rig.yaml").section("limits"))


def test_reads_the_rig_limits(lim):
    assert lim.bands["T_ms"].soft == 0.6 and lim.bands["T_ms"].hard == 0.9
    assert lim.bands["F_s"].hard == 33000 and lim.bands["power"].soft == 81000
    assert (lim.r_g_min, lim.r_g_max) == (0.45, 2.3)


def test_clamp_commands_to_soft_limits(lim):
    cmd = {"T_mp": 5.0, "T_ms": -0.2, "T_d": -300.0, "T_l": 100.0, "r_g": 3.0, "other": 7}
    out, clamped = lim.clamp(cmd)
    assert out == {"T_mp": 3.5, "T_ms": -0.2, "T_d": -250.0, "T_l": 100.0, "r_g": 2.3, "other": 7}
    assert {c.key for c in clamped} == {"T_mp", "T_d", "r_g"}
    assert cmd["T_mp"] == 5.0  # input untouched
    assert "T_mp clamped from 5 to 3.5" in clamped[0].text()


def test_clamp_motor_power_with_measured_speed(lim):
    out, clamped = lim.clamp({"T_d": 250.0, "T_l": -10.0}, {"omega_d": 400.0, "omega_l": 400.0})
    assert out["T_d"] == pytest.approx(81000 / 400) and out["T_l"] == -10.0
    assert [c.key for c in clamped] == ["T_d"] and "power" in clamped[0].text()


def test_hard_and_soft_exceeded(lim):
    meas = {"omega_p": 460.0, "T_ms_act": 1.0, "T_d_act": 250.0, "omega_d": 400.0,
            "T_mp_act": 1.0}
    ex = {(e.name, e.kind) for e in lim.exceeded(meas, {"nu": 0.06, "F_s_est": 20000.0})}
    assert ex == {("T_ms", "hard"), ("omega_p", "soft"), ("nu", "hard"), ("power_d", "hard")}
    assert [e.name for e in lim.hard_violations(meas, {"nu": 0.06})] == ["T_ms", "nu", "power_d"]


def test_slip_only_judged_when_turning(lim):
    assert lim.hard_violations({"omega_p": 2.0}, {"nu": 0.5}) == []
    assert [e.name for e in lim.hard_violations({"omega_p": -50.0}, {"nu": -0.2})] == ["nu"]


def test_nan_estimate_is_a_violation(lim):
    v = lim.hard_violations({}, {"F_s_est": math.nan})
    assert [e.name for e in v] == ["F_s"]


def test_setpoint_errors(lim):
    assert lim.setpoint_error("r_g", 0.4).startswith("r_g = 0.4 outside")
    assert lim.setpoint_error("r_g", 1.0) is None
    assert "soft limit" in lim.setpoint_error("omega_p", 470.0)


@pytest.mark.parametrize("text, msg", [
    ("T_mp: {soft: 3}\n", "missing key 'limits.T_mp.hard'"),
    ("T_mp: {soft: 3, hard: 2}\n", "limits.T_mp.hard: hard limit 2 is below"),
    ("T_mp: {soft: 3, hard: 4, sofft: 1}\n", "unknown key 'limits.T_mp.sofft'"),
])
def test_bad_limits_named(text, msg):
    sec = Section.from_text("limits:\n  " + text.replace("\n", "\n  "), "r.yaml").section("limits")
    with pytest.raises(ConfigError, match=msg.replace(".", r"\.")) as e:
        Limits.from_section(sec)
    assert str(e.value).startswith("r.yaml:2:")


def test_unknown_channel_refused():
    base = Section.load("configs/rig.yaml").data["limits"]
    text = "limits:\n" + "".join(f"  {k}: {dict(v)}\n" for k, v in base.items()) + "  T_x: {soft: 1, hard: 2}\n"
    with pytest.raises(ConfigError, match="unknown key 'limits.T_x'"):
        Limits.from_section(Section.from_text(text, "r.yaml").section("limits"))


def test_nan_command_becomes_zero(lim):
    out, clamped = lim.clamp({"T_d": math.nan, "T_l": math.inf})
    assert out == {"T_d": 0.0, "T_l": 0.0} and {c.key for c in clamped} == {"T_d", "T_l"}
