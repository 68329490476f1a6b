"""Edge cases of the discrete PID and the small filters (controllers/pid.py, filters.py)."""
import math

import pytest

from controllers.filters import LowPass, Notch, RateLimiter
from controllers.pid import PID, PIDGains

DT = 1e-3


def first_order_plant(u, y, tau=0.05, k=1.0):
    """y' = (k u - y)/tau, explicit step (tau >> DT)."""
    return y + DT * (k * u - y) / tau


def test_pi_step_response_reaches_setpoint_without_steady_error():
    pid = PID(PIDGains(kp=2.0, ki=40.0, u_min=-10, u_max=10), DT)
    y = 0.0
    for _ in range(3000):
        u = pid.update(1.0, y)
        y = first_order_plant(u, y)
    assert abs(y - 1.0) < 1e-4
    assert abs(pid.i - 1.0) < 1e-3          # the integrator carries the whole output


def test_proportional_only_is_exact():
    pid = PID(PIDGains(kp=3.0), DT)
    assert pid.update(2.0, 0.5) == pytest.approx(4.5)
    assert pid.internals is not None
    out = {}
    pid.internals("x_", out)
    assert out == {"x_e": 1.5, "x_p": 4.5, "x_i": 0.0, "x_d": 0.0, "x_u": 4.5, "x_sat": 0.0}


@pytest.mark.parametrize("mode", ["conditional", "back_calculation"])
def test_windup_bounded_after_long_saturation(mode):
    """After 10 s against the limit, the output leaves it within 50 ms of the error
    changing sign (a wound-up integrator would hold it there for seconds)."""
    pid = PID(PIDGains(kp=0.5, ki=20.0, u_min=-1.0, u_max=1.0, anti_windup=mode), DT)
    for _ in range(10000):                       # error +5 for 10 s: output at +1
        u = pid.update(5.0, 0.0)
    assert u == 1.0 and pid.saturated
    assert pid.i <= 1.0 + 1e-9                   # no stored excess
    steps = 0
    while pid.update(-1.0, 0.0) >= 1.0:          # error now -1
        steps += 1
        assert steps < 50
    # and a naive integrator would have needed about 10 s * 5 / 1 = 50 s
    assert pid.u < 1.0


def test_without_anti_windup_the_same_case_would_stick():
    """Control for the test above: an unlimited integrator has i = 20*5*10 = 1000."""
    pid = PID(PIDGains(kp=0.5, ki=20.0), DT)
    for _ in range(10000):
        pid.update(5.0, 0.0)
    assert pid.i == pytest.approx(1000.0, rel=1e-6)


def test_conditional_integration_keeps_integrating_out_of_saturation():
    pid = PID(PIDGains(kp=0.0, ki=10.0, u_min=-1.0, u_max=1.0), DT)
    for _ in range(500):
        pid.update(1.0, 0.0)                     # ramp to the limit and stop there
    assert pid.u == 1.0 and pid.i == pytest.approx(1.0, abs=0.011)
    u1 = pid.update(-1.0, 0.0)                   # error reversed: integrates down at once
    assert u1 < 1.0


def test_bumpless_enable_continues_from_actuator_value():
    pid = PID(PIDGains(kp=4.0, ki=10.0, kd=0.1, tau_d=0.01, u_min=-5, u_max=5), DT)
    pid.reset(u0=2.3, y=0.7, r=1.0)              # actuator currently at 2.3
    u = pid.update(1.0, 0.7)
    # one step later the output moved only by ki*dt*e = 10*1e-3*0.3
    assert u == pytest.approx(2.3 + 10 * DT * 0.3, abs=1e-12)


def test_manual_to_auto_is_bumpless():
    pid = PID(PIDGains(kp=2.0, ki=5.0, u_min=-10, u_max=10), DT)
    pid.set_manual(3.0)
    for _ in range(100):
        assert pid.update(1.0, 0.2) == 3.0
    pid.set_auto()
    u = pid.update(1.0, 0.2)
    assert abs(u - 3.0) < 5.0 * DT * 0.8 + 1e-12


def test_gain_change_is_bumpless():
    pid = PID(PIDGains(kp=2.0, ki=5.0, kd=0.05, tau_d=0.01, u_min=-10, u_max=10), DT)
    ys = [0.3 * math.sin(k * DT * 5) for k in range(400)]
    us = [pid.update(1.0, y) for y in ys[:200]]
    step_before = max(abs(b - a) for a, b in zip(us[-20:], us[-19:]))
    before = pid.u
    pid.set_gains(PIDGains(kp=8.0, ki=1.0, kd=0.2, tau_d=0.01, u_min=-10, u_max=10))
    assert pid.p + pid.i + pid.d == pytest.approx(before, abs=1e-12)
    u = pid.update(1.0, ys[200])                # the signal goes on: no jump at the switch
    assert abs(u - before) < 5 * step_before + 1e-4
    # a plain gain swap (integrator kept) would jump by (8-2)*e:
    assert abs(6.0 * pid.e) > 1.0 > 100 * step_before


def test_derivative_filter_first_order_response():
    """D on measurement of a unit ramp: d -> -kd with time constant tau_d."""
    kd, tau = 0.5, 0.02
    pid = PID(PIDGains(kd=kd, tau_d=tau), DT)
    pid.update(0.0, 0.0)
    out = [pid.update(0.0, k * DT) for k in range(1, 201)]   # y = t
    # after one tau, 1 - exp(-1) of the final value (backward Euler: within 3 %)
    k_tau = int(tau / DT)
    assert out[k_tau - 1] == pytest.approx(-kd * (1 - math.exp(-1)), rel=0.03)
    assert out[-1] == pytest.approx(-kd, rel=1e-3)


def test_derivative_on_measurement_has_no_setpoint_kick():
    pid = PID(PIDGains(kp=0.0, kd=1.0, tau_d=0.0, d_on_measurement=True), DT)
    pid.update(0.0, 0.0)
    assert pid.update(1.0, 0.0) == 0.0
    pid_e = PID(PIDGains(kp=0.0, kd=1.0, tau_d=0.0, d_on_measurement=False), DT)
    pid_e.update(0.0, 0.0)
    assert pid_e.update(1.0, 0.0) == pytest.approx(1.0 / DT)


def test_derivative_from_measured_rate():
    pid = PID(PIDGains(kd=2.0), DT)
    assert pid.update(0.0, 0.0, rate_ref=3.0, rate_meas=1.0) == pytest.approx(4.0)


def test_output_rate_limit():
    pid = PID(PIDGains(kp=100.0, u_min=-10, u_max=10, rate_max=50.0), DT)
    us = [pid.update(1.0, 0.0) for _ in range(300)]
    assert us[0] == pytest.approx(0.05)
    assert max(b - a for a, b in zip(us, us[1:])) <= 50.0 * DT + 1e-12
    assert us[-1] == 10.0
    # reaches the limit in 10 / 50 = 0.2 s
    assert us.index(10.0) == pytest.approx(199, abs=1)


def test_limits_can_move_per_call():
    pid = PID(PIDGains(kp=1.0, u_min=0.0, u_max=5.0), DT)
    assert pid.update(3.0, 0.0) == 3.0
    pid.set_limits(0.0, 2.0)
    assert pid.update(3.0, 0.0) == 2.0 and pid.saturated


def test_track_external_limit_prevents_windup():
    pid = PID(PIDGains(kp=0.0, ki=10.0), DT)
    for _ in range(1000):
        pid.update(1.0, 0.0)
        pid.track(min(pid.u, 0.5))               # downstream clamp at 0.5
    assert pid.i == pytest.approx(0.5, abs=1e-12)   # not 10 * 1 s = 10


def test_bad_gains_refused():
    with pytest.raises(ValueError):
        PIDGains(anti_windup="none")
    with pytest.raises(ValueError):
        PIDGains(u_min=1, u_max=0)
    with pytest.raises(ValueError):
        PID(PIDGains(), 0.0)


def test_rate_limiter_asymmetric():
    rl = RateLimiter(rise=10.0, fall=1.0, dt=DT, y0=0.0)
    for _ in range(100):
        rl.update(1.0)
    assert rl.y == pytest.approx(1.0)
    for _ in range(100):
        rl.update(0.0)
    assert rl.y == pytest.approx(0.9) and rl.limited


def test_lowpass_exact_step():
    lp = LowPass(tau=0.01, dt=DT)
    for _ in range(10):
        lp.update(1.0)
    assert lp.y == pytest.approx(1 - math.exp(-1), rel=1e-12)


def test_notch_rejects_its_frequency_and_passes_dc():
    f0 = 6.9
    n = Notch(f0, q=1.0, dt=DT)
    n.reset(0.0)
    amp_in, tail = 1.0, []
    for k in range(6000):
        y = n.update(amp_in * math.sin(2 * math.pi * f0 * k * DT))
        if k > 4000:
            tail.append(abs(y))
    assert max(tail) < 0.01
    n.reset(2.0)
    assert n.update(2.0) == pytest.approx(2.0)
    off = Notch(0.0, q=1.0, dt=DT)
    assert off.update(1.23) == 1.23
