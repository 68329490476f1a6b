"""Clamping force model of section 4 (eqs 24-31): the zero-torque band spring, the
regimes and their boundaries, the arc approximation (Figure 7), derivatives, robustness."""
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import brentq

from plant.kinematics import Kinematics
from plant.params import load_params
from plant.traction import mu_peak
from plant.variator import (VariatorModel, arc_exact, clamping_forces, elongation_for_F_s,
                            solve_arc)

P = load_params()
KIN = Kinematics(P)
VM = VariatorModel(P)
G = P.geometry
TT = 2 * math.tan(G.beta)


def radii(r_g):
    return KIN.radii_for_ratio(r_g)


def wraps(R_p, R_s):
    phi = math.asin((R_p - R_s) / G.a)
    return math.pi + 2 * phi, math.pi - 2 * phi


def model(**changes):
    m = VariatorModel(P)
    for k, v in changes.items():
        setattr(m, k, v)
    return m


@pytest.mark.parametrize("r_g", [0.4, 0.5, 0.8, 1.0, 1.3, 2.0, 2.5])
def test_zero_torque_standstill_is_the_band_spring(r_g):
    """T_p = 0, omega_p = 0: S_0 = S_1 = EA dL / L0, F = phi S / (2 tan beta), and the
    stiffness is the linear model's belt spring (EA/L0 on dL, eq 12)."""
    R_p, R_s = radii(r_g)
    phi_p, phi_s = wraps(R_p, R_s)
    for dL in (1e-5, 1.5e-4, 4e-4):
        s = clamping_forces(R_p, R_s, dL, 0.0, 0.0, VM)
        S = P.variator.EA * dL / G.L0
        assert s.S_0 == pytest.approx(S, rel=1e-12) and s.S_1 == pytest.approx(S, rel=1e-12)
        assert s.Q_0 == 0.0 and s.phi_1 == 0.0 and s.phi_2 == 0.0
        assert s.F_p == pytest.approx(phi_p * S / TT, rel=1e-12)
        assert s.F_s == pytest.approx(phi_s * S / TT, rel=1e-12)
        assert s.dF_p_ddL == pytest.approx(phi_p * P.variator.EA / (G.L0 * TT), rel=1e-12)
        assert s.dF_s_ddL == pytest.approx(phi_s * P.variator.EA / (G.L0 * TT), rel=1e-12)


def test_friction_free_clamping_figure():
    """r_g = 1, F_s = 10 kN at standstill: S = F_s 2 tan(beta) / pi = 1237 N, dL = 0.136 mm."""
    R_p, R_s = radii(1.0)
    dL = elongation_for_F_s(R_p, R_s, 10e3, 0.0, 0.0, VM)
    s = clamping_forces(R_p, R_s, dL, 0.0, 0.0, VM)
    assert s.F_s == pytest.approx(10e3, rel=1e-9) and s.F_p == pytest.approx(10e3, rel=1e-9)
    assert s.S_0 == pytest.approx(1237.5, abs=0.5)
    assert dL == pytest.approx(0.1364e-3, rel=2e-3)


def kappa_table():
    out = {}
    for r_g in (0.5, 1.0, 2.0):
        R_p, R_s = radii(r_g)
        for T_p in (0.0, 50.0, 100.0):
            dL = elongation_for_F_s(R_p, R_s, 10e3, T_p, 150.0, VM)
            out[r_g, T_p] = clamping_forces(R_p, R_s, dL, T_p, 150.0, VM)
    return out


def test_kappa_under_torque():
    """kappa = F_p/F_s at F_s = 10 kN, omega_p = 150 rad/s: rises with torque from its
    zero-torque value in every ratio (the primary needs more force to hold the ratio under
    torque, more still to upshift); it falls again as the active arcs approach the wraps."""
    t = kappa_table()
    for r_g in (0.5, 1.0, 2.0):
        k0, k50, k100 = (t[r_g, T].F_p / t[r_g, T].F_s for T in (0.0, 50.0, 100.0))
        assert k0 < k50
        if r_g >= 1.0:
            assert k50 > 1.2 and k100 > 1.2
        assert t[r_g, 50.0].regime[1] == "D"
    assert t[1.0, 0.0].F_p / t[1.0, 0.0].F_s == pytest.approx(1.0, abs=1e-9)
    assert t[1.0, 100.0].F_p / t[1.0, 100.0].F_s > 1.2
    assert t[2.0, 0.0].F_p / t[2.0, 0.0].F_s > 1.3          # phi_p > phi_s in overdrive
    assert t[0.5, 0.0].F_p / t[0.5, 0.0].F_s < 0.75
    # 100 N m at r_g = 0.5 is beyond the grip at 10 kN (eq 16: about 67 N m): full arc
    R_p, _ = radii(0.5)
    assert t[0.5, 100.0].phi_1 == pytest.approx(wraps(R_p, radii(0.5)[1])[0])


def _sweep(values, make):
    states = [make(v) for v in values]
    Fp = np.array([s.F_p for s in states])
    Fs = np.array([s.F_s for s in states])
    return states, np.max(np.abs(np.diff(Fp)) / Fp[1:]), np.max(np.abs(np.diff(Fs)) / Fs[1:])


@pytest.mark.parametrize("T_p,omega_p", [(0.0, 150.0), (40.0, 150.0), (-30.0, 150.0),
                                         (60.0, 0.0), (80.0, 400.0)])
def test_continuous_across_ratio_one(T_p, omega_p):
    rgs = np.linspace(0.9, 1.1, 2001)
    R = [radii(r) for r in rgs]
    states, jp, js = _sweep(range(len(rgs)),
                            lambda i: clamping_forces(R[i][0], R[i][1], 2.2e-4, T_p, omega_p, VM))
    assert {s.regime[0] for s in states} == {"U", "O"}
    assert jp < 5e-3 and js < 5e-3


@pytest.mark.parametrize("r_g", [0.6, 1.8])
def test_continuous_across_driving_reversed(r_g):
    R_p, R_s = radii(r_g)
    s0 = clamping_forces(R_p, R_s, 2.2e-4, 0.0, 150.0, VM)
    # the boundary: T_p = (S_B - S_A)(R_p + delta_R); sweep +-20 N m around it
    T_b = (s0.S_1 - s0.S_0) * (R_p + P.variator.delta_R) * (1 if r_g < 1 else -1)
    Ts = np.linspace(T_b - 20, T_b + 20, 2001)
    states, jp, js = _sweep(Ts, lambda T: clamping_forces(R_p, R_s, 2.2e-4, T, 150.0, VM))
    assert {s.regime[1] for s in states} == {"D", "R"}
    assert jp < 5e-3 and js < 5e-3
    assert min(s.Q_0 for s in states) < 0.1


def test_continuous_at_zero_torque_and_standstill():
    R_p, R_s = radii(0.7)
    Ts = np.linspace(-5, 5, 1001)
    states, jp, js = _sweep(Ts, lambda T: clamping_forces(R_p, R_s, 2e-4, T, 0.0, VM))
    assert jp < 5e-3 and js < 5e-3
    ws = np.linspace(-20, 20, 2001)
    states, jp, js = _sweep(ws, lambda w: clamping_forces(R_p, R_s, 2e-4, 30.0, w, VM))
    assert jp < 5e-3 and js < 5e-3


def test_slack_belt_goes_to_zero_continuously():
    R_p, R_s = radii(0.8)
    for T_p, w in ((0.0, 0.0), (50.0, 200.0), (-50.0, 300.0)):
        for dL in (0.0, -1e-4, -1.0):
            s = clamping_forces(R_p, R_s, dL, T_p, w, VM)
            assert s.F_p == 0.0 and s.F_s == 0.0 and s.dF_s_ddL == 0.0
        small = clamping_forces(R_p, R_s, 1e-9, 0.0, 0.0, VM)
        assert 0.0 < small.F_s < 0.1


def test_figure7_arc_approximation():
    """Figure 7: the explicit estimate of phi_1 against the root of the exact eq 30 over
    S_0 and Q_0, at r_g = 1 and omega_p = 250 rad/s with fully developed band slip
    (mu_1, not regularised). Paper's form (0 Newton steps): within 0.08 rad; one Newton
    step: within 2e-3 rad. The releasing side (eq 31) is flatter near its grip."""
    k = mu_peak(1.0, P.traction) / math.sin(G.beta)
    mu1 = P.variator.mu_1
    v = 250.0 * G.R0
    m_e = P.variator.m_belt * P.variator.element_fraction
    F_B, F_C = (P.variator.m_belt - m_e) * v * v, m_e * v * v
    w = math.pi
    worst = {(b, n): 0.0 for b in (True, False) for n in (0, 1, 2)}
    for S_0 in np.linspace(600, 4000, 18):
        for build in (True, False):
            Se = (S_0 - F_B) * (1.0 if build else math.exp(mu1 * w))
            c = mu1 if build else -mu1
            cap = arc_exact(w, Se, c, w, F_C, k, build)[0]
            for Q_0 in np.linspace(0, cap, 25)[1:-1]:
                exact = brentq(lambda x: arc_exact(x, Se, c, w, F_C, k, build)[0] - Q_0, 0, w,
                               xtol=1e-13)
                for n in (0, 1, 2):
                    err = abs(solve_arc(Q_0, Se, c, w, w, F_C, k, build, n) - exact)
                    worst[build, n] = max(worst[build, n], err)
    assert worst[True, 0] < 0.08 and worst[True, 1] < 2e-3 and worst[True, 2] < 1e-5
    assert worst[False, 1] < 0.08 and worst[False, 2] < 5e-3
    # the arc grows with Q_0 and shrinks with S_0 (Figure 7's shape)
    a1 = solve_arc(500.0, 1500.0, mu1, w, w, F_C, k, True, 1)
    assert a1 < solve_arc(800.0, 1500.0, mu1, w, w, F_C, k, True, 1)
    assert a1 > solve_arc(500.0, 2500.0, mu1, w, w, F_C, k, True, 1)


def random_cases(seed, n, dL, T_p, omega_p):
    """n random (R_p, R_s, dL, T_p, omega_p) over r_g 0.4-2.5 and the given ranges."""
    rnd = random.Random(seed)
    for _ in range(n):
        R_p, R_s = radii(math.exp(rnd.uniform(math.log(0.4), math.log(2.5))))
        yield R_p, R_s, rnd.uniform(*dL), rnd.uniform(*T_p), rnd.uniform(*omega_p)


def test_force_error_of_the_arc_approximation():
    """F_p, F_s with the configured Newton steps against (almost) exact arcs: < 0.1 %."""
    exact = model(n_newton=6)
    worst = 0.0
    for args in random_cases(7, 1500, (0, 6e-4), (-150, 250), (-50, 500)):
        a, b = clamping_forces(*args, VM), clamping_forces(*args, exact)
        den = max(b.F_p, b.F_s, 1000.0)
        worst = max(worst, abs(a.F_p - b.F_p) / den, abs(a.F_s - b.F_s) / den)
    assert worst < 1e-3


def test_derivatives_against_finite_differences():
    """dF/d dL and dF/dT_p are those of the exact model (arcs solved exactly): compare with
    central differences away from kinks (regime changes, grip saturation, zero Q_0)."""
    exact = model(n_newton=6)
    checked = 0
    for R_p, R_s, dL, T, w in random_cases(11, 600, (1e-4, 5e-4), (-80, 150), (0, 400)):
        phi_p, phi_s = wraps(R_p, R_s)
        s = clamping_forces(R_p, R_s, dL, T, w, exact)
        if not (s.Q_0 > 20 and s.phi_1 < phi_p - 0.05 and s.phi_2 < phi_s - 0.05
                and s.phi_1 > 0.05 and s.phi_2 > 0.05):
            continue
        hd, ht = 1e-9, 1e-3
        up, dn = (clamping_forces(R_p, R_s, dL + hd, T, w, exact),
                  clamping_forces(R_p, R_s, dL - hd, T, w, exact))
        ut, dt = (clamping_forces(R_p, R_s, dL, T + ht, w, exact),
                  clamping_forces(R_p, R_s, dL, T - ht, w, exact))
        assert s.dF_p_ddL == pytest.approx((up.F_p - dn.F_p) / (2 * hd), rel=2e-3, abs=1e5)
        assert s.dF_s_ddL == pytest.approx((up.F_s - dn.F_s) / (2 * hd), rel=2e-3, abs=1e5)
        assert s.dF_p_dT_p == pytest.approx((ut.F_p - dt.F_p) / (2 * ht), rel=2e-3, abs=0.5)
        assert s.dF_s_dT_p == pytest.approx((ut.F_s - dt.F_s) / (2 * ht), rel=2e-3, abs=0.5)
        checked += 1
    assert checked > 100


def test_elongation_for_F_s_round_trip():
    for r_g, T in ((0.5, 40.0), (1.0, -20.0), (2.2, 30.0)):
        R_p, R_s = radii(r_g)
        dL = elongation_for_F_s(R_p, R_s, 18e3, T, 150.0, VM)
        assert clamping_forces(R_p, R_s, dL, T, 150.0, VM).F_s == pytest.approx(18e3, rel=1e-8)


@given(r_g=st.floats(0.3, 3.0), dL=st.floats(-1e-3, 3e-3), T_p=st.floats(-2000, 2000),
       omega_p=st.floats(-600, 600), bend=st.floats(-2e-3, 2e-3))
@settings(max_examples=400, deadline=None)
def test_finite_and_bounded_for_any_input(r_g, dL, T_p, omega_p, bend):
    R_p, R_s = radii(r_g)
    R_p += bend
    s = clamping_forces(R_p, R_s, dL, T_p, omega_p, VM)
    phi_p, phi_s = wraps(R_p, R_s)
    for x in s[:7] + s[8:]:
        assert math.isfinite(x)
    assert s.F_p >= 0.0 and s.F_s >= 0.0 and 0.0 <= s.S_0 <= s.S_1 and s.Q_0 >= 0.0
    assert 0.0 <= s.phi_1 <= phi_p + 1e-12 and 0.0 <= s.phi_2 <= phi_s + 1e-12
    assert s.regime in ("UD", "UR", "OD", "OR")
