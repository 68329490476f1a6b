"""Servo amplifiers and inverters (plant/actuators.py): limits, lags, fold-back, bad input."""
import math

import pytest

from plant.actuators import ActuatorParams, Inverter, InverterParams, ServoAmp, ServoParams
from plant.config import ConfigError, Section

H = 1e-3
MP = ServoParams(T_cont=3.5, T_peak=8.75, t_peak=2.0, tau=5.3e-4)
INV = InverterParams(T_max=267.0, omega_max=525.0, P_max=81e3, overspeed_band=10.0, tau=3e-3)


def test_servo_lag_is_exact_first_order_and_mean_is_the_impulse():
    amp = ServoAmp(MP, H)
    means = [amp.step(2.0) for _ in range(5)]
    # exact ZOH response of T' = (T_ref - T)/tau after 5 steps
    assert amp.T_act == pytest.approx(2.0 * (1 - math.exp(-5 * H / MP.tau)), rel=1e-12)
    # the means integrate to the exact impulse int_0^{5h} T dt
    t = 5 * H
    impulse = 2.0 * (t - MP.tau * (1 - math.exp(-t / MP.tau)))
    assert sum(means) * H == pytest.approx(impulse, rel=1e-12)


def test_servo_peak_clamp_then_i2t_foldback_and_release():
    amp = ServoAmp(MP, H)
    amp.step(20.0)
    assert amp.limited and amp.T_limit == MP.T_peak
    for _ in range(1000):
        amp.step(20.0)
    assert amp.T_act == pytest.approx(MP.T_peak, rel=1e-6)
    # the peak allowance (T_peak^2 - T_cont^2) t_peak lasts t_peak at T_peak
    n = 0
    while not amp.foldback and n < 5000:
        amp.step(20.0)
        n += 1
    assert 1.0 + n * H == pytest.approx(MP.t_peak, abs=0.01)
    for _ in range(50):
        amp.step(20.0)
    assert amp.T_act == pytest.approx(MP.T_cont, rel=1e-3)
    # below the continuous rating the allowance comes back and the peak is released
    for _ in range(3000):
        amp.step(0.0)
    assert not amp.foldback and amp.T_limit == MP.T_peak
    assert amp.step(-20.0) < 0 and amp.limited


def test_servo_bad_reference_gives_no_torque():
    amp = ServoAmp(MP, H)
    for bad in (float("nan"), float("inf"), -float("inf"), None):
        assert amp.step(bad) == 0.0
    assert amp.bad_refs == 4 and amp.T_act == 0.0


@pytest.mark.parametrize("omega, T_ref, T_expect", [
    (100.0, 400.0, 267.0),                 # torque limit below base speed
    (-100.0, -400.0, -267.0),
    (400.0, 267.0, 81e3 / 400.0),          # power limit above base speed (303 rad/s)
    (400.0, -267.0, -81e3 / 400.0),        # regenerating: power limited as well
    (520.0, 100.0, 100.0),                 # below omega_max: untouched (P = 52 kW)
    (530.0, 100.0, 50.0),                  # overspeed: accelerating torque tapered
    (540.0, 100.0, 0.0),                   # past the band: none
    (540.0, -100.0, -100.0),               # braking torque is always allowed
    (-540.0, -100.0, 0.0),
])
def test_inverter_limits(omega, T_ref, T_expect):
    inv = Inverter(INV, H)
    assert inv.limit(T_ref, omega) == pytest.approx(T_expect)
    assert abs(inv.limit(T_ref, omega) * omega) <= INV.P_max * (1 + 1e-12)


def test_inverter_lag_and_power_never_exceeded_in_steps():
    inv = Inverter(INV, H)
    for _ in range(30):
        inv.step(300.0, 450.0)
    assert inv.limited
    assert inv.T_act == pytest.approx(81e3 / 450.0 * (1 - math.exp(-30 * H / INV.tau)), rel=1e-9)
    assert inv.T_act * 450.0 <= INV.P_max
    before = inv.T_act
    assert inv.step(float("nan"), 0.0) < before and inv.bad_refs == 1   # decays towards 0


YAML = """
servo_mp:
  T_cont: {value: 3.5, unit: N m, source: paper}
  T_peak: {value: 8.75, unit: N m, source: estimate}
  t_peak: {value: 2.0, unit: s, source: estimate}
  tau:    {value: 5.3e-4, unit: s, source: estimate}
servo_ms:
  T_cont: {value: 0.6, unit: N m, source: paper}
  T_peak: {value: 1.8, unit: N m, source: estimate}
  t_peak: {value: 2.0, unit: s, source: estimate}
  tau:    {value: 4.0e-4, unit: s, source: estimate}
inverter_d: &inv
  T_max: {value: 267, unit: N m, source: paper}
  omega_max: {value: 525, unit: rad/s, source: paper}
  P_max: {value: 81000, unit: W, source: paper}
  overspeed_band: {value: 10, unit: rad/s, source: estimate}
  tau: {value: 0.003, unit: s, source: estimate}
inverter_l: *inv
"""


def test_params_from_section_and_errors():
    p = ActuatorParams.from_section(Section.from_text(YAML, "a.yaml"))
    assert p.ms.T_cont == 0.6 and p.l.P_max == 81e3 and p.d.omega_base == pytest.approx(303.37, abs=0.01)
    bad = YAML.replace("T_peak: {value: 1.8", "T_peak: {value: 0.3")
    with pytest.raises(ConfigError, match=r"a.yaml:\d+: servo_ms.T_peak: T_peak must be >= T_cont"):
        ActuatorParams.from_section(Section.from_text(bad, "a.yaml"))
    bad = YAML.replace("P_max: {value: 81000, unit: W", "P_max: {value: 81, unit: kW")
    with pytest.raises(ConfigError, match="expected unit 'W'"):
        ActuatorParams.from_section(Section.from_text(bad, "a.yaml"))
