"""Modal analysis of the linear model: undamped modes (section 3.3, Figure 3) and the root
locus over slip (section 3.4, Figure 5).

Why: the eigenfrequencies and their movement with the belt coupling are the paper's check
of the model, and they tell a control engineer which resonances a slip or ratio loop
meets (the RHP poles where the traction slope is negative).

* :func:`undamped_modes` solves K v = w^2 M v (scipy.linalg.eigh), counts the rigid-body
  modes (w^2 below 1e-10 of the largest), and gives each spring's share of the potential
  energy of each mode, signed by elongation (+) or shortening (-) (Figure 3).
* :func:`locus` linearises the belt torque at slip nu0 (eqs 16-19): with
  F_s0 = T_s0 cos(beta) / (2 mu(nu0) R_s0) (eq 16) and c_br of eq 19, the poles of
  M qdd + (D_a + D_v) qd + K q = 0 (eq 23) are the eigenvalues of its 24 x 24 state
  matrix (scipy.linalg.eig).  At nu0 = 0 the traction slope over mu is infinite
  (mu(0) = 0, so c_br = mu'/mu T_s0 R_p0 / (R_s0 omega_p0 r_g0) diverges): the belt
  then ties omega_s = r_g0 omega_p; that limit is computed on the constrained 11-DOF
  system, and the one pole that left for -infinity is absent (22 poles).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from plant.kinematics import IDX, N_Q, Kinematics
from plant.linear import SPRINGS, LinearModel, assemble, belt_damping, belt_damping_coefficient, \
    first_order

__all__ = ["Modes", "LocusPoint", "undamped_modes", "spring_energy_shares", "locus",
           "locus_poles", "track", "coupling_track", "real_pair_merge", "rigid_belt_modes", "DEFAULT_NUS", "HIGH_HZ"]

HIGH_HZ = 100.0          # the paper's split between low and high frequency modes
_RIGID_REL = 1e-10       # w^2 below this fraction of the largest: rigid-body mode
DEFAULT_NUS = tuple(np.round(np.linspace(0.04, 0.0, 41), 6))


@dataclass(frozen=True)
class Modes:
    """Undamped modes at r_g0, ascending; the first ``rigid`` are rigid-body modes."""
    r_g0: float
    hz: np.ndarray           # (12,) frequencies [Hz] (rigid ones ~ 0)
    shapes: np.ndarray       # (12, 12) mass-normalised mode shapes, one per column
    rigid: int               # number of rigid-body modes
    energy: np.ndarray       # (12, 9) signed share of each spring (SPRINGS order) per mode

    @property
    def elastic_hz(self) -> np.ndarray:
        return self.hz[self.rigid:]

    def label(self, i: int, share: float = 0.1) -> str:
        """Springs holding at least ``share`` of mode i's energy, largest first."""
        if i < self.rigid:
            return "rigid body"
        e = np.abs(self.energy[i])
        order = [j for j in np.argsort(-e) if e[j] >= share]
        return " + ".join(SPRINGS[j] for j in order)


def spring_energy_shares(lm: LinearModel, v: np.ndarray) -> np.ndarray:
    """Signed potential-energy share of each spring (SPRINGS order) in shape v (Figure 3).

    share_j = sign(g_j v) 1/2 k_j (g_j v)^2 / V with V the total; the overall sign of v
    is chosen so that the spring with the largest share is elongated (+).
    """
    d = np.array([lm.springs[n][1] @ v for n in SPRINGS])
    k = np.array([lm.springs[n][0] for n in SPRINGS])
    e = 0.5 * k * d * d
    total = e.sum()
    if total <= 0.0:
        return np.zeros(len(SPRINGS))
    signed = np.sign(d) * e / total
    j = int(np.argmax(e))
    return signed * (1.0 if d[j] >= 0 else -1.0)


def undamped_modes(params=None, r_g0: float = 1.0, lm: LinearModel | None = None) -> Modes:
    """Undamped eigenmodes of eqs 13-14 at r_g0 (c_br = 0: the shafts are decoupled)."""
    lm = lm or assemble(params, r_g0)
    w2, V = sla.eigh(lm.K, lm.M)
    rigid = int(np.sum(w2 < _RIGID_REL * w2[-1]))
    hz = np.sqrt(np.clip(w2, 0.0, None)) / (2 * math.pi)
    energy = np.array([spring_energy_shares(lm, V[:, i]) if i >= rigid
                       else np.zeros(len(SPRINGS)) for i in range(N_Q)])
    return Modes(r_g0=lm.r_g0, hz=hz, shapes=V, rigid=rigid, energy=energy)


@dataclass(frozen=True)
class LocusPoint:
    """Poles of eq 23 at one slip: s [rad/s], sorted by imaginary then real part."""
    nu: float
    c_br: float          # N m s/rad (inf at nu = 0)
    F_s0: float          # N (inf at nu = 0)
    poles: np.ndarray    # complex


def _belt_constraint(r_g0: float, omega_ratio: float) -> np.ndarray:
    """Basis T (12 x 11) of qd with omega_ratio w_p - w_s = 0 (belt rigid, c_br = inf)."""
    g = np.zeros(N_Q)
    g[IDX["theta_p"]], g[IDX["theta_s"]] = omega_ratio, -1.0
    return sla.null_space(g[None, :])


def rigid_belt_modes(lm: LinearModel, omega_ratio: float | None = None) -> np.ndarray:
    """Undamped frequencies [Hz] with the shafts tied by the belt (the nu -> 0 limit)."""
    T = _belt_constraint(lm.r_g0, lm.r_g0 if omega_ratio is None else omega_ratio)
    w2 = sla.eigh(T.T @ lm.K @ T, T.T @ lm.M @ T, eigvals_only=True)
    return np.sqrt(np.clip(w2, 0.0, None)) / (2 * math.pi)


def _sorted(p: np.ndarray) -> np.ndarray:
    return p[np.lexsort((p.real, p.imag))]


def locus_poles(lm: LinearModel, c_br: float, omega_ratio: float) -> np.ndarray:
    """Poles [rad/s] of eq 23 with D = D_a + D_v(c_br); c_br = inf: belt rigid (22 poles)."""
    if math.isinf(c_br):
        T = _belt_constraint(lm.r_g0, omega_ratio)
        A = first_order(T.T @ lm.M @ T, T.T @ lm.D_a @ T, T.T @ lm.K @ T)
    else:
        A = first_order(lm.M, lm.D_a + belt_damping(c_br, lm.r_g0, omega_ratio), lm.K)
    return _sorted(sla.eigvals(A))


def locus(params, r_g0: float = 1.0, omega_p0: float = 100.0, T_s0: float = 200.0,
          nus=DEFAULT_NUS, lm: LinearModel | None = None) -> list[LocusPoint]:
    """Root locus over slip nu (Figure 5: nu 4 % -> 0 %, r_g0 = 1, 100 rad/s, 200 N m).

    mu and mu' come from plant/traction.py (Figure 4's curves interpolated at r_g0).
    """
    from plant import traction
    if params.traction is None:
        raise ValueError("the root locus needs the traction section of the plant parameters")
    lm = lm or assemble(params, r_g0)
    kin = Kinematics(params)
    R_p0, R_s0 = kin.radii_for_ratio(r_g0)
    beta = params.geometry.beta
    out = []
    for nu in nus:
        nu = float(nu)
        omega_ratio = r_g0 * (1.0 - nu)                             # eq 18
        mu, slope = traction.mu_and_slope(nu, r_g0, params.traction)
        if mu <= 0.0:
            c_br = F_s0 = math.inf
        else:
            F_s0 = T_s0 * math.cos(beta) / (2.0 * mu * R_s0)        # eq 16
            c_br = belt_damping_coefficient(slope, F_s0, R_p0, omega_p0, beta, r_g0)  # eq 19
        out.append(LocusPoint(nu=nu, c_br=c_br, F_s0=F_s0,
                              poles=locus_poles(lm, c_br, omega_ratio)))
    return out


def coupling_track(lm: LinearModel, start_hz: float, c_max: float = 1e5,
                   omega_ratio: float | None = None) -> list[tuple[float, complex]]:
    """Follow the pole that starts at the undamped-like pole nearest ``start_hz`` (c_br = 0)
    as the belt damping grows to c_max and then to infinity (the belt rigid).

    Steps in log c_br are halved until the followed pole is clearly the nearest one
    (nearest < 0.3 x second nearest), so close passes of two branches are not confused.
    Returns (c_br, pole [rad/s]) pairs.
    """
    ratio = lm.r_g0 if omega_ratio is None else omega_ratio
    poles = locus_poles(lm, 0.0, ratio)
    upper = poles[poles.imag > 0]
    cur = complex(upper[int(np.argmin(np.abs(upper.imag / (2 * math.pi) - start_hz)))])
    out = [(0.0, cur)]
    c, log_step = 1e-2, 0.05
    while True:
        c_next = min(c * 10 ** log_step, c_max) if out[-1][0] > 0 else c
        p = locus_poles(lm, c_next, ratio)
        d = np.sort(np.abs(p - cur))
        if d[0] > 0.3 * d[1] and log_step > 1e-4 and d[0] > 1e-9:
            log_step /= 2
            continue
        cur = complex(p[int(np.argmin(np.abs(p - cur)))])
        out.append((c_next, cur))
        c, log_step = c_next, min(0.05, log_step * 1.5)
        if c_next >= c_max:
            break
    p = locus_poles(lm, math.inf, ratio)
    out.append((math.inf, complex(p[int(np.argmin(np.abs(p - cur)))])))
    return out


def real_pair_merge(lm: LinearModel, omega_ratio: float | None = None,
                    c_range=(0.05, 200.0)) -> tuple[float, float] | None:
    """(c_br [N m s/rad], s [rad/s]) where two real low-frequency poles meet and become a
    complex pair as c_br grows (section 3.4: a rigid-body pole moving left from 0 meets the
    returning branch of the 48.9 Hz pair, "at approximately 11 Hz"). None if they don't.
    """
    ratio = lm.r_g0 if omega_ratio is None else omega_ratio
    band = 2 * math.pi * HIGH_HZ

    def real_low(c):
        p = locus_poles(lm, c, ratio)
        r = p[(np.abs(p.imag) < 1e-9 * np.maximum(1.0, np.abs(p.real)))].real
        return np.sort(r[(r < -0.5) & (r > -band)])

    cs = np.geomspace(*c_range, 60)
    counts = [len(real_low(c)) for c in cs]
    for i in range(1, len(cs)):
        if counts[i] <= counts[i - 1] - 2:
            lo, hi = cs[i - 1], cs[i]
            for _ in range(40):
                mid = math.sqrt(lo * hi)
                if len(real_low(mid)) >= counts[i - 1]:
                    lo = mid
                else:
                    hi = mid
            before, after = real_low(lo), real_low(hi)
            gone = [x for x in before if np.min(np.abs(after - x), initial=np.inf) > 1e-3 * abs(x)]
            return hi, float(np.mean(gone)) if gone else float(np.median(before))
    return None


def track(points: list[LocusPoint], start: complex) -> list[complex]:
    """Follow one pole along a locus by nearest neighbour, from the pole nearest ``start``."""
    path, cur = [], complex(start)
    for pt in points:
        cur = complex(pt.poles[int(np.argmin(np.abs(pt.poles - cur)))])
        path.append(cur)
    return path
