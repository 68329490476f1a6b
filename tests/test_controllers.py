"""Controllers on synthetic inputs: ratio reference, clamping, slip logic, estimates,
speed and load loops, the composite, the gains file."""
import math

import pytest

from controllers.clamping import GUARD, HANDBACK, OPEN_LOOP, SLIP, ClampingController
from controllers.estimate import Estimator, clamp_for_torque
from controllers.gains import Gains, load_gains
from controllers.ratio import RatioController, RatioReference, RatioTrim
from controllers.rig_controllers import INTERNAL_KEYS, RigControllers
from controllers.speed import LoadController, SpeedController
from plant import traction
from plant.config import ConfigError
from plant.kinematics import Kinematics
from support.controllers import gains, plant_params, setpoints, still_meas

DT = 1e-3


@pytest.fixture(scope="module")
def kin():
    return Kinematics(plant_params())


# -- ratio reference -------------------------------------------------------------------
def run_ref(ref, r_sp, rate, t_max=20.0):
    n = 0
    xdots = []
    while ref.r_g_ref != r_sp:
        ref.update(r_sp, rate)
        xdots.append(ref.x_p_dot_ref)
        n += 1
        assert n < t_max / DT
    return n * DT, xdots


@pytest.mark.parametrize("r0,r1", [(0.5, 2.0), (2.0, 0.5)])
def test_ratio_ramp_time_at_2mm_per_s(kin, r0, r1):
    """The paper's shift 0.5 -> 2.0 at 2 mm/s sheave speed takes |dx_p| / 2 mm/s."""
    x0, x1 = kin.sheaves_for_ratio(r0)[0], kin.sheaves_for_ratio(r1)[0]
    expected = abs(x1 - x0) / 0.002
    assert expected == pytest.approx(7.066, abs=0.01)          # 14.1 mm of stroke
    ref = RatioReference(kin, DT, shift_rate_max=0.01, r_g0=r0)
    t, xdots = run_ref(ref, r1, 0.002)
    assert t == pytest.approx(expected, abs=5 * DT)
    # the sheave moves at 2 mm/s all the way (explicit rate at the current ratio)
    assert max(abs(v) for v in xdots[:-1]) == pytest.approx(0.002, rel=2e-3)
    assert min(abs(v) for v in xdots[:-1]) == pytest.approx(0.002, rel=2e-3)
    assert ref.r_g_ref == r1
    assert ref.theta_mp_ref == pytest.approx(kin.servo_angles_for_ratio(r1)[0], abs=1e-12)


def test_ratio_reference_servo_rates_match_angles(kin):
    """omega_mp_ref is the rate of theta_mp_ref; omega_ms_ref the rate of the secondary
    servo angle the geometry asks for (within the 0.001-of-ratio derivative refresh)."""
    ref = RatioReference(kin, DT, 0.01, r_g0=0.6)
    prev_mp = ref.theta_mp_ref
    prev_ms = kin.servo_angles_for_ratio(0.6)[1]
    for _ in range(2000):
        ref.update(2.0, 0.002)
        th_ms = kin.servo_angles_for_ratio(ref.r_g_ref)[1]
        assert ref.omega_mp_ref == pytest.approx((ref.theta_mp_ref - prev_mp) / DT, rel=1e-9)
        assert ref.omega_ms_ref == pytest.approx((th_ms - prev_ms) / DT, rel=1e-2, abs=0.05)
        prev_mp, prev_ms = ref.theta_mp_ref, th_ms
    # at 2 mm/s the primary servo turns at 2 mm/s / (s z / i_w) = 31.4 rad/s
    assert abs(ref.omega_mp_ref) == pytest.approx(0.002 / (kin.s * kin.z / kin.i_w), rel=1e-3)


def test_shift_rate_cap_and_hold(kin):
    ref = RatioReference(kin, DT, shift_rate_max=0.004, r_g0=1.0)
    ref.update(2.0, 1.0)                           # 1 m/s asked: capped at 4 mm/s
    assert abs(ref.x_p_dot_ref) == pytest.approx(0.004, rel=1e-9)
    r = ref.r_g_ref
    ref.update(2.0, 0.0)                           # no rate: hold
    assert ref.r_g_ref == r and ref.r_g_dot_ref == 0.0
    ref.update(float("nan"), 0.002)                # a bad setpoint is ignored: the last
    assert ref.r_g_ref > r                         # one (2.0) still holds
    ref.update(1.0, 0.01)
    ref.update(50.0, 0.01)                         # beyond the geometry: ignored, no crash
    assert ref.r_g_dot_ref < 0 and math.isfinite(ref.r_g_ref)


# -- estimates -------------------------------------------------------------------------
def test_estimator_formulas(kin):
    p = plant_params()
    est = Estimator(kin, p)
    # worm and chain compliance at their servo: 1/k_worm and 64^2/k_chain [rad/(N m)]
    assert est.c_mp == pytest.approx(1.0 / p.stiffness.k_worm, rel=1e-12)
    assert est.c_ms == pytest.approx(kin.n_ms ** 2 / p.stiffness.k_chain, rel=1e-12)
    m = still_meas(r_g=1.7, omega_p=200.0, nu=0.02, T_ms=0.3, T_ds=320.0, T_lm=80.0,
                   T_in=95.0, T_mp_act=1.5, kin=kin)
    m["theta_mp"] += est.c_mp * 1.5            # the servos stand beyond the rigid angles
    m["theta_ms"] += est.c_ms * 0.3            # by the spring deflections
    est.update(m)
    assert est.r_g == pytest.approx(1.7, abs=1e-10)
    # the rigid angles alone would read the ratio off (here by 0.9 %)
    assert abs(est.ratio(m["theta_mp"], m["theta_ms"]) / 1.7 - 1) > 0.005
    # theta_mp alone (no secondary angle): the rigid, belt-unstretched inverse
    assert est.ratio(m["theta_mp"], None, 1.5) == pytest.approx(1.7, abs=1e-10)
    # eq 18 at 200 rad/s, regularisation (omega_eps/omega_p)^2/2 relative
    assert est.nu == pytest.approx(0.02, rel=1e-4)
    assert est.F_s == pytest.approx(0.3 * 64 / (kin.s * kin.z), rel=1e-12)
    assert est.F_s == pytest.approx(15080, rel=1e-3)       # about 50 kN/Nm
    assert est.T_s == pytest.approx(320.0 / p.driveline.final_drive_ratio)
    assert est.T_s_lm == pytest.approx(80.0 * p.driveline.fixed_gear_ratio
                                       / p.driveline.final_drive_ratio)
    assert est.T_p == 95.0
    d = est.as_dict()
    assert {"r_g", "nu", "F_s_est"} <= set(d)


def test_slip_estimate_regularised_at_standstill(kin):
    est = Estimator(kin, plant_params())
    est.update(still_meas(r_g=1.0, omega_p=0.0, omega_s=0.3, kin=kin))
    assert math.isfinite(est.nu) and abs(est.nu) < 0.2
    est.update(still_meas(r_g=1.0, omega_p=0.0, omega_s=0.0, kin=kin))
    assert est.nu == 0.0


def test_estimator_holds_ratio_on_bad_encoder(kin):
    est = Estimator(kin, plant_params())
    est.update(still_meas(r_g=1.3, kin=kin))
    good = est.r_g
    assert est.valid and good == pytest.approx(1.3, rel=2e-3)
    est.update(still_meas(r_g=1.3, theta_mp=1e6, kin=kin))
    assert not est.valid and est.r_g == good


def test_clamp_for_torque_inverts_eq16():
    p = plant_params()
    kin = Kinematics(p)
    R_s = kin.radii_for_ratio(1.1)[1]
    mu_max = traction.mu_peak(1.1, p.traction)
    F = clamp_for_torque(100.0, mu_max, R_s, p.geometry.beta)
    # at the peak of the MED curve this force transmits exactly 100 Nm (eq 16)
    nu_peak = p.traction.curves[1].nu_max
    T_s = traction.belt_torque(nu_peak, 1.1, F, R_s, p.geometry.beta, p.traction)[0]
    assert T_s == pytest.approx(100.0, rel=1e-9)


# -- ratio hold mode and trim bands -----------------------------------------------------
def test_ratio_hold_decays_T_mp_slowly_and_re_engages(kin):
    """Reference at rest and position within hold_band: T_mp decays to 0 with hold_tau
    (the worm friction holds); a moving reference or an error beyond hold_exit re-engages
    the PID without a bump."""
    g = gains().ratio
    assert g.hold_band > 0.0 and g.hold_exit >= g.hold_band
    rc = RatioController(g, DT)
    rc.reset(T_mp_act=2.0, theta_mp=10.0, theta_mp_ref=10.0)
    out = [rc.update(10.0, 0.0, 10.0, 0.0) for _ in range(int(round(g.hold_delay / DT)) + 1)]
    assert rc.holding
    T0 = out[-1]
    out = [rc.update(10.0, 0.0, 10.0, 0.0) for _ in range(int(round(g.hold_tau / DT)))]
    assert out[-1] == pytest.approx(T0 * math.exp(-1.0), rel=0.01)   # slowly: tau, no drop
    assert max(abs(b - a) for a, b in zip(out, out[1:])) < 2.0 * DT / g.hold_tau * 1.01
    for _ in range(int(round(5 * g.hold_tau / DT))):
        T = rc.update(10.0, 0.0, 10.0, 0.0)
    assert abs(T) < 0.02
    # the motor angle unwinding the worm spring (within hold_exit) keeps the hold
    T = rc.update(10.0, 0.0, 10.0 - 0.9 * g.hold_exit, 0.0)
    assert rc.holding and abs(T) < 0.02
    # the reference moves: the PID takes over from the present output, no bump
    T1 = rc.update(10.001, 0.0, 10.0 - 0.9 * g.hold_exit, 0.0)
    assert not rc.holding and abs(T1 - T) < 0.01
    # an error beyond hold_exit re-engages too
    rc.reset(0.0, 10.0, 10.0)
    for _ in range(int(round(g.hold_delay / DT)) + 2):
        rc.update(10.0, 0.0, 10.0, 0.0)
    assert rc.holding
    rc.update(10.0, 0.0, 10.0 - 1.01 * g.hold_exit, 0.0)
    assert not rc.holding


def test_ratio_hold_off_when_hold_band_is_zero():
    from dataclasses import replace
    g = replace(gains().ratio, hold_band=0.0)
    rc = RatioController(g, DT)
    rc.reset(T_mp_act=1.0, theta_mp=0.0, theta_mp_ref=0.0)
    for _ in range(3000):
        T = rc.update(0.0, 0.0, 0.0, 0.0)
    assert not rc.holding and T == pytest.approx(1.0)      # the integrator keeps its torque


def test_ratio_trim_hysteresis_bands():
    """After a shift the trim runs into band_in, then rests until band_out is exceeded."""
    tr = RatioTrim(rate=2.0, trim_max=0.1, dt=DT, band_in=0.001, band_out=0.005,
                   rate_shift=1.0)
    dth = 60.0
    th = tr.update(2.0, 1.97, dth, at_rest=False, valid=True)   # shifting: rate_shift
    assert th == pytest.approx(1.0 * DT * 0.03 * dth)
    th0 = tr.update(2.0, 1.97, dth, True, True)
    assert th0 - th == pytest.approx(2.0 * DT * 0.03 * dth)    # at rest: rate
    assert tr.update(2.0, 2.0 * (1 - 0.0009), dth, True, True) == th0   # inside band_in
    assert not tr.active
    assert tr.update(2.0, 2.0 * (1 - 0.004), dth, True, True) == th0    # inside band_out
    th1 = tr.update(2.0, 2.0 * (1 - 0.006), dth, True, True)           # outside: runs
    assert tr.active and th1 > th0
    th2 = tr.update(2.0, 2.0 * (1 - 0.004), dth, True, True)           # until band_in
    assert tr.active and th2 > th1
    tr.update(2.0, 2.0, dth, True, False)                               # invalid: frozen
    assert tr.theta == th2
    # band_in = band_out = 0, no rate_shift: the trim of old, always on at rest only
    old = RatioTrim(rate=2.0, trim_max=0.1, dt=DT)
    assert old.update(2.0, 1.97, dth, False, True) == 0.0
    assert old.update(2.0, 2.0 * (1 - 1e-6), dth, True, True) > 0.0


NEW_KEYS = ("trim_band_in:", "trim_band_out:", "trim_rate_shift:", "hold_band:", "hold_exit:",
            "hold_delay:", "hold_tau:", "T_fric_ramp:", "ramp_eps:", "nu_band:", "t_pred:",
            "tau_dnu:")


def test_ratio_gains_bands_checked_and_defaulted():
    text = load_gains().source_text
    for key in ("trim_band_in", "trim_band_out", "trim_rate_shift", "hold_band",
                "hold_exit", "hold_delay", "hold_tau"):
        assert f"  {key}:" in text
    bare = "\n".join(l for l in text.splitlines()
                     if not l.strip().startswith(NEW_KEYS))
    g = Gains.from_text(bare, "old.yaml")       # a log's gains from before these keys
    assert g.ratio.hold_band == 0.0 and g.ratio.trim_band_out == 0.0
    assert g.ratio.trim_rate_shift == 0.0
    assert g.clamping.T_fric_ramp == 0.0
    assert g.slip.nu_band == 0.0 and g.slip.t_pred == 0.0
    bad = text.replace("  hold_exit: 4.0", "  hold_exit: 0.1")
    with pytest.raises(ConfigError, match="ratio.hold_exit"):
        Gains.from_text(bad, "c.yaml")


# -- clamping and slip -----------------------------------------------------------------
def make_clamp(kin, **slip_changes):
    g = gains()
    sg = g.slip
    if slip_changes:
        from dataclasses import replace
        sg = replace(sg, **slip_changes)
    c = ClampingController(g.clamping, sg, kin, plant_params(), DT)
    c.reset(0.2)
    return c


def clamp_step(c, nu=0.01, mode="slip", omega_p=150.0, T_sp=0.2, nu_ref=0.02, T_load=50.0,
               omega_ms_ref=0.0, omega_ms=0.0, r_g=1.0):
    return c.update(T_sp, mode, nu_ref, omega_ms_ref, omega_ms, nu, omega_p, r_g,
                    T_load, T_load)


def test_open_loop_follows_setpoint_with_rate_limits(kin):
    c = make_clamp(kin)
    g = gains().clamping
    out = [clamp_step(c, mode="open_loop", T_sp=0.4) for _ in range(30)]
    # while the base torque ramps (faster than ramp_eps) the friction ff pushes along
    assert g.rise > g.ramp_eps and g.fall > g.ramp_eps
    assert out[0] == pytest.approx(0.2 + g.rise * DT + g.T_fric_ramp)
    assert out[-1] == pytest.approx(0.4)                 # 0.2 Nm in 10 ms, then no ff
    out = [clamp_step(c, mode="open_loop", T_sp=0.2) for _ in range(50)]
    assert out[-1] == pytest.approx(0.4 - 50 * g.fall * DT - g.T_fric_ramp)  # falls slower
    assert c.mode == OPEN_LOOP


def test_ramp_friction_ff_is_linear_below_ramp_eps_and_nothing_at_rest(kin):
    from dataclasses import replace
    g = replace(gains().clamping, T_fric_ramp=0.03, ramp_eps=0.05)
    c = ClampingController(g, gains().slip, kin, plant_params(), DT)
    c.reset(0.2)
    rate = g.ramp_eps / 2                                # N m/s
    out = [clamp_step(c, mode="open_loop", T_sp=0.2 + rate * DT * (k + 1))
           for k in range(100)]
    assert out[-1] == pytest.approx(0.2 + 100 * rate * DT + g.T_fric_ramp / 2, rel=1e-6)
    held = [clamp_step(c, mode="open_loop", T_sp=0.2 + 100 * rate * DT) for _ in range(3)]
    assert held[-1] == pytest.approx(0.2 + 100 * rate * DT, rel=1e-12)   # no static offset


def test_velocity_feedback_sign_and_friction_ff(kin):
    """M_s lagging its reference gets more torque in the reference's direction."""
    g = gains().clamping
    c = make_clamp(kin)
    base = clamp_step(c, mode="open_loop")
    lag = clamp_step(c, mode="open_loop", omega_ms_ref=20.0, omega_ms=10.0)
    assert lag - base == pytest.approx(g.K_v * 10.0 + g.T_fric, rel=1e-9)
    lead = clamp_step(c, mode="open_loop", omega_ms_ref=-20.0, omega_ms=-10.0)
    assert lead - base == pytest.approx(-g.K_v * 10.0 - g.T_fric, rel=1e-9)
    half = clamp_step(c, mode="open_loop", omega_ms_ref=g.fric_eps / 2, omega_ms=g.fric_eps / 2)
    assert half - base == pytest.approx(g.T_fric / 2, rel=1e-9)   # no chatter at zero


def test_velocity_feedback_cannot_unclamp_on_a_servo_jump(kin):
    """M_s jumping forward at rest (a stick-slip release) takes away at most
    K_v * fb_margin, not K_v times the jump speed."""
    g = gains().clamping
    c = make_clamp(kin)
    base = clamp_step(c, mode="open_loop")
    jump = clamp_step(c, mode="open_loop", omega_ms=25.0)
    assert jump - base == pytest.approx(-g.K_v * g.fb_margin, rel=1e-9)
    assert g.K_v * 25.0 > 5 * g.K_v * g.fb_margin       # what the unbounded term would take
    # while shifting the bound moves with the reference speed
    shift = clamp_step(c, mode="open_loop", omega_ms_ref=-30.0, omega_ms=0.0)
    assert shift - base == pytest.approx(-g.K_v * 30.0 - g.T_fric, rel=1e-9)
    # and M_s opening (negative speed) at rest gets more torque, unbounded
    back = clamp_step(c, mode="open_loop", omega_ms=-25.0)
    assert back - base == pytest.approx(g.K_v * 25.0, rel=1e-9)


def test_slip_entry_is_bumpless_and_lowers_clamping(kin):
    c = make_clamp(kin)
    sg = gains().slip
    for _ in range(10):
        clamp_step(c, mode="open_loop", T_sp=0.2)
    out = [clamp_step(c, nu=0.005, nu_ref=0.02, T_load=20.0) for _ in range(3000)]
    assert c.mode == SLIP
    assert abs(out[0] - 0.2) <= sg.fall * DT + 1e-12
    steps = [b - a for a, b in zip(out, out[1:])]
    assert min(steps) >= -sg.fall * DT - 1e-12           # never faster than the fall rate
    # slip below its reference: clamping goes down to the floor and stays there
    floor = sg.F_s_min / kin.clamp_gain
    assert out[-1] < 0.2
    assert min(out) >= floor - 1e-12


def test_slip_floor_holds_with_no_load(kin):
    c = make_clamp(kin)
    sg = gains().slip
    for _ in range(5000):
        T = clamp_step(c, nu=0.0, T_load=0.0)
    assert T == pytest.approx(sg.F_s_min / kin.clamp_gain, rel=1e-9)
    assert c.slip.T_base == pytest.approx(sg.F_s_min / kin.clamp_gain)


def test_slip_pi_direction_and_windup_bound(kin):
    """Too much slip raises T_ms; after a long stay at the floor it comes off within a
    bounded time once the slip exceeds its reference."""
    c = make_clamp(kin, t_pred=0.0)          # the PI alone (a slip step would trip the guard)
    for _ in range(20000):                   # 20 s below the reference: at the floor
        clamp_step(c, nu=0.0, T_load=40.0)
    low = clamp_step(c, nu=0.0, T_load=40.0)
    t = 0
    while clamp_step(c, nu=0.03, T_load=40.0) <= low + 0.01:
        t += 1
        assert t < 500        # within 0.5 s: the 1 Hz integral rate (a wound-up PI: many s)
    # and keeps rising while the slip stays high
    before = c.T_ms
    for _ in range(200):
        clamp_step(c, nu=0.03, T_load=40.0)
    assert c.T_ms > before


def test_slip_feed_forward_value(kin):
    """T_base = sf F_s(T_s) / clamp_gain with F_s from eq 16 at mu_max."""
    p = plant_params()
    sg = gains().slip
    c = make_clamp(kin, tau_T=0.0)
    clamp_step(c, nu=0.02, T_load=100.0, r_g=1.1)
    R_s = kin.radii_for_ratio(1.1)[1]
    F = 100.0 * math.cos(p.geometry.beta) / (2 * traction.mu_peak(1.1, p.traction) * R_s)
    assert c.slip.T_ff == pytest.approx(sg.safety_factor * F / kin.clamp_gain, rel=1e-9)


def test_gross_slip_guard_clamps_up_at_once_and_releases(kin):
    sg = gains().slip
    c = make_clamp(kin)
    for _ in range(3000):
        clamp_step(c, nu=0.01, T_load=20.0)
    low = c.T_ms
    assert c.mode == SLIP and low < 0.2
    T = clamp_step(c, nu=sg.nu_gross + 0.005, T_load=20.0)       # gross slip
    assert c.mode == GUARD
    assert T >= 0.2 - 1e-12                                       # open-loop value, now
    assert T >= c.slip.T_base * (1 + sg.u_max) - 1e-12
    # holds while the slip stays between release and gross
    for _ in range(2000):
        assert clamp_step(c, nu=0.03, T_load=20.0) == T
    # released after hold_time below nu_release, then continues without a jump
    n_hold = int(round(sg.hold_time / DT))
    for _ in range(n_hold - 1):
        assert clamp_step(c, nu=0.01, T_load=20.0) == T
    out = [clamp_step(c, nu=0.01, T_load=20.0) for _ in range(5)]
    assert c.mode == SLIP
    assert abs(out[0] - T) <= sg.fall * DT + 1e-12


def test_guard_fires_early_on_a_fast_slip_rise(kin):
    """The slip running up at 30 %/s from its reference trips the guard t_pred before it
    reaches nu_gross; a slow rise does not."""
    sg = gains().slip
    assert sg.t_pred > 0.0
    c = make_clamp(kin)
    for _ in range(3000):
        clamp_step(c, nu=0.015, nu_ref=0.015, T_load=20.0)
    nu, k = 0.015, 0
    while c.mode != GUARD:
        nu += 0.30 * DT
        clamp_step(c, nu=nu, nu_ref=0.015, T_load=20.0)
        k += 1
        assert k < 1000
    assert nu < sg.nu_gross - 0.005            # at least 0.5 %-points early
    slow = make_clamp(kin)
    nu = 0.015
    for _ in range(3000):
        clamp_step(slow, nu=0.015, nu_ref=0.015, T_load=20.0)
    while nu < sg.nu_gross - 0.002:
        nu += 0.01 * DT                        # 1 %/s: the PI's business
        clamp_step(slow, nu=nu, nu_ref=0.015, T_load=20.0)
    assert slow.mode == SLIP


def test_slip_deadband_rests_the_integrator(kin):
    sg = gains().slip
    assert sg.nu_band > 0.0
    c = make_clamp(kin)
    for _ in range(3000):
        clamp_step(c, nu=0.015, nu_ref=0.015, T_load=50.0)
    i0 = c.slip.pid.i
    for _ in range(1000):
        clamp_step(c, nu=0.015 - 0.9 * sg.nu_band, nu_ref=0.015, T_load=50.0)
    assert c.slip.pid.i == i0
    clamp_step(c, nu=0.015 - 2 * sg.nu_band, nu_ref=0.015, T_load=50.0)
    assert c.slip.pid.i < i0


def test_slip_hands_back_below_minimum_speed(kin):
    sg = gains().slip
    c = make_clamp(kin)
    for _ in range(2000):
        clamp_step(c, nu=0.005, T_load=10.0)
    assert c.mode == SLIP and c.T_ms < 0.2
    w_low = sg.omega_p_min - 1.0
    for _ in range(100):
        T = clamp_step(c, nu=0.0, omega_p=w_low)
    assert c.mode == HANDBACK
    assert T == pytest.approx(0.2)                    # back at the open-loop value (rises fast)
    # hysteresis: just above omega_p_min it stays handed back, above min + hyst it takes over
    clamp_step(c, nu=0.0, omega_p=sg.omega_p_min + 0.5 * sg.omega_p_hyst)
    assert c.mode == HANDBACK
    T0 = c.T_ms
    T1 = clamp_step(c, nu=0.0, omega_p=sg.omega_p_min + 1.5 * sg.omega_p_hyst)
    assert c.mode == SLIP and abs(T1 - T0) <= sg.fall * DT + 1e-12
    # reverse running counts by magnitude
    clamp_step(c, nu=0.0, omega_p=-(sg.omega_p_min + 1.0))
    assert c.mode == SLIP


def test_unknown_clamp_mode_is_open_loop_and_nu_ref_is_clamped(kin):
    c = make_clamp(kin)
    clamp_step(c, mode="bogus")
    assert c.mode == OPEN_LOOP
    clamp_step(c, nu_ref=float("nan"))
    assert c.nu_ref == 0.0


@pytest.mark.parametrize("r_g", [0.5, 1.0, 2.0])
def test_slip_reference_limited_to_stable_side_of_the_maximum(kin, r_g):
    """An excessive reference is cut where mu/mu' reaches g_max (rising part of the
    traction curve), below the slip of the maximum; the scheduling g is mu/mu' there."""
    p = plant_params()
    sg = gains().slip
    c = make_clamp(kin)
    clamp_step(c, nu_ref=0.5, r_g=r_g)
    lim = c.nu_ref
    assert 0.005 < lim <= sg.nu_ref_max
    m, d = traction.mu_and_slope(lim, r_g, p.traction)
    if lim < sg.nu_ref_max:
        assert m / d == pytest.approx(sg.g_max, rel=0.05)      # table interpolation
    assert d > 0                                                # still rising
    clamp_step(c, nu_ref=0.01, r_g=r_g)
    m, d = traction.mu_and_slope(0.01, r_g, p.traction)
    assert c.nu_ref == 0.01 and c.slip.gs == pytest.approx(m / d, rel=1e-12)


@pytest.mark.parametrize("d_nu", [-0.001, 0.001])
def test_slip_loop_scheduling_gives_the_same_crossover(kin, d_nu):
    """The integral rate of the correction per slip error is 2 pi f_c / g (up_factor
    times that while the slip is too high): the loop gain g * rate is the same at LOW
    and OD."""
    sg = gains().slip
    rates = []
    for r_g in (0.5, 2.0):
        c = make_clamp(kin, kp_rel=0.0, notch_hz=0.0, tau_nu=0.0, tau_T=0.0, nu_band=0.0)
        for _ in range(500):                                # settle, no rate limit active
            clamp_step(c, nu=0.01, nu_ref=0.01, r_g=r_g, T_load=100.0)
        assert not c.base.limited
        i0 = c.slip.pid.i
        clamp_step(c, nu=0.01 + d_nu, nu_ref=0.01, r_g=r_g, T_load=100.0)
        rate = (c.slip.pid.i - i0) / DT / d_nu              # du/dt per unit slip error
        rates.append(rate * c.slip.gs)
    expected = 2 * math.pi * sg.crossover_hz * (sg.up_factor if d_nu > 0 else 1.0)
    assert rates[0] == pytest.approx(expected, rel=1e-9)
    assert rates[1] == pytest.approx(rates[0], rel=1e-9)


# -- speed and load --------------------------------------------------------------------
def test_load_ramp_and_gear_ratio():
    p = plant_params()
    lg = gains().load
    lc = LoadController(lg, p.driveline.load_ratio, DT)
    lc.reset(0.0)
    out = [lc.update(90.0) for _ in range(1000)]
    n = next(i for i, x in enumerate(out) if x == out[-1])
    assert (n + 1) * DT == pytest.approx(90.0 / lg.T_load_rate, abs=2 * DT)
    # power balance: T_l omega_l = -T_load omega_s with omega_l = load_ratio omega_s
    assert out[-1] == pytest.approx(-90.0 / p.driveline.load_ratio)


def test_speed_pi_holds_speed_through_load_step():
    """Rigid primary inertia J: J w' = T_d - r_g T_load. A 20 -> 90 Nm load step at
    r_g = 2 (180 Nm at the primary) moves the speed by less than 2 rad/s."""
    g = gains()
    J, r_g = 0.5, 2.0
    sc = SpeedController(g.speed, DT)
    lc = LoadController(g.load, 1.0, DT)
    w = 150.0
    lc.reset(-20.0)
    sc.reset(r_g * 20.0, w, r_g, 20.0)
    dev = 0.0
    for k in range(4000):
        lc.update(20.0 if k < 500 else 90.0)
        T_d = sc.update(150.0, w, r_g, lc.T_load)
        w += DT * (T_d - r_g * lc.T_load * 1.05) / J      # 5 % more than the ff knows
        dev = max(dev, abs(w - 150.0))
    assert dev < 2.0
    assert abs(w - 150.0) < 0.05


def test_speed_loop_p_on_motor_speed_i_on_primary_speed():
    """The proportional part acts on omega_d (collocated with T_d), the integral on
    omega_p: a converter-spring twist (omega_d != omega_p) is damped at once, the
    primary shaft speed is what the integral holds."""
    g = gains().speed
    sc = SpeedController(g, DT)
    sc.reset(0.0, 150.0, 1.0, 0.0, omega_d=150.0)
    T = sc.update(150.0, 150.0, 1.0, 0.0, omega_d=150.5)     # motor ahead by 0.5 rad/s
    assert T == pytest.approx(-g.kp * 0.5, rel=1e-9)         # (within the rate limit)
    assert sc.pid.i == 0.0                                    # primary speed is right
    sc.reset(0.0, 150.0, 1.0, 0.0, omega_d=150.0)
    T = sc.update(150.0, 149.0, 1.0, 0.0, omega_d=150.0)     # primary behind by 1 rad/s
    assert T == pytest.approx(g.ki * DT * 1.0, rel=1e-9)     # integral only


def test_speed_pi_torque_limit_and_windup():
    g = gains()
    sc = SpeedController(g.speed, DT)
    sc.reset(0.0, 0.0, 1.0, 0.0)
    J, w = 0.3, 0.0
    T = []
    for _ in range(8000):
        T_d = sc.update(300.0, w, 1.0, 0.0)
        w += DT * T_d / J
        T.append(T_d)
    assert max(abs(x) for x in T) <= g.speed.T_d_max + 1e-9
    assert abs(w - 300.0) < 2.0                        # the ramp (50 rad/s^2) is followed
    assert max(T) < g.speed.T_d_max                    # at 50 rad/s^2 J = 15 Nm: no saturation



def _spin_down(speed_gains, J, rounded):
    """A rigid driveline of inertia J [kg m^2] at r_g = 1 spun down 150 -> 0 rad/s by a
    sequence's ramp at 30 rad/s^2 (its corners rounded over ``rounded`` s, the ramp that
    much longer: rig.sequence.model.ramp_fraction), then 1 s at rest: the ramp's length
    [s] and (omega, T_d) per step."""
    from rig.sequence.model import ramp_fraction
    sc = SpeedController(speed_gains, DT, inertia=(J, 0.0))
    w = 150.0
    sc.reset(0.0, w, 1.0, 0.0)
    D = 5.0 + rounded
    out = []
    for k in range(int(round((D + 1.0) / DT))):
        sp = 150.0 * (1.0 - ramp_fraction((k + 1) * DT, D, rounded))
        T_d = sc.update(sp, w, 1.0, 0.0)
        w += DT * T_d / J
        out.append((w, T_d))
    return D, out


def test_speed_ramp_ends_at_rest_without_overshoot_or_leftover_torque():
    """The inertia feed-forward (controllers/speed.py) with a rounded ramp: the spin-down
    ends at rest with no torque at the ramp's end, and the speed never runs through zero.
    The controls: a linear ramp still brakes at J a = 10.8 N m when it ends (physics);
    without the feed-forward the integrator carries that torque past the end and the
    speed runs through zero."""
    from dataclasses import replace
    g = gains().speed
    assert g.accel_ff == 1.0                                  # the shipped configuration
    J = 0.36                                                  # the rig at r_g 0.5
    D, quiet = _spin_down(g, J, 0.5)
    end = int(round(D / DT)) - 1                              # the ramp's last cycle
    assert min(w for w, _ in quiet) > -0.05
    assert abs(quiet[end][1]) < 0.5 and max(abs(T) for _, T in quiet[end:]) < 0.5
    D, linear = _spin_down(g, J, 0.0)
    assert abs(linear[int(round(D / DT)) - 2][1]) > 10.0      # J a until the last cycle
    D, bare = _spin_down(replace(g, accel_ff=0.0), J, 0.5)
    assert min(w for w, _ in bare) < -0.3


# -- composite ---------------------------------------------------------------------------
def test_rig_controllers_bumpless_start_and_internals(kin):
    rc = RigControllers(gains(), plant_params(), DT)
    m = still_meas(r_g=0.5, T_ms=0.2, T_mp_act=0.3, T_d_act=10.0, T_l_act=-20.0, kin=kin)
    rc.reset(m)
    # setpoints at what the rig holds (the estimate corrects the angles for the spring
    # deflections, so it is not exactly 0.5 here)
    cmd, it = rc.update(m, setpoints(r_g=rc.est.r_g, T_load=20.0, T_ms=0.2))
    assert set(cmd) == {"T_mp", "T_ms", "T_d", "T_l"}
    assert cmd["T_mp"] == pytest.approx(0.3, abs=1e-6)
    assert cmd["T_ms"] == pytest.approx(0.2, abs=1e-9)
    assert cmd["T_d"] == pytest.approx(10.0, abs=0.05)
    assert cmd["T_l"] == pytest.approx(-20.0, abs=1e-9)
    assert tuple(it) == INTERNAL_KEYS
    assert all(isinstance(v, float) for v in it.values())


def test_rig_controllers_deterministic(kin):
    def run():
        rc = RigControllers(gains(), plant_params(), DT)
        m = still_meas(r_g=0.5, kin=kin)
        out = []
        for k in range(1500):
            m["omega_p"] = 150.0 + math.sin(k * 0.01)
            sp = setpoints(r_g=2.0, clamp_mode="slip" if k > 500 else "open_loop")
            out.append(rc.update(m, sp))
        return out
    assert run() == run()


def test_rig_controllers_shift_references(kin):
    rc = RigControllers(gains(), plant_params(), DT)
    m = still_meas(r_g=0.5, kin=kin)
    rc.reset(m)
    for _ in range(100):
        cmd, it = rc.update(m, setpoints(r_g=2.0))
    assert it["r_g_ref"] > 0.5 and it["x_p_dot_ref"] == pytest.approx(0.002, rel=2e-3)
    assert it["omega_mp_ref"] > 0 and cmd["T_mp"] > 0     # theta_mp > 0 shifts up
    assert it["omega_ms_ref"] == pytest.approx(
        kin.dtheta_ms_dr(it["r_g_ref"]) * it["r_g_dot_ref"], rel=1e-2)


# -- gains file --------------------------------------------------------------------------
def test_gains_file_loads_and_keeps_text():
    g = load_gains()
    assert g.ratio.T_mp_max == 3.5 and g.clamping.T_ms_max == 0.6
    assert "slip:" in g.source_text


def test_gains_unknown_key_and_bad_value_named():
    text = load_gains().source_text
    bad = text.replace("  K_v: 0.003", "  K_vv: 0.003")
    with pytest.raises(ConfigError) as e:
        Gains.from_text(bad, "c.yaml")
    assert "clamping" in str(e.value) and "c.yaml:" in str(e.value)
    bad = text.replace("  T_mp_max: 3.5", "  T_mp_max: -3.5")
    with pytest.raises(ConfigError) as e:
        Gains.from_text(bad, "c.yaml")
    assert "ratio.T_mp_max" in str(e.value)
    line = text.splitlines().index(next(l for l in text.splitlines() if "T_mp_max" in l)) + 1
    assert f"c.yaml:{line}:" in str(e.value)
    bad = text.replace("torque_source: max", "torque_source: guess")
    with pytest.raises(ConfigError, match="slip.torque_source"):
        Gains.from_text(bad, "c.yaml")
    bad = text.replace("nu_gross: 0.035", "nu_gross: 0.01")
    with pytest.raises(ConfigError, match="nu_ref_max"):
        Gains.from_text(bad, "c.yaml")
    with pytest.raises(ConfigError, match="file not found"):
        load_gains("/nonexistent/controllers.yaml")
