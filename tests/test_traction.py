"""Traction curves of Figure 4, belt slip and belt torque (eqs 16-18): the figures the
root locus, the slip controller and the plant rely on."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from plant.config import ConfigError, Section
from plant.params import load_params
from plant.traction import (TractionParams, belt_torque, dmu_dnu, mu, mu_and_slope, mu_peak,
                            slip, slip_partials)

P = load_params()
TP = P.traction
NU = np.linspace(0.0, 0.15, 15001)          # 1e-5 resolution in slip

# Figure 4 / model-reference.md: (r_g, mu_max band, slip-at-max band)
FIG4 = {"LOW": (0.4, (0.085, 0.095), (0.015, 0.020)),
        "MED": (1.1, (0.095, 0.105), (0.020, 0.030)),
        "OD": (2.26, (0.100, 0.110), (0.030, 0.040))}


def _curve(r_g):
    return np.array([mu(n, r_g, TP) for n in NU])


@pytest.mark.parametrize("name", FIG4)
def test_maximum_of_each_curve(name):
    r_g, (lo, hi), (nlo, nhi) = FIG4[name]
    m = _curve(r_g)
    i = int(np.argmax(m))
    assert lo <= m[i] <= hi
    assert nlo <= NU[i] <= nhi
    assert m.max() <= mu_peak(r_g, TP) + 1e-15


@pytest.mark.parametrize("name", FIG4)
def test_micro_slip_rises_roughly_linearly(name):
    r_g = FIG4[name][0]
    s0 = dmu_dnu(0.0, r_g, TP)
    assert 5.0 < s0 < 15.0                       # reference Numerics: mu' about 9
    i = int(np.argmax(_curve(r_g)))
    half = NU[i] / 2
    assert mu(half, r_g, TP) >= 0.7 * s0 * half   # close to the tangent up to half the peak
    assert np.all(np.diff(_curve(r_g)[: i + 1]) > 0)


def test_macro_slip_flat_in_low_falling_in_med_and_od():
    for nu in (0.03, 0.05, 0.08, 0.12, 0.5):
        assert abs(dmu_dnu(nu, 0.4, TP)) < 1e-12          # LOW: flat
        assert dmu_dnu(nu, 1.1, TP) < 0.0                 # MED: unstable region
        assert dmu_dnu(nu + 0.01, 2.26, TP) < 0.0         # OD
    for nu in (0.035, 0.05, 0.08):
        assert dmu_dnu(nu, 1.1, TP) < -0.1 and dmu_dnu(nu + 0.01, 2.26, TP) < -0.1
    # small negative slope at 4 % slip, r_g = 1 (Figure 5 starts there)
    assert -1.0 < dmu_dnu(0.04, 1.0, TP) < 0.0


def test_zero_odd_bounded():
    for r_g in (0.3, 0.4, 0.7, 1.0, 1.1, 1.8, 2.26, 3.0):
        assert mu(0.0, r_g, TP) == 0.0
        for nu in (1e-4, 0.01, 0.02, 0.05, 0.3, 5.0, 1e6):
            assert mu(-nu, r_g, TP) == -mu(nu, r_g, TP)
            assert dmu_dnu(-nu, r_g, TP) == dmu_dnu(nu, r_g, TP)
            assert 0.0 < mu(nu, r_g, TP) <= 0.11


@given(st.floats(-0.2, 0.2), st.floats(0.2, 3.0))
@settings(max_examples=300, deadline=None)
def test_slope_matches_finite_difference(nu, r_g):
    h = 1e-7
    fd = (mu(nu + h, r_g, TP) - mu(nu - h, r_g, TP)) / (2 * h)
    assert dmu_dnu(nu, r_g, TP) == pytest.approx(fd, abs=2e-4 * max(1.0, abs(fd)))


def test_continuous_in_ratio_and_clamped_outside():
    for nu in (0.005, 0.02, 0.035, 0.08):
        rg = np.linspace(0.2, 3.0, 5601)
        m = np.array([mu(nu, r, TP) for r in rg])
        assert np.max(np.abs(np.diff(m))) < 1e-4          # no jump at 0.4, 1.1, 2.26
        assert mu(nu, 0.1, TP) == mu(nu, 0.4, TP)
        assert mu(nu, 5.0, TP) == mu(nu, 2.26, TP)
    # MED weight 6/7 at r_g = 1: between the LOW and MED values
    lo, me = mu(0.05, 0.4, TP), mu(0.05, 1.1, TP)
    assert mu(0.05, 1.0, TP) == pytest.approx(lo + (me - lo) * 0.6 / 0.7)


def test_slip_is_eq18_away_from_standstill_and_finite_at_it():
    assert slip(150.0, 0.5 * 150.0 * (1 - 0.02), 0.5, TP) == pytest.approx(0.02, rel=1e-4)
    # driving in reverse: the sliding velocity and the traction are negative (eq 18 taken
    # literally would give +0.02 and a belt torque pushing the secondary the wrong way)
    assert slip(-150.0, -75.0 * 0.98, 0.5, TP) == pytest.approx(-0.02, rel=1e-4)
    assert slip(0.0, 0.0, 1.0, TP) == 0.0
    nu0 = slip(0.0, -0.1, 1.0, TP)
    assert math.isfinite(nu0) and nu0 > 0.0
    w_p, w_s, r_g, h = 37.0, 70.0, 0.52, 1e-6
    nu, dp, ds, dr = slip_partials(w_p, w_s, r_g, TP)
    assert nu == slip(w_p, w_s, r_g, TP)
    assert dp == pytest.approx((slip(w_p + h, w_s, r_g, TP) - slip(w_p - h, w_s, r_g, TP)) / (2 * h), rel=1e-6)
    assert ds == pytest.approx((slip(w_p, w_s + h, r_g, TP) - slip(w_p, w_s - h, r_g, TP)) / (2 * h), rel=1e-6)
    assert dr == pytest.approx((slip(w_p, w_s, r_g + h, TP) - slip(w_p, w_s, r_g - h, TP)) / (2 * h), rel=1e-6)


def test_belt_torque_capacity_figures():
    """model-reference.md: at F_s = 10 kN and mu = 0.09, T_s about 141 Nm at r_g = 0.4."""
    beta = P.geometry.beta
    T_s, T_p, dT = belt_torque(0.0175, 0.4, 10e3, 0.07672, beta, TP)
    assert T_s == pytest.approx(141.0, rel=0.01)
    assert T_p == pytest.approx(0.4 * T_s)
    m, d = mu_and_slope(0.0175, 0.4, TP)
    assert dT == pytest.approx(2 * d * 10e3 * 0.07672 / math.cos(beta))
    assert belt_torque(-0.01, 1.0, 1e4, 0.0559, beta, TP)[0] < 0


def test_config_errors_name_the_key():
    text = """
omega_eps: {value: 2.0, unit: rad/s, source: estimate}
curves:
  A: {r_g: {value: 1.0, unit: "1", source: paper}, mu_max: {value: 0.1, unit: "1", source: estimate},
      nu_max: {value: 0.02, unit: "1", source: estimate}, k_micro: {value: 2.0, unit: "1", source: estimate},
      mu_inf: {value: 0.12, unit: "1", source: estimate}, nu_w: {value: 0.04, unit: "1", source: estimate}}
"""
    with pytest.raises(ConfigError, match="curves.A.mu_inf: must be <= mu_max"):
        TractionParams.from_section(Section.from_text(text, "t.yaml"))
    with pytest.raises(ConfigError, match="unknown key 'typo'"):
        TractionParams.from_section(Section.from_text(text.replace("0.12", "0.08") + "typo: 1\n", "t.yaml"))


def test_traction_scale_is_an_optional_parameter_in_its_range():
    """traction.scale: 1 when the file leaves it out (logs written before it existed still
    load), in [0.1, 2], refused with its line otherwise; the curves themselves (what mu()
    returns, the controllers' model of the belt) do not change with it."""
    from dataclasses import replace
    assert TP.scale == 1.0
    text = P.source_text
    start = text.index("  scale:")
    without = text[:start] + text[text.index("\n", start) + 1:]
    assert load_params(text=without).traction.scale == 1.0
    bad = text.replace("scale:     {value: 1.0", "scale:     {value: 2.5")
    with pytest.raises(ConfigError, match=r":\d+: traction.scale.value: must be <= 2"):
        load_params(text=bad)
    scaled = replace(TP, scale=0.5)
    assert mu(0.01, 1.0, scaled) == mu(0.01, 1.0, TP)
