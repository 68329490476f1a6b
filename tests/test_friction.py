"""LuGre friction (Canudas de Wit et al. 1995) with the exponential bristle update: the
stick-slip cross-check of model-reference.md at h = 1 ms, and the step's slope dF/dv."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from plant.config import ConfigError, Section
from plant.friction import FrictionParams, LuGre, LuGreParams, lugre_update, steady_force
from plant.params import load_params

CDW = LuGreParams(name="cdw", kind="translational", sigma0=1e5, sigma1=316.0, sigma2=0.4,
                  Fc=1.0, Fs=1.5, vs=1e-3, load_c=0.0, load_s=0.0)
M, K, V_PULL, T_END = 1.0, 2.0, 0.1, 15.0


def stick_slip(h, newton=3):
    """1 kg on a 2 N/m spring pulled at 0.1 m/s, friction CDW (Canudas de Wit 1995, Fig. 4).

    Implicit in v (as the plant integrator does): Newton on
    m (v+ - v)/h = k (y+ - x - h v+) - F(v+), with F and dF/dv from the friction step,
    then x+ = x + h v+.

    Explicit Euler on (x, v, z) at the same h = 1 ms diverges at the first slip (t = 7.54
    s): the bristle rate sigma0 |v| / g(v) reaches 1e5 * 0.1 / 1 = 1e4 1/s > 2/h; it needs
    h < 20 us there. The exponential update has no such limit.
    """
    el = LuGre(CDW)
    x = v = 0.0
    n = int(round(T_END / h))
    t, vel, F = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        y = V_PULL * (i + 1) * h
        w = v
        for _ in range(newton):
            f, df = el.peek(w, h)
            r = M * (w - v) / h - K * (y - x - h * w) + f
            w -= r / (M / h + K * h + df)
        F[i] = el.step(w, h)
        v = w
        x += h * v
        t[i], vel[i] = (i + 1) * h, v
    return t, vel, F


def figures(t, v, F):
    """Breakaway force, sliding minimum, peak velocity, first slip, stick-slip period."""
    up = np.where((v[:-1] < 0.05) & (v[1:] >= 0.05))[0]       # slips: v through v_pull/2
    i_b = int(np.argmax(F[: up[0]]))                           # breakaway: force peak
    stop = up[0] + int(np.argmax(v[up[0]:] < 1e-3))           # end of the first slip
    return {"breakaway": F[i_b], "F_min": F[i_b:stop].min(), "v_max": v.max(),
            "first_slip": t[up[0]], "period": t[up[1]] - t[up[0]]}


REF = {"breakaway": 1.477, "F_min": 0.98, "v_max": 0.370, "first_slip": 7.54, "period": 6.36}


def test_stick_slip_cross_check_at_1ms():
    """model-reference.md: 1.477 N, 0.98 N, 0.370 m/s, 7.54 s, 6.36 s. Measured here:
    h = 1 ms: 1.4765 N, 0.979 N, 0.369 m/s, 7.538 s, 6.356 s; h = 0.1 ms: 1.4766, 0.9805,
    0.3698, 7.540, 6.362. Asserted: within 1 % of both (period 0.2 %)."""
    got = figures(*stick_slip(1e-3))
    fine = figures(*stick_slip(1e-4))
    for key, ref in REF.items():
        assert got[key] == pytest.approx(ref, rel=0.01), key
        assert got[key] == pytest.approx(fine[key], rel=0.01), key
    assert got["period"] == pytest.approx(6.36, rel=2e-3)


def test_stable_at_large_steps():
    got = figures(*stick_slip(5e-3))
    assert got["breakaway"] == pytest.approx(1.477, rel=0.01)
    assert got["period"] == pytest.approx(6.36, rel=0.01)


def test_update_is_exact_for_constant_velocity():
    """One step of h equals many small steps at the same v (the ODE is linear in z)."""
    for v in (1e-4, 2e-3, -0.05, 0.7):
        z_big = lugre_update(3e-6, v, 1e-2, 0.0, CDW)[0]
        z = 3e-6
        for _ in range(1000):
            z = lugre_update(z, v, 1e-5, 0.0, CDW)[0]
        assert z_big == pytest.approx(z, rel=1e-9, abs=1e-15)
    # sliding long enough: the Stribeck curve
    el = LuGre(CDW)
    for v in (-0.2, -1e-3, 5e-4, 2e-3, 0.3):
        for _ in range(50):
            el.step(v, 1e-2)
        assert el.F == pytest.approx(steady_force(v, CDW), rel=1e-6)
    assert steady_force(0.0, CDW) == 0.0


@given(z=st.floats(-3e-5, 3e-5), v=st.floats(-1.0, 1.0), h=st.floats(1e-5, 1e-2),
       N=st.floats(-5e3, 5e3))
@settings(max_examples=300, deadline=None)
def test_slope_over_the_step_matches_finite_difference(z, v, h, N):
    p = LuGreParams(name="s", kind="translational", sigma0=1e5, sigma1=316.0, sigma2=0.4,
                    Fc=1.0, Fs=1.5, vs=1e-3, load_c=0.01, load_s=0.02)
    _, F, dF = lugre_update(z, v, h, N, p)
    assert math.isfinite(F) and math.isfinite(dF)   # dF < 0 possible: a relaxing bristle
    if abs(v) > 1e-6:                # |v| has a kink at 0: one-sided slopes there
        d = min(1e-6 * max(abs(v), 1e-3), abs(v) / 10)
        fd = (lugre_update(z, v + d, h, N, p)[1] - lugre_update(z, v - d, h, N, p)[1]) / (2 * d)
        assert dF == pytest.approx(fd, rel=1e-4, abs=1e-6 * (p.sigma0 * h + p.sigma1))
    # sticking: the bristle is a stiff spring over the step
    assert lugre_update(0.0, 0.0, h, N, p)[2] == pytest.approx(p.sigma0 * h / 2 + p.sigma1 + p.sigma2)


def test_load_raises_the_levels():
    p = LuGreParams(name="spindle", kind="translational", sigma0=1e8, sigma1=2e4, sigma2=0.0,
                    Fc=20.0, Fs=30.0, vs=1e-4, load_c=0.05, load_s=0.07)
    assert steady_force(0.01, p, N=20e3) == pytest.approx(20.0 + 0.05 * 20e3, rel=1e-6)
    assert steady_force(1e-9, p, N=-20e3) == pytest.approx(30.0 + 0.07 * 20e3, rel=1e-6)


def test_plant_elements_and_config_errors():
    fr = load_params().friction
    assert {"worm", "spindle_p", "spindle_s"} <= set(fr.names)
    els = fr.make()
    assert els["worm"].p.kind == "rotational" and els["spindle_s"].p.kind == "translational"
    with pytest.raises(KeyError, match="no friction element 'nope'"):
        fr["nope"]
    bad = """elements:
  w:
    kind: rotational
    sigma0: {value: 1.0, unit: N/m, source: estimate}
"""
    with pytest.raises(ConfigError, match="elements.w.sigma0.unit: expected unit 'N m/rad'"):
        FrictionParams.from_section(Section.from_text(bad, "f.yaml"))
