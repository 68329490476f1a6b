"""The nonlinear plant (plant/model.py): equilibrium, clamping, friction, slip, drives.

The closed loop here is the paper's (section 5.1) in its simplest form (tests/support/plant.py).
"""

import pytest

from plant.kinematics import Q_NAMES
from plant.model import Actuation, Plant

from support.plant import PARAMS, clamp_up


def test_starts_in_static_equilibrium_unclamped():
    pl = Plant(PARAMS, r_g=0.5, omega_p=150.0)
    tr = pl.truth
    assert tr["r_g"] == pytest.approx(0.5, abs=1e-9)
    assert abs(tr["dL"]) < 1e-12 and tr["F_s"] == 0.0 and tr["F_p"] == 0.0
    assert tr["omega_s"] == pytest.approx(75.0) and abs(tr["nu"]) < 1e-9
    s = pl.sensors
    assert abs(s["T_in"]) < 1e-9 and abs(s["T_ds"]) < 1e-9
    for _ in range(200):
        pl.step(Actuation())
    tr = pl.truth
    assert tr["r_g"] == pytest.approx(0.5, abs=1e-4) and tr["F_s"] < 50.0
    assert pl.t == pytest.approx(0.2)


def test_sensor_and_truth_keys():
    pl = Plant(PARAMS)
    assert set(pl.sensors) == {"theta_mp", "omega_mp", "T_mp_act", "theta_ms", "omega_ms",
                               "T_ms_act", "omega_p", "omega_s", "theta_d", "omega_d", "T_d_act",
                               "theta_l", "omega_l", "T_l_act", "T_in", "T_ds", "T_lm"}
    need = {"r_g", "nu", "x_p", "x_s", "F_p", "F_s", "S_0", "S_1", "Q_0", "phi_1", "phi_2",
            "T_p", "T_s", "omega_p", "omega_s", "regime", "W_slip"}
    need |= {f"{p}_{n}" for p in ("q", "qd") for n in Q_NAMES}
    assert need <= set(pl.truth)


def test_static_clamping_gain_friction_free():
    pl, _ = clamp_up(friction=False, T_ms=0.2)
    expect = 0.2 * pl.kin.clamp_gain                 # 64 / (s z): 10.05 kN
    assert expect == pytest.approx(10e3, rel=0.01)
    assert pl.truth["F_s"] == pytest.approx(expect, rel=0.05)


def test_friction_makes_the_0p4_step_settle_near_18kN_and_holds_the_primary():
    pl, loop = clamp_up(friction=True, T_ms=0.2)
    F_02 = pl.truth["F_s"]
    loop.T_ms = 0.4
    loop.run(1.5)
    F_04 = pl.truth["F_s"]
    assert 16.5e3 <= F_04 <= 19.0e3, F_04          # paper 5.2: 18 kN, not 20 kN
    assert F_02 < 0.2 * pl.kin.clamp_gain           # friction lowers it on the way up too
    # friction in the worm carries the ring torque s z (F_p - F_s): T_mp near 0
    assert abs(pl.sensors["T_mp_act"]) < 0.05
    tr = pl.truth
    ring = abs(pl.kin.c_p * tr["F_p"] - pl.kin.c_s * tr["F_s"]) / abs(pl.kin.w)
    assert ring > 0.2                                # what the servo would hold without it


def test_without_friction_the_primary_servo_holds_the_kappa_torque():
    pl, loop = clamp_up(friction=False, T_ms=0.2)
    loop.run(0.5)
    tr = pl.truth
    ring = (pl.kin.c_p * tr["F_p"] - pl.kin.c_s * tr["F_s"]) / pl.kin.w    # at the worm
    assert abs(ring) > 0.1
    assert pl.sensors["T_mp_act"] == pytest.approx(-ring, rel=0.1)


@pytest.mark.parametrize("r_g", [0.5, 1.0, 2.0])
def test_the_belt_transmits_what_eq_16_and_the_traction_curve_give(r_g):
    """Under load, in every sampled step, the plant's secondary belt torque is
    T_s = 2 mu(nu, r_g) F_s R_s / cos(beta) (eq 16) with the Figure 4 curves
    (plant/traction.py, interpreted) at the step's own slip, clamping force and radius
    (the model: to 1e-15; a traction 10 % off is 10 % off here)."""
    from plant.traction import belt_torque
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0, r_g=r_g)
    rows = loop.run(0.3, every=0.01)
    assert len(rows) == 30
    for _, tr, _ in rows:
        assert tr["F_s"] > 5e3 and abs(tr["nu"]) > 1e-3       # clamped, transmitting
        T_s = belt_torque(tr["nu"], tr["r_g"], tr["F_s"], tr["R_s"], PARAMS.geometry.beta,
                          PARAMS.traction)[0]
        assert tr["T_s"] == pytest.approx(T_s, rel=1e-9), (tr["r_g"], tr["nu"])


def test_belt_tangent_is_the_derivative_of_the_belt_forces():
    """The step matrix holds the exact tangent of the belt and variator forces (the
    W-method's stability rests on it): compare with central differences at a loaded,
    clamped state."""
    import numpy as np
    from plant.model import _B6, _CLAMP
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0)
    loop.run(0.3)
    q, v, T_p = list(pl._q), list(pl._v), pl._T_p
    fb, tan, _ = pl._belt(q, v, T_p)
    C = np.array(pl._block(1.0, 0.0, *tan[:11], tan[11])).reshape(6, 6)  # wd = 1: damping
    K = np.array(pl._block(0.0, 1.0, *tan[:11], 0.0)).reshape(6, 6)      # wk = 1: stiffness
    for j, idx in enumerate(_B6):
        if idx in _CLAMP:
            d = 1e-9
            qp, qm = list(q), list(q)
            qp[idx] += d
            qm[idx] -= d
            fd = -(np.array(pl._belt(qp, v, T_p)[0]) - np.array(pl._belt(qm, v, T_p)[0])) / (2 * d)
            an = K[:, j]
        else:
            d = 1e-5
            vp, vm = list(v), list(v)
            vp[idx] += d
            vm[idx] -= d
            fd = -(np.array(pl._belt(q, vp, T_p)[0]) - np.array(pl._belt(q, vm, T_p)[0])) / (2 * d)
            an = C[:, j]
        scale = np.abs(fd).max()
        # the clamping forces' weak dependence on omega_p (centrifugal, band slip) is left
        # out of the tangent: a few 1e-4 of the column
        assert np.abs(an - fd).max() <= 5e-3 * scale, (idx, an, fd)


def test_reading_truth_and_sensors_does_not_change_the_trajectory():
    a_pl, a_loop = clamp_up(T_ms=0.2, T_load=20.0)
    b_pl, _ = clamp_up(T_ms=0.2, T_load=20.0)
    for _ in range(300):
        act = a_loop.act()
        a_pl.step(act)
        b_pl.step(act)
        b_pl.truth
        b_pl.sensors
    assert a_pl._q == b_pl._q and a_pl._v == b_pl._v
    assert a_pl.truth == b_pl.truth


def test_parameters_that_make_no_model_are_a_config_error_naming_the_file():
    """Each value within its range, together no model (a stiffness of 1e300): one line
    naming the parameter file, never a numpy traceback out of `rig run`."""
    import dataclasses

    from plant.config import ConfigError
    from plant.params import load_params
    p = load_params()
    bad = dataclasses.replace(p, stiffness=dataclasses.replace(p.stiffness, k_worm=1e300))
    with pytest.raises(ConfigError, match="the plant model cannot be built") as e:
        Plant(bad)
    assert p.path and p.path in str(e.value)


def test_traction_scale_multiplies_mu_of_the_simulated_belt():
    """plant traction.scale (what a campaign varies as plant.traction.scale) is eq 16's mu
    factor of the model: at one loaded, clamped state T_s / F_s (= 2 mu R_s / cos(beta))
    scales with it, and the gross_slip fault scales on top of it."""
    from dataclasses import replace
    pl, loop = clamp_up(T_ms=0.2, T_load=20.0)
    loop.run(0.3)
    q, v, T_p = list(pl._q), list(pl._v), pl._T_p

    def mu_eff(plant):
        out = plant._belt(q, v, T_p)[2]
        return out[2] / out[5]                  # T_s / F_s
    base = mu_eff(pl)
    assert base > 0.0
    half = Plant(replace(PARAMS, traction=replace(PARAMS.traction, scale=0.5)))
    assert mu_eff(half) == pytest.approx(0.5 * base, rel=1e-9)
    half.gross_slip(0.3)
    assert mu_eff(half) == pytest.approx(0.15 * base, rel=1e-9)
