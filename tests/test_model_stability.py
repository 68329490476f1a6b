"""Fixed-step integration of the nonlinear plant at the rig's steps (issue 2, item 9):
no blow-up at 0.5, 1 and 2 ms through clamping from a slack belt, load steps and a
shift, and 1 ms agreeing with a 0.25 ms reference; drives' limits seen in the plant."""
import math

import pytest

from plant import stepkernel as sk
from plant.model import Actuation, Plant
from support.plant import PARAMS, clamp_up


def _scenario(dt, seconds=10.0, every=0.1):
    """Clamp up from a slack belt with the load already on, then load steps 20 -> 90 ->
    20 N m and a stretch of shift up and back; samples of truth every ``every`` s."""
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0, dt=dt, ramp=0.2)
    out = [pl.truth]
    kin = pl.kin
    plan = [(1.0, 20.0, 0.0), (1.5, 90.0, 0.0), (1.5, 20.0, 1.0), (1.5, 20.0, -1.0),
            (seconds - 6.5, 20.0, 0.0)]
    for length, load, shift in plan:
        loop.T_load = load
        loop.theta_rate = -kin.w / kin.c_p * 0.002 * shift
        n = int(round(length / every))
        for _ in range(n):
            r_g = pl.truth["r_g"]
            loop.omega_ms_ref = kin.shift_rates(r_g, 0.002 * shift)[2] if shift else 0.0
            loop.run(every)
            out.append(pl.truth)
    return pl, out


@pytest.mark.parametrize("dt", [0.5e-3, 1e-3, 2e-3])
def test_no_blow_up_over_10_s_with_load_steps(dt):
    pl, out = _scenario(dt)
    for tr in out:
        assert all(math.isfinite(x) for x in tr.values() if isinstance(x, float))
    late = out[10:]
    assert max(abs(t["nu"]) for t in late) < 0.03
    assert min(t["F_s"] for t in late) > 6e3 and max(t["F_s"] for t in late) < 14e3
    assert abs(pl.sensors["omega_p"] - 150.0) < 3.0


@pytest.mark.slow
def test_1ms_agrees_with_a_quarter_ms_reference():
    _, ref = _scenario(0.25e-3, seconds=6.5, every=0.25)
    _, got = _scenario(1e-3, seconds=6.5, every=0.25)
    for a, b in zip(ref[4:], got[4:]):
        assert b["F_s"] == pytest.approx(a["F_s"], rel=0.03)
        assert b["F_p"] == pytest.approx(a["F_p"], rel=0.03)
        assert b["r_g"] == pytest.approx(a["r_g"], rel=0.005)
        assert b["omega_s"] == pytest.approx(a["omega_s"], rel=0.01)
        assert b["T_s"] == pytest.approx(a["T_s"], rel=0.05, abs=1.0)


def test_servo_torque_is_clamped_at_the_amplifier_peak():
    pl, loop = clamp_up(T_ms=0.2)
    for _ in range(20):
        a = loop.act()
        pl.step(Actuation(T_mp=100.0, T_ms=a.T_ms, T_d=a.T_d, T_l=a.T_l))
    assert pl.sensors["T_mp_act"] == pytest.approx(pl.amp_mp.p.T_peak, rel=1e-3)
    assert pl.amp_mp.limited


def test_inverter_power_limit_and_overspeed_in_the_plant():
    pl = Plant(PARAMS, r_g=1.0, omega_p=450.0)
    for _ in range(30):
        pl.step(Actuation(T_d=267.0))
    s = pl.sensors
    assert s["T_d_act"] <= 81e3 / 450.0 * 1.001 and s["T_d_act"] > 150.0
    # free primary side (belt unclamped): full torque would pass 525 rad/s quickly
    pl = Plant(PARAMS, r_g=1.0, omega_p=515.0)
    top = 0.0
    for _ in range(500):
        pl.step(Actuation(T_d=100.0))
        top = max(top, pl.sensors["omega_d"])
    assert 525.0 < top < 537.0


def test_bad_commands_give_no_torque_and_no_crash():
    pl = Plant(PARAMS, r_g=1.0, omega_p=100.0)
    for _ in range(10):
        pl.step(Actuation(T_mp=float("nan"), T_ms=float("inf"), T_d=None, T_l=-float("inf")))
    s = pl.sensors
    assert s["T_mp_act"] == 0.0 and s["T_ms_act"] == 0.0 and s["T_d_act"] == 0.0
    assert all(math.isfinite(x) for x in s.values())


def _macro_slip(dt):
    """r_g = 1, 50 N m load; clamping ramped down from 0.2 to 0.05 N m into macro slip
    (slip over 20 %) and back up: the variator's kinks (saturated compression, the D/R
    boundary) are crossed both ways."""
    pl, loop = clamp_up(T_ms=0.2, T_load=0.0, dt=dt, r_g=1.0)
    plan = [(0.5, lambda t: 0.2, lambda t: min(50.0, 100.0 * t)),
            (2.0, lambda t: 0.2 - 0.075 * t, lambda t: 50.0),
            (1.0, lambda t: 0.05 + 0.15 * t, lambda t: 50.0),
            (1.0, lambda t: 0.2, lambda t: 50.0)]
    n10 = int(round(0.01 / dt))
    dL, k, jump, nu_max = None, 0, 0.0, 0.0
    for length, T_ms, T_load in plan:
        t0 = pl.t
        for _ in range(int(round(length / dt))):
            loop.T_ms, loop.T_load = T_ms(pl.t - t0), T_load(pl.t - t0)
            pl.step(loop.act())
            k += 1
            if k % n10 == 0:
                tr = pl.truth
                if dL is not None:
                    jump = max(jump, abs(tr["dL"] - dL))
                dL, nu_max = tr["dL"], max(nu_max, abs(tr["nu"]))
    return pl.truth, jump, nu_max


def test_through_macro_slip_and_back_at_1_and_2_ms():
    ref, jump_ref, nu_ref = _macro_slip(0.25e-3)
    assert nu_ref > 0.15                      # it did slip macroscopically
    for dt in (1e-3, 2e-3):
        tr, jump, nu_max = _macro_slip(dt)
        assert nu_max == pytest.approx(nu_ref, rel=0.05)
        assert jump < 2.0 * jump_ref + 5e-6   # no jump of the belt elongation (m per 10 ms)
        assert tr["F_s"] == pytest.approx(ref["F_s"], rel=0.02)
        assert tr["nu"] == pytest.approx(ref["nu"], rel=0.05)


def _clamp_under_drive(dt: float, friction: bool = True):
    """Drive torque on a belt that is being clamped up while it slips, the primary servo
    unpowered (T_mp = 0: nothing but the worm holds the ratio) - the belt goes slack
    and taut within a step while the secondary sheave is pushed in."""
    pl = Plant(PARAMS, dt=dt, r_g=0.5, omega_p=150.0, friction=friction)
    n = int(round(0.3 / dt))
    nu_max = 0.0
    for k in range(n):
        t = (k + 1) * dt
        pl.step(Actuation(T_mp=0.0, T_ms=min(0.2, t), T_d=20.0, T_l=-10.0))
        if t > 0.1:
            nu_max = max(nu_max, abs(pl.truth["nu"]))
    return pl.truth, nu_max


@pytest.mark.parametrize("friction", [True, False])
def test_slack_taut_belt_under_drive_torque_stays_bounded_at_1ms(friction):
    """Newton on the slack/taut kink cycled between the sides at 1 ms (F_s 0, 100 kN, 0,
    ... until the geometry broke); relaxed corrections converge: the 1 ms run ends
    where a 0.1 ms run does."""
    tr, nu_max = _clamp_under_drive(1e-3, friction)
    ref, _ = _clamp_under_drive(1e-4, friction)
    assert tr["F_s"] == pytest.approx(ref["F_s"], rel=0.03)
    assert tr["r_g"] == pytest.approx(ref["r_g"], abs=2e-3)
    assert nu_max < 0.05


def test_a_state_that_is_no_longer_finite_is_a_plant_error():
    """A numerical failure is one clear PlantError, not a LAPACK or math error."""
    from plant.model import PlantError
    pl = Plant(PARAMS, r_g=1.0, omega_p=100.0)
    pl.step(Actuation())
    pl._buf[3] = math.nan                 # x_p
    with pytest.raises(PlantError, match="no longer finite"):
        pl.step(Actuation())


def _overloaded_belt(dt: float):
    """Clamped at T_ms = 0.16 N m (~8 kN), the ratio held by a PD on M_p, then a load
    beyond the belt's grip at low speed: gross slip near standstill and through its
    sign change, where the falling traction curve (dnu/domega ~ 1/omega_p) is faster
    than a 1 ms step."""
    pl = Plant(PARAMS, dt=dt, r_g=0.766, omega_p=50.0)
    th0 = pl.sensors["theta_mp"]
    segs = ((0.0, 0.0), (15.0, -122.7), (52.0, 49.7), (84.9, -113.6))
    nu = []
    for k in range(int(round(1.0 / dt))):
        s = pl.sensors
        T_mp = max(-3.5, min(3.5, 5.0 * (th0 - s["theta_mp"]) - 0.05 * s["omega_mp"]))
        T_d, T_l = segs[min(3, int(k * dt / 0.25))]
        pl.step(Actuation(T_mp=T_mp, T_ms=0.1607, T_d=T_d, T_l=T_l))
        nu.append(pl.truth["nu"])
    return pl, nu


def test_gross_slip_near_standstill_is_done_again_in_substeps_at_1ms():
    """Newton cannot converge there at 1 ms (taken as it stands, the step blows up: speeds
    of 10^4 rad/s, then NaN); such a step is done again as 4 steps of 0.25 ms, and the run
    ends where a 0.25 ms run does."""
    pl, nu = _overloaded_belt(1e-3)
    ref, nu_ref = _overloaded_belt(2.5e-4)
    assert pl.n_substepped > 0
    # per quantity, about 3x what the 1 ms run differs by (omega_p 0.29 %, omega_s 0.06 %,
    # F_s 0.92 %, nu 0.14 %, r_g 2e-5: the ratio is held by the PD in both runs)
    tol = {"omega_p": dict(rel=0.01), "omega_s": dict(rel=0.01), "F_s": dict(rel=0.03),
           "nu": dict(rel=0.005), "r_g": dict(abs=1e-4)}
    for key, t in tol.items():
        assert pl.truth[key] == pytest.approx(ref.truth[key], **t), key
    assert max(abs(x) for x in nu) < 3.0      # the reference peaks near 1 (the blow-up: 10^2)


@pytest.mark.parametrize("T_mp, stop", [(1.5, 2.5), (-1.5, 0.4)])
def test_open_loop_servo_torque_runs_the_ratio_into_its_end_stop(T_mp, stop):
    """The sheaves' stroke ends on stops (configs/plant/empact.yaml stops:): an open-loop
    primary torque shifts until the stop, the belt stays clamped, nothing breaks."""
    pl = Plant(PARAMS, r_g=1.0, omega_p=100.0)
    seen = []
    for k in range(3000):
        pl.step(Actuation(T_mp=T_mp if k > 300 else 0.0, T_ms=0.2, T_d=5.0, T_l=-3.0))
        seen.append(pl.truth["r_g"])
    assert pl.truth["r_g"] == pytest.approx(stop, rel=0.01)
    assert 0.39 * 0.97 < min(seen) and max(seen) < 2.5 * 1.05
    assert pl.truth["F_s"] > 5e3 and abs(pl.truth["nu"]) < 0.01


def test_violent_open_loop_scenarios_all_complete_at_1ms():
    """100 seeded scenarios of 1 s (start r_g 0.5-2.2 at 0-300 rad/s; four 0.25 s segments
    of open-loop servo torques up to the M_p peak, clamping 0-0.6 N m, drive and load
    torques up to +-267 N m): belts that slip grossly and chatter between slack and taut
    near standstill. 3 of them ended in a PlantError when a dt/4 sub-step whose Newton
    iteration did not converge was taken as it stood; such a sub-step is now done again
    as 4 steps of dt/16, and every scenario completes with a finite state, the sheaves on
    their stroke. (A slack belt's geometric r_g may read beyond 2.5 there: the secondary
    has travel beyond the ratio range, params.Stops.)"""
    import random
    rng = random.Random(2)
    deepest = 0
    for _ in range(100):
        pl = Plant(PARAMS, r_g=rng.uniform(0.5, 2.2), omega_p=rng.uniform(0.0, 300.0))
        segs = [Actuation(rng.uniform(-3.5, 3.5), rng.uniform(0.0, 0.6),
                          rng.uniform(-267.0, 267.0), rng.uniform(-267.0, 267.0))
                for _ in range(4)]
        for k in range(1000):
            pl.step(segs[k // 250])
        tr, KC = pl.truth, pl._KC
        # the sheaves stay on their stroke (the stops hold them to within 0.5 mm)
        assert KC[sk.K_XP_LO] - 5e-4 < tr["x_p"] < KC[sk.K_XP_HI] + 5e-4
        assert KC[sk.K_XS_LO] - 5e-4 < tr["x_s"] < KC[sk.K_XS_HI] + 5e-4
        assert all(math.isfinite(v) for v in pl.sensors.values())
        assert abs(tr["omega_p"]) < 2000.0 and abs(tr["omega_s"]) < 2000.0
        deepest += pl._fine.n_substepped
    assert deepest > 0          # the dt/16 level was needed somewhere
