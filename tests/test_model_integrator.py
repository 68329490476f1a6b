"""The linearly implicit theta step (plant/integrator.py) on small systems with known answers."""
import numpy as np
import pytest
from scipy.linalg import expm

from plant.integrator import ThetaStep


def _chain():
    """3-mass chain: a soft mode, a stiff mode (~1.6 kHz) and a stiff damper to ground."""
    M = np.diag([1.0, 0.01, 0.5])
    K = np.array([[400.0, -400.0, 0.0], [-400.0, 400.0 + 1e5, -1e5], [0.0, -1e5, 1e5]])
    D = np.diag([0.5, 0.0, 0.0]) + 0.0
    return M, D, K


def _exact(M, D, K, y0, f, t):
    n = len(M)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ D]])
    b = np.concatenate([np.zeros(n), Mi @ f])
    # augmented system for the constant force
    Aa = np.zeros((2 * n + 1, 2 * n + 1))
    Aa[:2 * n, :2 * n], Aa[:2 * n, -1] = A, b
    return (expm(Aa * t) @ np.concatenate([y0, [1.0]]))[:2 * n]


def _run(h, theta, t_end=0.2, extra=None):
    M, D, K = _chain()
    entries, vals = (), None
    if extra is not None:                      # a damper c to ground on DOF 0, as a tangent
        entries = ((0, 0),)
    st = ThetaStep(M, D, K, h, theta, entries=entries)
    if extra is not None:
        vals = [st.wd * extra]
    y = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    f = np.array([1.0, 0.0, 0.0])
    for _ in range(round(t_end / h)):
        fx = f.copy()
        if extra is not None:
            fx[0] -= extra * y[3]                # the force at the start, tangent in vals
        y, _ = st.step(y, fx, vals)
    return y


def test_trapezoid_is_second_order_and_theta_first_order_with_small_constant():
    M, D, K = _chain()
    y0 = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    ref = _exact(M, D, K, y0, np.array([1.0, 0.0, 0.0]), 0.2)
    e = [abs(_run(h, 0.5)[0] - ref[0]) for h in (2e-4, 1e-4)]
    assert 3.0 < e[0] / e[1] < 5.0           # second order (the slow mode dominates q_0)
    e55 = abs(_run(1e-3, 0.55)[0] - ref[0])
    assert e55 < 0.03 * abs(ref[0] - y0[0])


def test_stiff_damper_tangent_is_stable_where_explicit_would_blow_up():
    # c/m = 1e5 1/s: h c/m = 100 at 1 ms; explicit Euler needs h < 2e-5 s
    y = _run(1e-3, 0.55, t_end=1.0, extra=1e5)
    assert np.all(np.isfinite(y)) and abs(y[3]) < 1e-3
    # the stiff damper holds DOF 0: its displacement creeps at f/c
    assert y[0] == pytest.approx(0.01 + 1.0 / 1e5 * 1.0, rel=0.02)


@pytest.mark.parametrize("theta", [0.5, 0.55, 0.6])
def test_spectral_radius_below_one_for_stiff_modes(theta):
    M, D, K = _chain()
    h = 2e-3
    st = ThetaStep(M, D, K, h, theta)
    # the step map of a linear unforced system: columns are steps of unit states
    Phi = np.column_stack([st.step(e, np.zeros(3))[0] for e in np.eye(6)])
    rho = max(abs(np.linalg.eigvals(Phi)))
    assert rho <= 1.0 + 1e-12
    if theta > 0.5:                           # the 1.6 kHz mode is damped, not ringing
        lam = np.linalg.eigvals(Phi)
        stiff = lam[np.abs(np.angle(lam)) > 2.0]
        assert np.all(np.abs(stiff) < 0.95)
