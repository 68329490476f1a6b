"""Traction coefficient mu(nu, r_g), belt slip and belt torque (paper eqs 16-18, Figure 4).

Why: the belt torque couples the primary and secondary shafts; its slope in slip is the
belt damping c_br of eq 19 (the root locus of Figure 5) and the stiffness that the
integrator must treat implicitly. Parameters: the ``traction:`` section of
configs/plant/empact.yaml.

The fit (Figure 4 shows measured curves at LOW 0.4, MED 1.1 and OD 2.26 from Bonsen et
al. 2003, at omega_p = 225 rad/s; the paper's simulation used look-up tables). Per curve,
with x = |nu| and t = x / nu_max:

* micro-slip, x <= nu_max: mu = mu_max p(t), p(t) = k t + (3 - 2k) t^2 + (k - 2) t^3,
  the cubic with p(0) = 0, p'(0) = k (k_micro: slope mu'(0) = k mu_max / nu_max),
  p(1) = 1, p'(1) = 0; p'(t) = (1 - t)(k + (6 - 3k) t) >= 0 for 1 <= k <= 3, so it rises
  monotonically to the maximum mu_max at nu_max.
* macro-slip, x > nu_max: mu = mu_inf + (mu_max - mu_inf) / (1 + u^2), u = (x - nu_max)/nu_w:
  flat for mu_inf = mu_max (LOW), falling towards mu_inf otherwise (MED, OD: mu' < 0, the
  unstable region of section 3.4). Slope zero on both sides of nu_max: mu is C1.
* odd in nu: mu(-nu) = -mu(nu) (traction opposes the sliding), |mu| <= mu_max.

Between curves mu and mu' are interpolated linearly in r_g (clamped outside the first
and last curve), as a look-up table over ratio would be; mu stays C1 in nu and C0 in r_g.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.config import Section
from plant.jit import njit
from plant.params import param

__all__ = ["TractionCurve", "TractionParams", "mu", "dmu_dnu", "mu_and_slope", "mu_peak",
           "slip", "slip_partials", "belt_torque", "SCALE_MIN", "SCALE_MAX"]

# Range of TractionParams.scale [-]: below 0.1 the belt transmits next to nothing (the
# gross_slip fault covers a loss of traction); above 2 mu would pass 0.2, beyond any
# pushbelt in oil.
SCALE_MIN, SCALE_MAX = 0.1, 2.0


@dataclass(frozen=True)
class TractionCurve:
    """One measured traction curve of Figure 4, fitted analytically (see :func:`mu`).

    r_g       ratio of the measurement [-]
    mu_max    maximum traction coefficient [-]
    nu_max    slip at the maximum [-]
    k_micro   slope at nu = 0 in units of mu_max/nu_max [-], 1 < k_micro <= 3
    mu_inf    macro-slip asymptote [-] (= mu_max: flat; < mu_max: falling, unstable)
    nu_w      width of the macro-slip decay [-]
    """
    name: str
    r_g: float
    mu_max: float
    nu_max: float
    k_micro: float
    mu_inf: float
    nu_w: float

    @classmethod
    def from_section(cls, name: str, sec: Section) -> "TractionCurve":
        c = cls(name=name,
                r_g=param(sec, "r_g", "1", min=0.1, max=10.0),
                mu_max=param(sec, "mu_max", "1", positive=True, max=1.0),
                nu_max=param(sec, "nu_max", "1", positive=True, max=0.5),
                k_micro=param(sec, "k_micro", "1", min=1.0, max=3.0),
                mu_inf=param(sec, "mu_inf", "1", min=0.0, max=1.0),
                nu_w=param(sec, "nu_w", "1", positive=True, max=1.0))
        if c.mu_inf > c.mu_max:
            raise sec.error("mu_inf", f"must be <= mu_max = {c.mu_max:g} (the maximum is the "
                                      f"maximum), got {c.mu_inf:g}")
        sec.done()
        return c


@dataclass(frozen=True)
class TractionParams:
    """Traction curves ordered by r_g, the slip regularisation speed omega_eps [rad/s], and
    the belt's traction scale [-].

    ``scale`` multiplies every curve's mu in eq 16 of the simulated belt (plant/model.py):
    this belt's traction relative to the measured curves of Figure 4 (oil, temperature,
    wear; 1 = the curves), in [SCALE_MIN, SCALE_MAX]. The functions of this module (mu,
    mu_peak, ...) are the curves themselves, which is what the controllers' model of the
    belt uses (slip control): a run with scale != 1 asks how the controllers cope with a
    belt that is not the one they were designed for. Optional in the file (default 1).
    """
    curves: tuple
    omega_eps: float
    scale: float = 1.0

    @classmethod
    def from_section(cls, sec: Section) -> "TractionParams":
        omega_eps = param(sec, "omega_eps", "rad/s", positive=True, max=100.0)
        scale = (param(sec, "scale", "1", min=SCALE_MIN, max=SCALE_MAX)
                 if sec.has("scale") else 1.0)
        curves = tuple(TractionCurve.from_section(n, s) for n, s in sec.sections("curves"))
        if not curves:
            raise sec.error("curves", "needs at least one traction curve")
        for c0, c1 in zip(curves, curves[1:]):
            if not c1.r_g > c0.r_g:
                raise sec.error("curves", f"curves must be listed by increasing r_g: "
                                          f"{c1.name} (r_g {c1.r_g:g}) after {c0.name} "
                                          f"(r_g {c0.r_g:g})")
        sec.done()
        return cls(curves=curves, omega_eps=omega_eps, scale=scale)

    def __post_init__(self):
        # The curves as one float array for the compiled functions: a row per curve,
        # columns r_g, mu_max, nu_max, k_micro, mu_inf, nu_w (see table()).
        rows = np.array([(c.r_g, c.mu_max, c.nu_max, c.k_micro, c.mu_inf, c.nu_w)
                         for c in self.curves], dtype=float).reshape(-1, 6)
        rows.setflags(write=False)
        object.__setattr__(self, "_rows", rows)

    def table(self) -> np.ndarray:
        """The curves as a read-only (n, 6) array [r_g, mu_max, nu_max, k_micro, mu_inf,
        nu_w], the form the compiled model functions take."""
        return self._rows


@njit
def _curve(x: float, rows, i: int):
    """(mu, dmu/dx) of curve i of ``rows`` at x = |nu| >= 0 (fit in the module docstring)."""
    mu_max, nu_max, k, mu_inf, nu_w = rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4], rows[i, 5]
    if x <= nu_max:
        t = x / nu_max
        return (mu_max * t * (k + t * ((3.0 - 2.0 * k) + t * (k - 2.0))),
                mu_max / nu_max * (1.0 - t) * (k + (6.0 - 3.0 * k) * t))
    u = (x - nu_max) / nu_w
    g = 1.0 / (1.0 + u * u)
    drop = mu_max - mu_inf
    return mu_inf + drop * g, -2.0 * drop * u * g * g / nu_w


@njit
def mu_slope_table(nu: float, r_g: float, rows):
    """:func:`mu_and_slope` on the curve table ``rows`` (TractionParams.table())."""
    x = nu if nu >= 0.0 else -nu
    n = rows.shape[0]
    if r_g <= rows[0, 0] or n == 1:
        m, d = _curve(x, rows, 0)
    elif r_g >= rows[n - 1, 0]:
        m, d = _curve(x, rows, n - 1)
    else:
        i = 1
        while r_g > rows[i, 0]:
            i += 1
        w = (r_g - rows[i - 1, 0]) / (rows[i, 0] - rows[i - 1, 0])
        m0, d0 = _curve(x, rows, i - 1)
        m1, d1 = _curve(x, rows, i)
        m, d = m0 + w * (m1 - m0), d0 + w * (d1 - d0)
    if nu >= 0.0:
        return m, d
    return -m, d


def mu_and_slope(nu: float, r_g: float, p: TractionParams) -> tuple[float, float]:
    """(mu, dmu/dnu) [-] at slip nu [-] and ratio r_g [-] (Figure 4 fit, module docstring).

    mu feeds eq 16; dmu/dnu is mu' of eq 19 (c_br) and the Jacobian of the belt torque.
    """
    return mu_slope_table(float(nu), float(r_g), p._rows)


def mu(nu: float, r_g: float, p: TractionParams) -> float:
    """Traction coefficient mu(nu, r_g) [-] (eq 16, Figure 4)."""
    return mu_and_slope(nu, r_g, p)[0]


def dmu_dnu(nu: float, r_g: float, p: TractionParams) -> float:
    """Slope of the traction curve mu'(nu, r_g) [-] (eq 19), analytic."""
    return mu_and_slope(nu, r_g, p)[1]


@njit
def mu_peak_table(r_g: float, rows) -> float:
    """:func:`mu_peak` on the curve table ``rows`` (TractionParams.table())."""
    n = rows.shape[0]
    if r_g <= rows[0, 0] or n == 1:
        return rows[0, 1]
    if r_g >= rows[n - 1, 0]:
        return rows[n - 1, 1]
    i = 1
    while r_g > rows[i, 0]:
        i += 1
    w = (r_g - rows[i - 1, 0]) / (rows[i, 0] - rows[i - 1, 0])
    return rows[i - 1, 1] + w * (rows[i, 1] - rows[i - 1, 1])


def mu_peak(r_g: float, p: TractionParams) -> float:
    """mu_max at ratio r_g [-], interpolated like the curves (section 4: mu_2 = max(mu)).

    The maximum of the interpolated curve can lie slightly below this (the curves peak at
    different slips); the clamping model only needs the element-pulley friction level.
    """
    return mu_peak_table(float(r_g), p._rows)


def slip(omega_p: float, omega_s: float, r_g: float, p: TractionParams) -> float:
    """Belt slip nu [-] (eq 18), regularised near omega_p = 0.

    nu = (r_g omega_p - omega_s) / (r_g D), D = sqrt(omega_p^2 + omega_eps^2) [rad/s].
    For |omega_p| >> omega_eps this is eq 18, nu = 1 - omega_s / (r_g omega_p), to
    (omega_eps/omega_p)^2 / 2 relative (2e-5 at 2 rad/s and 300 rad/s). The denominator
    is the speed magnitude, so the sign of nu is that of the sliding velocity in either
    running direction, and at standstill the belt acts as a stiff viscous coupling
    (slope 1/(r_g omega_eps)) instead of a division by zero.
    """
    D = math.sqrt(omega_p * omega_p + p.omega_eps * p.omega_eps)
    return (r_g * omega_p - omega_s) / (r_g * D)


def slip_partials(omega_p: float, omega_s: float, r_g: float,
                  p: TractionParams) -> tuple[float, float, float, float]:
    """(nu, dnu/domega_p [s/rad], dnu/domega_s [s/rad], dnu/dr_g [-]) of :func:`slip`."""
    return slip_partials_eps(float(omega_p), float(omega_s), float(r_g), p.omega_eps)


@njit
def slip_partials_eps(omega_p: float, omega_s: float, r_g: float, omega_eps: float):
    """:func:`slip_partials` with the regularisation speed omega_eps [rad/s] given."""
    D2 = omega_p * omega_p + omega_eps * omega_eps
    D = math.sqrt(D2)
    rel = r_g * omega_p - omega_s
    nu = rel / (r_g * D)
    return nu, 1.0 / D - nu * omega_p / D2, -1.0 / (r_g * D), omega_s / (r_g * r_g * D)


def belt_torque(nu: float, r_g: float, F_s: float, R_s: float, beta: float,
                p: TractionParams) -> tuple[float, float, float]:
    """(T_s, T_p, dT_s/dnu) [N m]: T_s = 2 mu(nu, r_g) F_s R_s / cos(beta) (eq 16),
    T_p = r_g T_s (eq 17, variator torque loss neglected as in the paper).

    F_s [N] secondary clamping force, R_s [m] secondary running radius, beta [rad] wedge
    angle. dT_s/dnu = 2 mu' F_s R_s / cos(beta) gives c_br (eq 19) with dnu/domega.
    """
    return belt_torque_table(float(nu), float(r_g), float(F_s), float(R_s), float(beta), p._rows)


@njit
def belt_torque_table(nu: float, r_g: float, F_s: float, R_s: float, beta: float, rows):
    """:func:`belt_torque` on the curve table ``rows`` (TractionParams.table())."""
    m, d = mu_slope_table(nu, r_g, rows)
    g = 2.0 * F_s * R_s / math.cos(beta)
    T_s = g * m
    return T_s, r_g * T_s, g * d
