"""Shifting, slip and slip work of the nonlinear plant, closed loop like the paper's run
(section 5.2: 150 rad/s, 20 N m load, T_ms = 0.2 N m, x_p at 2 mm/s)."""
import pytest

from support.plant import clamp_up

XDOT_P = 0.002          # m/s, the paper's primary sheave speed


def _shift(pl, loop, r_to: float, t_max: float):
    """Ramp the theta_mp reference at the rate of x_p = 2 mm/s (the map is linear, eq 9),
    the secondary servo speed reference from the kinematics; stop at r_to."""
    kin = pl.kin
    loop.theta_rate = -kin.w / kin.c_p * XDOT_P * (1 if r_to > pl.truth["r_g"] else -1)
    t0, samples = pl.t, []
    n = int(round(t_max / pl.h))
    for k in range(n):
        if k % 10 == 0:
            tr = pl.truth
            samples.append(tr)
            if (tr["r_g"] - r_to) * loop.theta_rate >= 0.0:
                break
            loop.omega_ms_ref = kin.shift_rates(tr["r_g"], XDOT_P)[2] * (1 if loop.theta_rate > 0 else -1)
        pl.step(loop.act())
    loop.theta_rate = loop.omega_ms_ref = 0.0
    return pl.t - t0, samples


def test_shift_0p5_to_2_at_2mm_per_s_takes_the_kinematic_time_with_small_slip():
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0)
    kin = pl.kin
    x0, _ = kin.sheaves_for_ratio(0.5)
    x1, _ = kin.sheaves_for_ratio(2.0)
    expect = (x1 - x0) / XDOT_P                     # eqs 11-12: 14.1 mm of x_p, 7.07 s
    assert expect == pytest.approx(7.07, abs=0.05)
    t, samples = _shift(pl, loop, 2.0, 9.0)
    assert t == pytest.approx(expect, rel=0.03)
    rg = [s["r_g"] for s in samples]
    assert all(b >= a - 1e-3 for a, b in zip(rg, rg[1:]))        # monotonic
    assert max(abs(s["nu"]) for s in samples[50:]) < 0.02
    # the clamping force stays at its open-loop level (friction lowers it, section 5.2)
    F_s = [s["F_s"] for s in samples[50:]]
    assert 7e3 < min(F_s) and max(F_s) < 13e3
    # and up in overdrive the primary needs the larger force (kappa > 1)
    assert samples[-1]["F_p"] > samples[-1]["F_s"]


def test_slip_small_at_150_rad_s_20_Nm_10_kN():
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0)
    loop.run(1.0)
    tr = pl.truth
    assert 7e3 < tr["F_s"] < 11e3
    assert 20.0 < tr["T_s"] < 22.0                   # the load plus bearing and viscous losses
    assert 0.0 < tr["nu"] < 0.02
    assert pl.sensors["omega_p"] == pytest.approx(150.0, abs=1.0)


def test_slip_work_grows_under_gross_slip_only():
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0)
    loop.run(0.5)
    w0, t0 = pl.W_slip, pl.t
    loop.run(1.0)
    normal = (pl.W_slip - w0) / (pl.t - t0)          # J/s in micro-slip
    assert 0.0 < normal < 20.0
    pl.gross_slip(0.1)                               # traction down to 10 %: T_s < load
    w0, t0 = pl.W_slip, pl.t
    loop.run(1.0)                                    # the secondary runs down: slip grows
    gross = (pl.W_slip - w0) / (pl.t - t0)
    assert gross > 50.0 * normal
    assert pl.truth["nu"] > 0.05
    assert pl.truth["W_slip"] == pl.W_slip
