"""plant/identify.py on its own: the parameter catalogue and what a factor scales, the
sandwich covariance against known answers, and the fit's identifiability rules on a
synthetic residual (a parameter nothing depends on, a correlated pair)."""
from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from plant.identify import CORR_MAX, catalogue, covariance, fit, resolve, values_of
from plant.params import load_params, with_values


@pytest.fixture(scope="module")
def params():
    return load_params()


def test_the_catalogue_keeps_every_prior_within_its_bounds(params):
    cat = catalogue(params)
    assert [s.name for s in cat["traction"]] == ["LOW.mu_max", "MED.mu_max", "OD.mu_max",
                                                 "LOW.nu_max", "MED.nu_max", "OD.nu_max"]
    assert len(cat["friction"]) == 8 and len(cat["drives"]) == 4
    for specs in cat.values():
        for s in specs:
            assert s.f_lo <= 1.0 <= s.f_hi and s.bounds[0] <= 0.0 <= s.bounds[1]


def test_what_a_factor_scales(params):
    specs = resolve("MED.mu_max,MED.mu_inf,spindle_s.load_c,spindle_s.load_s", params)
    x = np.log([0.5, 1.1, 1.4, 1.2])
    v = values_of(specs, x, params)
    med = params.traction.curves[1]
    assert v[("traction", "curves", "MED", "mu_max")] == pytest.approx(0.5 * med.mu_max)
    # mu_inf follows mu_max, and its own factor multiplies on top
    assert v[("traction", "curves", "MED", "mu_inf")] == pytest.approx(0.5 * 1.1 * med.mu_inf)
    s = params.friction["spindle_s"]
    assert v[("friction", "elements", "spindle_s", "load_s")] == pytest.approx(
        1.4 * 1.2 * s.load_s)
    q = with_values(params, v)                 # within the reader's rules at any bound
    assert q.friction["spindle_s"].load_c == pytest.approx(1.4 * s.load_c)
    mu_inf = next(sp for sp in specs if sp.name == "MED.mu_inf")
    top = values_of([specs[0], mu_inf], [0.0, mu_inf.bounds[1]], params)
    assert top[("traction", "curves", "MED", "mu_inf")] == pytest.approx(med.mu_max)
    scale = resolve("traction-scale", params)[0]
    assert len(scale.targets) == 2 * len(params.traction.curves)


def test_unknown_names_and_clashes_are_refused(params):
    with pytest.raises(ValueError, match="unknown group or parameter 'grip'"):
        resolve("traction,grip", params)
    with pytest.raises(ValueError, match="both set the level of mu"):
        resolve("traction,traction-scale", params)
    with pytest.raises(ValueError, match="no group given"):
        resolve(" , ", params)
    assert [s.name for s in resolve("MED.mu_max,traction", params)][:2] == ["LOW.mu_max",
                                                                            "MED.mu_max"]


def _ols_se(J, sigma):
    return np.sqrt(np.diag(sigma ** 2 * np.linalg.inv(J.T @ J)))


def test_covariance_is_ordinary_least_squares_for_white_noise():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(4000, 3))
    r = 0.2 * rng.normal(size=4000)
    cov, null = covariance(J, r, [slice(0, 2000), slice(2000, 4000)])
    assert not null.any()
    assert np.sqrt(np.diag(cov)) == pytest.approx(_ols_se(J, 0.2), rel=0.08)


def test_correlated_residuals_count_as_fewer_samples():
    rng = np.random.default_rng(4)
    n, rho = 6000, 0.9
    e = np.empty(n)
    e[0] = rng.normal()
    for k in range(1, n):
        e[k] = rho * e[k - 1] + math.sqrt(1 - rho ** 2) * rng.normal()
    J = np.column_stack([np.ones(n), np.linspace(-1, 1, n)])     # slow columns
    se = np.sqrt(np.diag(covariance(J, e, [slice(0, n)])[0]))
    white = _ols_se(J, 1.0)
    assert se / white == pytest.approx(math.sqrt((1 + rho) / (1 - rho)), rel=0.25)
    # and a column nothing depends on has no standard error
    cov, null = covariance(np.column_stack([J, np.zeros(n)]), e, [slice(0, n)])
    assert null.tolist() == [False, False, True] and np.isinf(cov[2, 2])


def test_the_fit_sets_aside_what_the_data_cannot_show(params):
    # a linear residual in x = ln f: LOW.mu_max and MED.mu_max well determined, LOW.nu_max
    # a weaker copy of LOW.mu_max (correlation above CORR_MAX), OD.mu_max without effect
    specs = resolve("LOW.mu_max,MED.mu_max,OD.mu_max,LOW.nu_max", params)
    assert [s.name for s in specs] == ["LOW.mu_max", "MED.mu_max", "OD.mu_max", "LOW.nu_max"]
    rng = np.random.default_rng(5)
    n = 3000
    a = rng.normal(size=n)
    b = rng.normal(size=n)
    A = np.column_stack([a, b, np.zeros(n), 0.5 * (a + 0.05 * rng.normal(size=n))]) \
        / math.sqrt(n)
    truth = np.array([math.log(0.5), math.log(1.2), 0.0, 0.0])
    y = A @ truth + 0.01 * rng.normal(size=n) / math.sqrt(n)
    calls = []

    def evaluate(points):
        calls.append(len(points))
        return [A @ p - y for p in points]

    res = fit(specs, evaluate, [slice(0, n)], h=0.02)
    status = dict(zip([s.name for s in specs], res.status))
    assert "does not depend on it" in status["OD.mu_max"] and res.x[2] == 0.0
    assert status["LOW.mu_max"] == "fitted" and status["MED.mu_max"] == "fitted"
    assert status["LOW.nu_max"].startswith("not identifiable: correlation")
    assert "LOW.mu_max" in status["LOW.nu_max"] and res.x[3] == 0.0   # back at its prior
    assert math.exp(res.x[0]) == pytest.approx(0.5, rel=0.01)
    assert math.exp(res.x[1]) == pytest.approx(1.2, rel=0.01)
    assert abs(res.x[0] - truth[0]) <= 3 * res.se_x[0]
    assert abs(res.corr[0, 1]) < CORR_MAX and res.rounds == 2
    assert res.evaluations == sum(calls) and max(calls) > 1     # points handed over together


def test_a_rough_residual_widens_the_standard_errors(params):
    # a linear residual plus jumps that change from one evaluation point to the next (the
    # model's stick-slip): the optimum moves with the jumps, and the standard error the
    # fit reports covers how far; without jumps it is the noise's alone
    specs = resolve("LOW.mu_max,MED.mu_max", params)
    n = 2000
    rng = np.random.default_rng(6)
    A = rng.normal(size=(n, 2)) / math.sqrt(n)
    y = A @ np.log([0.6, 1.3]) + 1e-4 * rng.normal(size=n) / math.sqrt(n)

    def residual(jump):
        def evaluate(points):
            out = []
            for p in points:
                g = np.random.default_rng(zlib.crc32(p.round(12).tobytes()))
                out.append(A @ p - y + jump * g.normal(size=n) / math.sqrt(n))
            return out
        return evaluate

    smooth = fit(specs, residual(0.0), [slice(0, n)])
    assert smooth.se_x[0] == pytest.approx(1e-4 / math.sqrt(n), rel=0.3)   # the noise alone
    ends, ses = [], []
    for k in range(6):
        y = A @ np.log([0.6, 1.3]) + 1e-4 * np.random.default_rng(k).normal(size=n) / math.sqrt(n)
        res = fit(specs, residual(0.002), [slice(0, n)])
        ends.append(res.x[0])
        ses.append(res.se_x[0])
    errors = np.abs(np.array(ends) - math.log(0.6))
    assert errors.max() > 20 * smooth.se_x[0]          # the jumps move the optimum ...
    assert (errors <= 2 * np.array(ses)).all()          # ... and the errors say so

