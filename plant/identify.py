"""Identification of uncertain model parameters: what can be fitted, and the fit itself.

Why: the traction curves (Figure 4, measured on another variator) and the friction levels
(section 5.1: "partly from catalogue data") are estimates, and the paper leaves open
(section 5.2) whether its factor-two slip error comes from the one or the other. This
module is the model side of ``rig identify`` (docs/identification.md): it knows the
parameters and fits them to any residual function; reading logs is rig/identify's part.

Parameters (:class:`Spec`). Each fitted parameter is a factor f on its prior value, fitted
as x = ln f (the scale of a friction level or a lag is not known to a decade; a factor
keeps every value positive), bounded by its physical range (``RANGES``, and the reader's
own rules: mu_inf <= mu_max, Fs >= Fc, load_s >= load_c). A factor scales its entry and the
entries that ``follow`` it, and where one of those is fitted too, that one's factor
multiplies on top (bounded so that the rule holds): a curve's mu_max scales the whole
curve, mu_inf and nu_max with it (the micro-slip slope mu_max/nu_max, which is what loads
well below the maximum show, is kept: the level at that slope needs loads near the
maximum, and the two factors are then nearly independent); nu_max's own factor sets the
slope. A static friction level keeps its ratio to the Coulomb one. An entry's value is
its prior times the factors of every fitted parameter that scales it.

Groups (``GROUPS``): ``traction`` (per curve mu_max and nu_max), ``traction-scale`` (one
factor on every curve's mu: the paper's "decrease by a factor of two"), ``traction-shape``
(per curve k_micro and mu_inf), ``friction`` (Coulomb level Fc and load-dependent level
load_c of the worm, the two spindles and the secondary gears; their static levels Fs,
load_s follow), ``friction-static`` (those static levels), ``drives`` (the lags tau of the
servo amplifiers and inverters). A parameter may be named alone (``MED.mu_max``).

The fit (:func:`fit`): scipy.optimize.least_squares (trf, bounded) on the weighted
residual vector that ``evaluate`` returns for a list of points x (the caller evaluates
them in parallel); the Jacobian by forward differences in x (step ``h``, a few % of the
value), its points handed to ``evaluate`` together; where a run's trust region shrinks to
nothing, a new run starts from its end (``RESTARTS``). At the optimum the covariance of x is
the sandwich (J^T J)^-1 J^T S J (J^T J)^-1 with S from the residuals themselves: per block
of rows (one signal of one log) their variance times (1 + rho)/(1 - rho), rho their lag-1
autocorrelation (correlated model error counts as fewer independent samples; for white
sensor noise the factor is 1), plus what the residual's roughness does to the optimum:
the model's stick-slip makes the residual jump at the 0.1-1 % scale from one evaluation
point to the next, so the optimum the fit's Gauss-Newton step predicts from x - h e_i
differs from the one it predicts from x by d_i where a smooth residual gives none; with
jumps independent between the points, sum d_i d_i^T / (2 n) is the covariance they give
the optimum (n more evaluations). A parameter is not identifiable from these data when its
standard error exceeds its value (se of ln f above 1) or it correlates above 0.95 with
another; the worst such parameter is then put back to its prior (of a correlated pair the
one with the larger standard error) and the others are fitted again, until every
parameter left is identifiable (one at a time: the others' trouble may be its doing). A
parameter the residual does not depend on at all (a traction curve at a ratio the data
never reach) is set aside before the fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Spec", "GROUPS", "RANGES", "catalogue", "resolve", "values_of", "FitResult",
           "covariance", "fit", "CORR_MAX"]

CORR_MAX = 0.95             # a correlation above this: not identifiable separately
RESTARTS = 3                # least_squares runs again from its end while that still helps

# Physical ranges [SI] of the fitted values (the bounds of the fit).
RANGES = {
    "mu_max": (0.02, 0.2),            # pushbelt element-pulley traction, 0.09-0.11 nominal
    "nu_max": (0.003, 0.1),           # slip at the maximum, 1.5-4 % nominal (Figure 4)
    "scale": (0.2, 2.0),              # one factor on every curve's mu
    "k_micro": (1.0, 3.0),            # plant/traction.py: monotonic micro-slip for 1..3
    "mu_inf_ratio": (0.3, 1.0),       # mu_inf / mu_max: flat (1) to strongly falling
    "Fc": {"worm": (0.005, 0.5), "spindle_p": (1.0, 500.0), "spindle_s": (1.0, 500.0),
           "gears_s": (5e-4, 0.05)},  # N m at the servo shafts, N at the spindle nuts
    "load_c": {"worm": (0.1, 2.0), "spindle_p": (0.005, 0.3), "spindle_s": (0.005, 0.3),
               "gears_s": (0.005, 0.3)},   # per unit of the transmitted load
    "static_ratio": (1.0, 3.0),       # Fs / Fc and load_s / load_c (stiction above Coulomb)
    "tau": {"servo_mp": (5e-5, 5e-3), "servo_ms": (5e-5, 5e-3),
            "inverter_d": (3e-4, 0.03), "inverter_l": (3e-4, 0.03)},   # s
}

GROUPS = {
    "traction": "per traction curve of Figure 4: mu_max (mu_inf in proportion) and nu_max",
    "traction-scale": "one factor on the traction coefficient mu of every curve (mu_max and "
                      "mu_inf)",
    "traction-shape": "per traction curve: k_micro (micro-slip slope) and mu_inf (macro-slip "
                      "level)",
    "friction": "Coulomb level Fc and load-dependent level load_c of the worm, the spindles "
                "and the secondary gears (their static levels Fs, load_s in proportion)",
    "friction-static": "the static levels Fs and load_s of those elements (stiction over "
                       "the Coulomb levels)",
    "drives": "the torque-loop lags tau of the servo amplifiers and the inverters",
}
FRICTION_ELEMENTS = ("worm", "spindle_p", "spindle_s", "gears_s")
DRIVES = (("servo_mp", "mp"), ("servo_ms", "ms"), ("inverter_d", "d"), ("inverter_l", "l"))


@dataclass(frozen=True)
class Spec:
    """One fitted parameter: a factor f = exp(x) on the entry ``key`` (a key path of the
    parameter file) and on the entries of ``follow``; ``prior`` the entry's prior value,
    [f_lo, f_hi] the factor's bounds, ``unit`` the entry's unit."""
    name: str
    group: str
    key: tuple
    prior: float
    f_lo: float
    f_hi: float
    unit: str = "1"
    follow: tuple = ()
    what: str = ""

    @property
    def targets(self) -> tuple:
        return (self.key,) + self.follow

    @property
    def bounds(self) -> tuple[float, float]:
        """Bounds of x = ln f."""
        return math.log(self.f_lo), math.log(self.f_hi)


def _spec(name, group, key, prior, lo, hi, unit="1", follow=(), what="") -> Spec:
    """A factor spec from the physical range [lo, hi] of the value (widened to hold the
    prior: a prior outside its range is the file's word, the fit starts there)."""
    if not prior > 0:
        raise ValueError(f"{name}: prior {prior:g} is not positive: it cannot be fitted as "
                         "a factor")
    return Spec(name, group, tuple(key), float(prior), min(lo / prior, 1.0),
                max(hi / prior, 1.0), unit, tuple(tuple(f) for f in follow), what)


def catalogue(params) -> dict[str, list[Spec]]:
    """{group: [Spec, ...]} for these parameters (curve and element names from them)."""
    out: dict[str, list[Spec]] = {g: [] for g in GROUPS}
    tr = params.traction
    if tr is not None:
        mus = []
        for c in tr.curves:
            base = ("traction", "curves", c.name)
            mus += [base + ("mu_max",), base + ("mu_inf",)]
            out["traction"].append(_spec(f"{c.name}.mu_max", "traction", base + ("mu_max",),
                                         c.mu_max, *RANGES["mu_max"],
                                         follow=(base + ("mu_inf",), base + ("nu_max",)),
                                         what=f"maximum traction at r_g = {c.r_g:g}"))
            out["traction-shape"].append(_spec(
                f"{c.name}.k_micro", "traction-shape", base + ("k_micro",), c.k_micro,
                *RANGES["k_micro"], what=f"micro-slip slope factor at r_g = {c.r_g:g}"))
        for c in tr.curves:
            base = ("traction", "curves", c.name)
            out["traction"].append(_spec(f"{c.name}.nu_max", "traction", base + ("nu_max",),
                                         c.nu_max, *RANGES["nu_max"],
                                         what=f"slip at the maximum at r_g = {c.r_g:g}"))
            lo, hi = RANGES["mu_inf_ratio"]
            out["traction-shape"].append(Spec(
                f"{c.name}.mu_inf", "traction-shape", base + ("mu_inf",), c.mu_inf,
                min(lo * c.mu_max / c.mu_inf, 1.0), max(c.mu_max / c.mu_inf, 1.0),
                what=f"macro-slip traction at r_g = {c.r_g:g} (at most mu_max)"))
        lo, hi = RANGES["scale"]
        out["traction-scale"].append(Spec("traction.scale", "traction-scale", tuple(mus[0]),
                                          1.0, lo, hi, follow=tuple(mus[1:]),
                                          what="factor on mu of every traction curve"))
    fr = params.friction
    if fr is not None:
        names = [n for n in FRICTION_ELEMENTS if n in fr.names]
        for level, static in (("load_c", "load_s"), ("Fc", "Fs")):
            for n in names:
                e = fr[n]
                base = ("friction", "elements", n)
                prior = getattr(e, level)
                if prior <= 0:
                    continue              # no such level in the prior: nothing to scale
                unit = "1" if level == "load_c" else ("N m" if e.kind == "rotational" else "N")
                out["friction"].append(_spec(
                    f"{n}.{level}", "friction", base + (level,), prior, *RANGES[level][n],
                    unit=unit, follow=(base + (static,),),
                    what=f"{n}: {'load-dependent' if level == 'load_c' else 'Coulomb'} level"))
                lo, hi = RANGES["static_ratio"]
                s_prior = getattr(e, static)
                ratio = s_prior / prior
                out["friction-static"].append(Spec(
                    f"{n}.{static}", "friction-static", base + (static,), s_prior,
                    min(lo / ratio, 1.0), max(hi / ratio, 1.0), unit,
                    what=f"{n}: static level over {level} (at least it)"))
    act = params.actuators
    if act is not None:
        for key, attr in DRIVES:
            a = getattr(act, attr)
            out["drives"].append(_spec(f"{key}.tau", "drives", ("actuators", key, "tau"),
                                       a.tau, *RANGES["tau"][key], unit="s",
                                       what=f"{key}: torque-loop lag"))
    return out


def resolve(text: str, params) -> list[Spec]:
    """The specs named by ``text``: comma-separated group names (``GROUPS``) and single
    parameters (``MED.mu_max``), each once, in catalogue order. ValueError (one line)
    for an unknown name or a combination that fits one thing twice."""
    cat = catalogue(params)
    by_name = {s.name: s for specs in cat.values() for s in specs}
    chosen: dict[str, Spec] = {}
    names = [w.strip() for w in (text or "").split(",") if w.strip()]
    if not names:
        raise ValueError("no group given; groups: " + ", ".join(GROUPS))
    for w in names:
        if w in cat:
            if not cat[w]:
                raise ValueError(f"group '{w}' has no parameter in these plant parameters")
            chosen.update((s.name, s) for s in cat[w])
        elif w in by_name:
            chosen[w] = by_name[w]
        else:
            raise ValueError(f"unknown group or parameter '{w}'; groups: "
                             f"{', '.join(GROUPS)}; parameters: NAME.mu_max, ... "
                             "(rig identify --list)")
    order = list(by_name)
    specs = sorted(chosen.values(), key=lambda s: order.index(s.name))
    if "traction.scale" in chosen:
        clash = [s.name for s in specs if s.name.endswith(".mu_max")]
        if clash:
            raise ValueError(f"traction.scale and {clash[0]} both set the level of mu: fit "
                             "one of them")
    return specs


def values_of(specs: list[Spec], x, params) -> dict:
    """{entry key path: value} of every entry the specs scale, at x (ln of the factors):
    the entry's value in ``params`` (the prior) times the factors that scale it."""
    from plant.params import entries

    factor: dict = {}
    for s, xi in zip(specs, x):
        f = math.exp(float(xi))
        for k in s.targets:
            factor[k] = factor.get(k, 1.0) * f
    prior = entries(params, list(factor))
    return {k: prior[k]["value"] * f for k, f in factor.items()}


# -- the fit ------------------------------------------------------------------------------

def covariance(J: np.ndarray, r: np.ndarray, blocks: list) -> tuple[np.ndarray, np.ndarray]:
    """(cov of x, mask of the parameters without information) by the sandwich of the
    module docstring (the roughness term apart); ``blocks``: slices of the rows, one per
    signal of one log."""
    n = J.shape[1]
    M = J.T @ J
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    if not w.size or w[-1] <= 0.0:
        return np.full((n, n), np.inf), np.ones(n, dtype=bool)
    keep = w > 1e-18 * w[-1]
    null = np.zeros(n, dtype=bool)
    for k in np.flatnonzero(~keep):
        null |= np.abs(V[:, k]) > 0.1
    inv_w = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    bread = (V * inv_w) @ V.T                        # M^+
    meat = np.zeros((n, n))
    m = len(r)
    dof = max(m - n, 1) / m
    for b in blocks:
        rb, Jb = r[b], J[b]
        if rb.size < 3:
            continue
        ss = float(rb @ rb)
        if ss == 0.0:
            continue
        rho = float(rb[1:] @ rb[:-1]) / ss
        rho = min(max(rho, 0.0), 0.995)
        meat += (ss / rb.size / dof) * (1 + rho) / (1 - rho) * (Jb.T @ Jb)
    cov = bread @ meat @ bread
    cov[null, :] = np.inf
    cov[:, null] = np.inf
    return cov, null


def _corr(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.outer(d, d)
    c[~np.isfinite(c)] = 0.0
    np.fill_diagonal(c, 1.0)
    return c


@dataclass
class FitResult:
    """What :func:`fit` found. Arrays are over ``specs``; ``status[i]``: "fitted" or why
    not ("not identifiable: ..."), ``se_x`` the standard error of x_i = ln f_i (inf where
    none), ``corr`` the correlations among the fitted ones (0 elsewhere)."""
    specs: list
    x: np.ndarray
    se_x: np.ndarray
    corr: np.ndarray
    status: list
    cost0: float
    cost: float
    r0: np.ndarray
    r: np.ndarray
    iterations: int = 0
    evaluations: int = 0
    rounds: int = 0
    at_bound: list = field(default_factory=list)

    @property
    def fitted(self) -> np.ndarray:
        return np.array([s == "fitted" for s in self.status], dtype=bool)

    def strongest(self, i: int) -> tuple[str | None, float]:
        """(name, correlation) of the fitted parameter most correlated with parameter i."""
        best, name = 0.0, None
        for j, s in enumerate(self.specs):
            if j != i and self.status[j] == "fitted" and abs(self.corr[i, j]) > abs(best):
                best, name = float(self.corr[i, j]), s.name
        return name, best


def fit(specs: list, evaluate, blocks: list, *, h: float = 0.02, max_nfev: int = 30,
        ftol: float = 1e-5, xtol: float = 1e-4, on_round=None) -> FitResult:
    """Fit the factors of ``specs`` (module docstring). ``evaluate(list of x arrays)`` ->
    list of residual vectors (weighted; the same length each); ``blocks``: the row slices
    of :func:`covariance`; ``on_round(text)``: progress lines."""
    from scipy.optimize import least_squares

    n = len(specs)
    lo = np.array([s.bounds[0] for s in specs])
    hi = np.array([s.bounds[1] for s in specs])
    cache: dict = {}
    count = {"evaluations": 0}

    def run(points: list) -> list:
        todo = [p for p in points if p.tobytes() not in cache]
        if todo:
            for p, r in zip(todo, evaluate(todo)):
                cache[p.tobytes()] = np.asarray(r, dtype=float)
            count["evaluations"] += len(todo)
        return [cache[p.tobytes()] for p in points]

    def jacobian(x: np.ndarray, free: np.ndarray) -> np.ndarray:
        """Forward differences at x + h (x - h at the upper bound), all points at once."""
        pts, d = [], []
        for i in np.flatnonzero(free):
            p = x.copy()
            p[i] = x[i] + h if x[i] + h <= hi[i] else x[i] - h
            pts.append(p)
            d.append(p[i] - x[i])
        r0, *rs = run([x] + pts)
        cols = [(r - r0) / di for r, di in zip(rs, d)]
        return np.column_stack(cols) if cols else np.zeros((len(r0), 0))

    x = np.zeros(n)
    r0 = run([x])[0]
    status = ["fitted"] * n
    se_x = np.full(n, np.inf)
    corr = np.zeros((n, n))
    free = np.ones(n, dtype=bool)
    # no sensitivity at all: set aside before the fit
    J0 = jacobian(x, free)
    norms = np.linalg.norm(J0, axis=0)
    top = norms.max() if norms.size else 0.0
    for k, i in enumerate(np.flatnonzero(free)):
        if not norms[k] > 1e-9 * top or norms[k] == 0.0:
            free[i] = False
            status[i] = "not identifiable: the residual does not depend on it (the logs " \
                        "never exercise it)"
    iterations = done_rounds = 0
    r = r0
    while free.any():                 # each round ends the fit or sets one aside
        done_rounds += 1
        idx = np.flatnonzero(free)

        def fun(z, idx=idx):
            p = x.copy()
            p[idx] = z
            return run([p])[0]

        def jac(z, idx=idx):
            p = x.copy()
            p[idx] = z
            mask = np.zeros(n, dtype=bool)
            mask[idx] = True
            return jacobian(p, mask)

        z = np.clip(x[idx], lo[idx], hi[idx])
        start = float(fun(z) @ fun(z))
        for _ in range(1 + RESTARTS):
            # a fresh trust region from where the last one shrank to nothing: on a
            # residual with kinks (stick-slip) the model of one region misleads the next
            sol = least_squares(fun, z, jac=jac, bounds=(lo[idx], hi[idx]), method="trf",
                                x_scale=1.0, ftol=ftol, xtol=xtol, gtol=1e-8,
                                max_nfev=max_nfev)
            iterations += int(sol.nfev)
            end = float(sol.fun @ sol.fun)
            moved = end < start * (1 - 10 * ftol)
            z, start = sol.x, min(start, end)
            if not moved:
                break
        x[idx] = z
        r = run([x])[0]
        J = jac(z)
        cov, null = covariance(J, r, blocks)
        cov = cov + _roughness(x, idx, r, J, run, h, lo, hi)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        c = _corr(cov)
        se_x[idx] = se
        corr[np.ix_(idx, idx)] = c
        # the worst violation only: the others may be its consequence (a pair that
        # shares a valley with it), and are judged again after the refit
        drop: dict[int, str] = {}
        worst = [(se[k], i) for k, i in enumerate(idx) if null[k] or not se[k] <= 1.0]
        if worst:
            s_k, i = max(worst, key=lambda w: (not math.isfinite(w[0]), w[0]))
            drop[i] = f"not identifiable: standard error {_pct(s_k)} of its value"
        else:
            pairs = [(abs(c[a, b]), a, b) for a in range(len(idx))
                     for b in range(a + 1, len(idx)) if abs(c[a, b]) > CORR_MAX]
            if pairs:
                _, a, b = max(pairs)
                worse, other = (idx[a], idx[b]) if se[a] >= se[b] else (idx[b], idx[a])
                drop[worse] = (f"not identifiable: correlation {corr[worse, other]:+.3f} with "
                               f"{specs[other].name}")
        if on_round is not None:
            on_round(f"round {done_rounds}: {len(idx)} parameters, cost {float(r0 @ r0):.6g} "
                     f"-> {float(r @ r):.6g} in {sol.nfev} steps"
                     + (f"; back to the prior: {', '.join(specs[i].name for i in drop)}"
                        if drop else ""))
        if not drop:
            break
        for i, why in drop.items():
            free[i] = False
            status[i] = why
            x[i] = 0.0
        r = run([x])[0]
    at_bound = [specs[i].name for i in np.flatnonzero(free)
                if min(x[i] - lo[i], hi[i] - x[i]) < 1e-6]
    for i in np.flatnonzero(~free):
        corr[i, :] = corr[:, i] = 0.0
        corr[i, i] = 1.0
    return FitResult(specs=list(specs), x=x, se_x=se_x, corr=corr, status=status,
                     cost0=float(r0 @ r0), cost=float(r @ r), r0=r0, r=r,
                     iterations=iterations, evaluations=count["evaluations"],
                     rounds=done_rounds, at_bound=at_bound)


def _roughness(x, idx, r, J, run, h, lo, hi) -> np.ndarray:
    """The covariance the residual's roughness gives the optimum x (module docstring): the
    Gauss-Newton optimum predicted from x - h e_i (x + 2 h e_i at a lower bound) against
    the one predicted from x, by the fit's own step (on the forward-difference J): for a
    smooth residual they agree; jumps independent between the points give sum d d^T / 2n."""
    n = len(idx)
    if not n:
        return np.zeros((0, 0))
    pts = []
    for i in idx:
        p = x.copy()
        p[i] = x[i] - h if x[i] - h >= lo[i] else min(x[i] + 2 * h, hi[i])
        pts.append(p)
    pinv = np.linalg.pinv(J)
    base = pinv @ r
    d = np.array([(pinv @ rb - base) - (p[idx] - x[idx]) for p, rb in zip(pts, run(pts))])
    return d.T @ d / (2.0 * n)


def _pct(se: float) -> str:
    """A standard error of ln f as a percentage of the value."""
    if not math.isfinite(se):
        return "unbounded"
    return f"{100 * se:.0f} %"
