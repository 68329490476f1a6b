"""Linear model (eqs 13-23): matrix properties, energy conservation, statics, D_v."""
import numpy as np
import pytest
import scipy.linalg

from plant.kinematics import IDX, N_Q, Kinematics
from plant.linear import SPRINGS, assemble, belt_damping, first_order
from plant.params import load_params

P = load_params()
KIN = Kinematics(P)


@pytest.fixture(scope="module", params=[1.0, 0.5, 2.26])
def lm(request):
    return assemble(P, request.param)


def test_mass_matrix_symmetric_positive_definite(lm):
    assert np.allclose(lm.M, lm.M.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(lm.M).min() > 0


def test_stiffness_symmetric_psd_with_three_rigid_body_modes(lm):
    """K in mixed units (N/m, N m/rad): judge it through K v = w^2 M v."""
    assert np.allclose(lm.K, lm.K.T, rtol=0, atol=1e-6)
    w2 = scipy.linalg.eigh(lm.K, lm.M, eigvals_only=True)
    assert w2.min() > -1e-10 * w2.max()
    assert int(np.sum(w2 < 1e-10 * w2.max())) == 3             # section 3.3
    s = 1 / np.sqrt(np.diag(lm.M))                              # unit-free scaling
    Ks = lm.K * s[:, None] * s[None, :]
    assert np.linalg.matrix_rank(Ks, tol=1e-10 * np.abs(Ks).max()) == 9   # nine springs


def test_damping_symmetric_psd(lm):
    assert np.allclose(lm.D_a, lm.D_a.T, atol=1e-12)
    assert np.linalg.eigvalsh(lm.D_a).min() > -1e-9 * np.abs(lm.D_a).max()


def test_matrices_are_the_sums_of_the_named_energies(lm):
    """V = sum of the nine spring energies (Figure 3 needs them by name)."""
    assert tuple(lm.springs) == SPRINGS
    q = np.random.default_rng(3).normal(size=N_Q) * 1e-3
    assert sum(lm.spring_energies(q).values()) == pytest.approx(0.5 * q @ lm.K @ q, rel=1e-10)
    qd = np.random.default_rng(4).normal(size=N_Q)
    T = sum(0.5 * J * float(G @ qd) ** 2 for J, G in lm.bodies.values())
    assert T == pytest.approx(0.5 * qd @ lm.M @ qd, rel=1e-12)


def test_belt_row_is_the_gradient_of_eq_11(lm):
    """The belt spring's g is d(dL)/dq of the nonlinear eq 11-12 at r_g0."""
    g = lm.springs["belt"][1]
    x_p, x_s = KIN.sheaves_for_ratio(lm.r_g0)
    q0 = np.zeros(N_Q)
    q0[IDX["x_p"]], q0[IDX["x_s"]] = x_p, x_s

    def dL(q):
        return float(KIN.elongation(q[IDX["x_p"]], q[IDX["x_s"]], q[IDX["theta_bp"]], q[IDX["theta_bs"]]))

    for name in ("x_p", "x_s", "theta_bp", "theta_bs"):
        h = np.zeros(N_Q)
        h[IDX[name]] = 1e-7
        assert g[IDX[name]] == pytest.approx((dL(q0 + h) - dL(q0 - h)) / 2e-7, rel=1e-6)
    assert lm.springs["belt"][0] == pytest.approx(P.variator.EA / P.geometry.L0)


def _energy(lm, x):
    q, qd = x[:N_Q], x[N_Q:]
    return 0.5 * qd @ lm.M @ qd + 0.5 * q @ lm.K @ q


def test_energy_conserved_undamped_unforced():
    """Implicit midpoint (symplectic, exact for quadratic invariants) over 2 s at 1 ms:
    the energy of M qdd + K q = 0 must not drift, whatever the stiff actuation modes do."""
    lm = assemble(P, 1.0)
    A = first_order(lm.M, np.zeros_like(lm.M), lm.K)
    h = 1e-3
    I = np.eye(2 * N_Q)
    step = np.linalg.solve(I - 0.5 * h * A, I + 0.5 * h * A)
    rng = np.random.default_rng(11)
    x = np.concatenate([rng.normal(size=N_Q) * 1e-4, rng.normal(size=N_Q)])
    E0 = _energy(lm, x)
    drift = 0.0
    for _ in range(2000):
        x = step @ x
        drift = max(drift, abs(_energy(lm, x) - E0) / E0)
    assert drift < 1e-6
    # and the model is not trivially static: the springs did exchange energy
    assert abs(0.5 * x[:N_Q] @ lm.K @ x[:N_Q]) > 1e-6 * E0


def test_static_clamping_from_the_secondary_servo():
    """K q = f with T_ms = 0.2 N m at r_g = 1: F_s = -k_bs x_ns = 64 T_ms/(s z) (about
    10 kN), F_p = F_s (symmetric belt) and no torque on the worm (ratio ring carries
    s z (F_p - F_s) = 0): the virtual-work gain and the sign conventions agree."""
    lm = assemble(P, 1.0)
    f = np.zeros(N_Q)
    f[IDX["theta_ms"]] = 0.2
    # ground one coordinate of each rigid-body mode; f must need no reaction there
    free = [i for i in range(N_Q) if i not in (IDX["theta_d"], IDX["theta_l"], IDX["theta_arp"])]
    q = np.zeros(N_Q)
    q[free] = np.linalg.solve(lm.K[np.ix_(free, free)], f[free])
    assert np.allclose(lm.K @ q, f, atol=1e-6)
    x_np, x_ns = KIN.nut_positions(q)
    F_p, F_s = -P.stiffness.k_bearing_p * x_np, -P.stiffness.k_bearing_s * x_ns
    assert F_s == pytest.approx(0.2 * KIN.clamp_gain, rel=1e-9)
    assert F_s == pytest.approx(10e3, rel=0.02)
    assert F_p == pytest.approx(F_s, rel=1e-6)
    k_w, g_w = lm.springs["worm"]
    assert abs(k_w * (g_w @ q)) < 1e-9
    # belt tension from the elongation: S = EA dL / L0, and F = S dL/dR / (2 tan beta)
    S = lm.springs["belt"][0] * (lm.springs["belt"][1] @ q)
    assert S * np.pi / KIN.two_tan_b == pytest.approx(F_s, rel=1e-6)


def test_ratio_ring_torque_depends_on_kappa():
    """Holding theta_arp, the bearing forces load the ratio ring with s z (F_p - F_s)."""
    lm = assemble(P, 1.0)
    k_p, g_p = lm.springs["bearing_p"]
    k_s, g_s = lm.springs["bearing_s"]
    q = np.zeros(N_Q)
    q[IDX["x_p"]], q[IDX["x_s"]] = -12e3 / k_p, -10e3 / k_s     # F_p = 12 kN, F_s = 10 kN
    torque_arp = -(k_p * (g_p @ q) * g_p + k_s * (g_s @ q) * g_s)[IDX["theta_arp"]]
    assert torque_arp == pytest.approx(P.actuation.s * P.actuation.z * 2e3, rel=1e-9)


@pytest.mark.parametrize("c_br,ratio", [(35.0, 0.98), (-4.0, 2.2)])
def test_belt_damping_is_the_hessian_of_eq_20(c_br, ratio):
    D = belt_damping(c_br, 1.0, ratio)
    g = np.zeros(N_Q)
    g[IDX["theta_p"]], g[IDX["theta_s"]] = ratio, -1.0
    assert np.allclose(D, c_br * np.outer(g, g))

    def Q(qd):                                   # eq 20
        return 0.5 * c_br * (ratio * qd[IDX["theta_p"]] - qd[IDX["theta_s"]]) ** 2

    h, qd0 = 1e-3, np.random.default_rng(2).normal(size=N_Q)
    H = np.zeros((N_Q, N_Q))
    for i in range(N_Q):
        for j in range(N_Q):
            ei, ej = np.eye(N_Q)[i] * h, np.eye(N_Q)[j] * h
            H[i, j] = (Q(qd0 + ei + ej) - Q(qd0 + ei - ej) - Q(qd0 - ei + ej) + Q(qd0 - ei - ej)) / (4 * h * h)
    assert np.allclose(H, D, atol=1e-6 * abs(c_br))
    assert belt_damping(c_br, 1.3)[IDX["theta_p"], IDX["theta_p"]] == pytest.approx(c_br * 1.3 ** 2)
