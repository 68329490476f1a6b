"""Kinematics (eqs 1-12) and the parameter loader: identities a controller relies on."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from plant.config import ConfigError
from plant.kinematics import IDX, N_Q, Kinematics
from plant.params import load_params

P = load_params()
K = Kinematics(P)
Z = P.actuation.z
S = P.actuation.s

# model-reference.md: running radii from a, L0 and eq 11 [mm]
RADII_MM = [(0.40, 30.69, 76.72), (0.50, 36.35, 72.71), (1.00, 55.89, 55.89),
            (1.10, 58.53, 53.21), (2.00, 72.71, 36.35), (2.26, 74.99, 33.18),
            (2.50, 76.72, 30.69)]


def _qd(seed):
    return np.random.default_rng(seed).normal(size=N_Q)


@pytest.mark.parametrize("seed", range(5))
def test_eqs_1_8_are_the_single_epicyclic_relations(seed):
    """Each of the four sets obeys w_sun = (z+1) w_c - z w_a and w_sun = z w_a - (z-1) w_pl
    with annulus lp fixed, ls = -arp (direct mesh), carriers combined per shaft."""
    qd = _qd(seed)
    w = K.body_rates(qd)
    sets = [("sun_lp", "carrier_p", 0.0, "planet_lp"),
            ("sun_rp", "carrier_p", w["annulus_rp"], "planet_rp"),
            ("sun_ls", "carrier_s", w["annulus_ls"], "planet_ls"),
            ("sun_rs", "carrier_s", w["annulus_rs"], "planet_rs")]
    for sun, carrier, annulus, planet in sets:
        assert w[sun] == pytest.approx((Z + 1) * w[carrier] - Z * annulus, abs=1e-12)
        assert w[sun] == pytest.approx(Z * annulus - (Z - 1) * w[planet], abs=1e-12)
    assert w["annulus_ls"] == -qd[IDX["theta_arp"]]
    assert w["sun_lp"] == qd[IDX["theta_p"]] and w["sun_rs"] == qd[IDX["theta_s"]]


def test_spindles_eqs_9_10_in_closing_coordinates():
    """x_np = x_p + s z theta_arp (9); x_ns = x_s - s z (theta_arp + theta_ars) (10, the
    secondary axial sense reversed so that R grows with x_s)."""
    q = _qd(7)
    x_np, x_ns = K.nut_positions(q)
    assert x_np == pytest.approx(q[IDX["x_p"]] + S * Z * q[IDX["theta_arp"]], abs=1e-15)
    assert x_ns == pytest.approx(q[IDX["x_s"]] - S * Z * (q[IDX["theta_arp"]] + q[IDX["theta_ars"]]),
                                 abs=1e-15)


def test_primary_servo_alone_shifts_both_pulleys():
    """Section 2/3.3: near r_g = 1 the secondary servo only compensates the (second-order)
    difference of the sheave strokes."""
    d_mp, d_ms = K.dservo_dr(1.0)
    assert abs(d_ms) < 1e-9 * abs(d_mp)
    x_p, x_s = K.sheaves_for_ratio(1.02)
    assert x_p > 0 > x_s and abs(x_p + x_s) < 0.01 * abs(x_p)


@pytest.mark.parametrize("r_g,Rp_mm,Rs_mm", RADII_MM)
def test_radii_table(r_g, Rp_mm, Rs_mm):
    R_p, R_s = K.radii_for_ratio(r_g)
    assert R_p * 1e3 == pytest.approx(Rp_mm, abs=0.05)
    assert R_s * 1e3 == pytest.approx(Rs_mm, abs=0.05)


def test_origin_is_r_g_1():
    assert K.sheaves_for_ratio(1.0) == pytest.approx((0.0, 0.0), abs=1e-15)
    assert K.servo_angles_for_ratio(1.0) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert float(K.elongation(0.0, 0.0)) == pytest.approx(0.0, abs=1e-15)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.4, 2.5))
def test_eq_11_round_trips(r_g):
    x_p, x_s = K.sheaves_for_ratio(r_g)
    assert float(K.elongation(x_p, x_s)) == pytest.approx(0.0, abs=1e-12)
    assert K.ratio_from_sheaves(x_p, x_s) == pytest.approx(r_g, rel=1e-12)
    theta_mp, theta_ms = K.servo_angles_for_ratio(r_g)
    assert K.ratio_from_servo(theta_mp) == pytest.approx(r_g, rel=1e-11)
    phi_p, phi_s = K.wrapped_angles(*K.radii(x_p, x_s))
    assert phi_p + phi_s == pytest.approx(2 * math.pi)


def test_servo_angles_place_the_sheaves_unloaded():
    """Back through eqs 9-10: servo angles of a ratio give x_np = x_ns = 0 at its sheaves."""
    for r_g in (0.45, 0.8, 1.7, 2.3):
        x_p, x_s = K.sheaves_for_ratio(r_g)
        theta_mp, theta_ms = K.servo_angles_for_ratio(r_g)
        q = np.zeros(N_Q)
        q[IDX["theta_arp"]] = theta_mp / K.w                    # worm unstretched
        q[IDX["theta_ars"]] = theta_ms * K.sigma_c / K.n_ms      # chain unstretched
        q[IDX["x_p"]], q[IDX["x_s"]] = x_p, x_s
        assert K.nut_positions(q) == pytest.approx((0.0, 0.0), abs=1e-15)


@pytest.mark.parametrize("r_g", [0.45, 1.0, 1.6, 2.4])
def test_derivatives_match_finite_differences(r_g):
    h = 1e-6
    xp_hi, xs_hi = K.sheaves_for_ratio(r_g + h)
    xp_lo, xs_lo = K.sheaves_for_ratio(r_g - h)
    assert K.dx_p_dr(r_g) == pytest.approx((xp_hi - xp_lo) / (2 * h), rel=1e-6)
    assert K.dx_dr(r_g)[1] == pytest.approx((xs_hi - xs_lo) / (2 * h), rel=1e-6)
    mp_hi, ms_hi = K.servo_angles_for_ratio(r_g + h)
    mp_lo, ms_lo = K.servo_angles_for_ratio(r_g - h)
    assert K.dtheta_mp_dr(r_g) == pytest.approx((mp_hi - mp_lo) / (2 * h), rel=1e-6)
    assert K.dtheta_ms_dr(r_g) == pytest.approx((ms_hi - ms_lo) / (2 * h), rel=1e-5, abs=1e-6)
    rdot, dmp, dms = K.shift_rates(r_g, 0.002)
    assert rdot * K.dx_p_dr(r_g) == pytest.approx(0.002)
    assert dmp == pytest.approx(K.dtheta_mp_dr(r_g) * rdot)


def test_length_gradient_is_the_wrapped_angles():
    R_p, R_s, h = 0.062, 0.047, 1e-7
    Lp, Ls = K.length_gradient(R_p, R_s)
    assert Lp == pytest.approx((K.belt_length(R_p + h, R_s) - K.belt_length(R_p - h, R_s)) / (2 * h), rel=1e-7)
    assert Ls == pytest.approx((K.belt_length(R_p, R_s + h) - K.belt_length(R_p, R_s - h)) / (2 * h), rel=1e-7)


def test_clamp_gain_02_Nm_gives_about_10_kN():
    """Paper section 2 / model-reference: 0.2 Nm -> about 10 kN, 0.6 Nm -> about 30 kN."""
    assert 0.2 * K.clamp_gain == pytest.approx(10e3, rel=0.02)
    assert 0.6 * K.clamp_gain == pytest.approx(30e3, rel=0.02)


def test_params_keep_source_text_and_provenance():
    assert "geometry:" in P.source_text and P.path.endswith("configs/plant/empact.yaml")
    assert P.geometry.L0 == pytest.approx(2 * P.geometry.a + 2 * math.pi * P.geometry.R0, abs=1e-15)


@pytest.mark.parametrize("old,new,message", [
    ("a:    {value: 0.155, unit: m,", "a:    {value: 0.155, unit: mm,", "geometry.a.unit: expected unit 'm', got 'mm'"),
    ("a:    {value: 0.155,", "a:    {value: 155,", "geometry.a.value: must be <= 0.5"),
    ("  z:  ", "  zz: ", "missing key 'actuation.z'"),
    ("worm_ratio:     {value: 20.0,", "worm_ratio:     20.0 #", "actuation.worm_ratio: expected a mapping"),
    ("source: paper, note: \"primary spindle", "source: guess, note: \"primary spindle", "source: must be one of paper, derived, estimate"),
    ("spindle_sign_p: {value: 1,", "spindle_sign_p: {value: 0.5,", "actuation.spindle_sign_p.value: must be one of -1, 1"),
    ("R0:   {value: 0.05589,", "R0:   {value: 0.05590,", "geometry.L0: L0 = "),
])
def test_bad_parameter_files_name_the_key(old, new, message):
    assert old in P.source_text
    with pytest.raises(ConfigError) as e:
        load_params("empact.yaml", text=P.source_text.replace(old, new, 1))
    assert message in str(e.value) and str(e.value).startswith("empact.yaml:")


def test_unknown_section_and_key_refused():
    with pytest.raises(ConfigError, match="unknown key 'bogus'"):
        load_params("x.yaml", text=P.source_text + "\nbogus: {}\n")
    bad = P.source_text.replace("  chain_ratio:", "  chain_ratioo: {value: 4.0, unit: \"1\", source: paper}\n  chain_ratio:", 1)
    with pytest.raises(ConfigError, match="unknown key 'actuation.chain_ratioo'"):
        load_params("x.yaml", text=bad)
