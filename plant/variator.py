"""Clamping forces of the pushbelt variator from belt elongation and torque (paper
section 4, eqs 24-31): tension S, compression Q, active arcs, F_p and F_s, in the four
regimes UD, UR, OD, OR, explicitly (no iteration), continuous across their boundaries.

Why: in the Empact CVT the clamping forces are not prescribed; they result from the
sheave positions (through the belt elongation dL, eq 12) and the transmitted torque.
Parameters: the ``variator:`` section of configs/plant/empact.yaml.

The model (Vroemen 2001, Kobayashi et al. 1998, as summarised in section 4)
---------------------------------------------------------------------------
theta runs along each arc in the running direction; psi = theta_exit - theta is the
angle measured back from where the belt leaves a pulley. Strand A runs from the primary
exit to the secondary entry, strand B from the secondary exit to the primary entry.
Per unit angle, with S^ = S - F_B (band tension less the bands' centrifugal force F_B):

* bands:     dS/dtheta = -/+ mu_1 S^, sliding on the elements (eq 26);
* elements:  d(Q - S)/dtheta = +/- (mu_2 / sin beta) n on an active arc, where
             n = S^ - Q - F_C is the radial force the elements press into the pulley
             (band pressure S^ inwards, compression Q and element centrifugal force F_C
             outwards). This is what eq 28 solves: Q = S^ - F_C + K_Q e^{-/+ mu_2 theta/sin beta}.
             Idle arcs: Q constant (no sliding at the pulley).
* axial:     each sheave pushes with N per flank, 2 N sin beta = n, so the clamping force
             is F = (1/(2 tan beta)) * integral of n over the wrapped angle (section 4.1.4,
             simple Coulomb model: the friction is tangential, radial slip is neglected
             as in the paper).

Band slip: the bands run at one speed, the element saddles at omega (R + delta_R) on
each pulley, so the bands slide forward on one pulley and back on the other at
v_rel = omega_p delta_R (1 - r_g). The active tension arc is the whole smaller wrap
phi_min = min(phi_p, phi_s) (and an equal arc at the exit of the larger pulley, whose
idle tension arc lies at its entry), so S^_B = S^_A e^{m phi_min} (eq 27) with the
signed, regularised coefficient m = mu_1 tanh(v_rel / v_ring): Coulomb friction whose
direction follows the band slip (U: m > 0, strand B is the tight S_1; O: m < 0, strand A
is tight), and which vanishes where the slip vanishes (r_g = 1, standstill). This makes
the four regimes one set of formulas and the forces continuous at r_g = 1.

Tension (eqs 24, 25, 27): EA dL = integral of S over the belt's material length. The
arc lengths of eq 25 are scaled by L0/L (L the length of eq 11), a 0.1 % effect that
makes the zero-torque, zero-speed limit exactly Hooke's law S = EA dL / L0, the belt
spring of the linear model. S^_A follows explicitly.

Torque (eq 29, generalised): torque balance of the belt on the primary pulley,
T_p = (Q_A - Q_B) R_p + (S_B - S_A)(R_p + delta_R). Only one strand carries
compression: D (driving), T_p >= (S_B - S_A)(R_p + delta_R): Q_0 = Q_A, the primary
builds it up (active arc phi_1 at its exit) and the secondary releases it (phi_2 at its
exit); R (reversed): Q_0 = Q_B, built on the secondary, released on the primary. The D/R
boundary is where Q_0 = 0 (the paper writes (S_1 - S_0) R_p <= T_p for UD; with the
rocking-edge offset of eq 29 the compression vanishes at (S_1 - S_0)(R_p + delta_R)).

Active arcs (eqs 30, 31 and their mirror images): building pulley
Q_0 = S^_e - F_C - (S^(phi) - F_C) e^{-k phi}, releasing pulley
Q_0 = S^(phi) - F_C - (S^_e - F_C) e^{-k phi}, k = mu_2/sin beta, S^_e at the exit,
S^(psi) = S^_e e^{c psi} on the active tension arc (c = m on the primary, -m on the
secondary) and constant beyond it. Where S^ is constant the solution is a logarithm;
on the active tension arc two exponentials remain and the paper's explicit second-order
approximation is used: each e^{lambda phi} is replaced by the quadratic 1 + b phi + d phi^2
through phi = 0, phi_r/2 and phi_r (phi_r the end of the region; b = e1(2 - e1)/(2h),
d = e1^2/(2h^2), e1 = e^{lambda h} - 1, h = phi_r/2), exact at both ends, and the quadratic
in phi is solved in closed form. ``arc_newton`` Newton steps on the exact equation may
follow (0 is the paper's explicit form). The arcs are bounded to [0, wrapped angle];
a torque beyond the grip of the full arc (macro slip) saturates Q_0 at that capacity.

Slack belt: S^_A <= 0 gives zero band tension; negative total pressure gives F = 0;
both go to zero continuously and nothing divides by zero.

Why S^ - Q and not S + Q: eq 28 has the band term with coefficient exactly 1,
Q = S^ - F_C + K_Q e^{...}; that solves the element balance only if the pulley pressure
is n = S^ - Q - F_C (a compressed curved row of elements pushes outwards, the bands pull
inwards). With it the primary needs more force under torque (kappa rises with T_p, as
measured on pushbelts), and the grip limit Q_0 < S^ follows. A sum S + Q would make
kappa fall with torque and contradict eq 28.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from plant.config import Section
from plant.jit import njit
from plant.params import param
from plant.traction import TractionParams, mu_peak_table

__all__ = ["VariatorParams", "VariatorModel", "VariatorState", "clamping_forces",
           "clamping_table", "REGIMES", "solve_arc", "arc_exact", "elongation_for_F_s"]

_PI = math.pi
REGIMES = ("UD", "UR", "OD", "OR")     # VariatorState.regime; clamping_table: the index


@dataclass(frozen=True)
class VariatorParams:
    """Belt parameters of the clamping force model.

    EA                axial stiffness of the ring package [N]
    mu_1              band-element friction coefficient [-]
    delta_R           band radius minus rocking-edge radius [m] (eq 29)
    m_belt            belt mass per length, rings + elements [kg/m]
    element_fraction  share of m_belt in the elements [-] (the rest: bands)
    v_ring            regularisation speed of the band-element slip [m/s]
    arc_newton        Newton corrections after the explicit arc approximation [-] (0: paper)
    """
    EA: float
    mu_1: float
    delta_R: float
    m_belt: float
    element_fraction: float
    v_ring: float
    arc_newton: int

    @classmethod
    def from_section(cls, sec: Section) -> "VariatorParams":
        p = cls(EA=param(sec, "EA", "N", min=1e4, max=1e9),
                mu_1=param(sec, "mu_1", "1", min=0.0, max=0.5),
                delta_R=param(sec, "delta_R", "m", min=0.0, max=0.01),
                m_belt=param(sec, "m_belt", "kg/m", min=0.0, max=20.0),
                element_fraction=param(sec, "element_fraction", "1", min=0.0, max=1.0),
                v_ring=param(sec, "v_ring", "m/s", positive=True, max=10.0),
                arc_newton=int(param(sec, "arc_newton", "1", choices=(0.0, 1.0, 2.0, 3.0))))
        sec.done()
        return p


class VariatorModel:
    """Constants of :func:`clamping_forces` for one parameter set (geometry, belt, mu_2).

    Build once: ``VariatorModel(params)`` from a PlantParams (needs its geometry,
    variator and traction), or ``VariatorModel.from_parts(variator, geometry, traction)``.
    """
    __slots__ = ("a", "L0", "beta", "two_tan_b", "sin_b", "EA", "mu_1", "dR", "m_b", "m_e",
                 "v_ring", "n_newton", "traction", "vc")

    def __init__(self, params):
        self._set(params.variator, params.geometry, params.traction)

    @classmethod
    def from_parts(cls, variator: VariatorParams, geometry, traction: TractionParams):
        self = cls.__new__(cls)
        self._set(variator, geometry, traction)
        return self

    def _set(self, v: VariatorParams, g, traction: TractionParams) -> None:
        if v is None or traction is None:
            raise ValueError("the clamping force model needs the 'variator' and 'traction' "
                             "sections of the plant parameters")
        self.a, self.L0, self.beta = g.a, g.L0, g.beta
        self.two_tan_b, self.sin_b = 2.0 * math.tan(g.beta), math.sin(g.beta)
        self.EA, self.mu_1, self.dR = v.EA, v.mu_1, v.delta_R
        self.m_e = v.m_belt * v.element_fraction
        self.m_b = v.m_belt - self.m_e
        self.v_ring, self.n_newton = v.v_ring, v.arc_newton
        self.traction = traction

    def __setattr__(self, name, value):
        # the constants also live in one array for the compiled clamping_table (order
        # _V_*), kept in step with the attributes (tests and studies change them)
        object.__setattr__(self, name, value)
        if name in _VC_NAMES and all(hasattr(self, n) for n in _VC_NAMES):
            vc = np.array([float(getattr(self, n)) for n in _VC_NAMES])
            vc.setflags(write=False)
            object.__setattr__(self, "vc", vc)


_VC_NAMES = ("a", "L0", "beta", "two_tan_b", "sin_b", "EA", "mu_1", "dR", "m_b", "m_e",
             "v_ring", "n_newton")


# positions in VariatorModel.vc
(_V_A, _V_L0, _V_BETA, _V_2TB, _V_SINB, _V_EA, _V_MU1, _V_DR, _V_MB, _V_ME, _V_VRING,
 _V_NN) = range(12)


class VariatorState(NamedTuple):
    """Result of :func:`clamping_forces` [N, rad, N/m, 1/m].

    F_p, F_s clamping forces; S_0, S_1 minimum and maximum band tension; Q_0 maximum
    compression; phi_1, phi_2 active compression arcs on the primary and secondary;
    regime "UD" | "UR" | "OD" | "OR"; dF_p_ddL, dF_s_ddL the stiffnesses d F / d dL at
    constant T_p; dF_p_dT_p, dF_s_dT_p the sensitivities to the primary torque [1/m].
    """
    F_p: float
    F_s: float
    S_0: float
    S_1: float
    Q_0: float
    phi_1: float
    phi_2: float
    regime: str
    dF_p_ddL: float
    dF_s_ddL: float
    dF_p_dT_p: float
    dF_s_dT_p: float


@njit
def arc_exact(phi: float, Se: float, c: float, phi_t: float, F_C: float, k: float,
              build: bool) -> tuple[float, float]:
    """(Q_0, dQ_0/dphi) of the exact arc relation (eqs 30-31) for an active arc phi [rad].

    Se = S^ at the exit [N], S^(psi) = Se e^{c psi} for psi <= phi_t, constant beyond;
    build: the pulley builds the compression up (eq 30) rather than releasing it (eq 31).
    """
    if phi <= phi_t:
        ec = math.exp(c * phi)
        S, dS = Se * ec, c * Se * ec
    else:
        S, dS = Se * math.exp(c * phi_t), 0.0
    ek = math.exp(-k * phi)
    if build:
        return Se - F_C - (S - F_C) * ek, -(dS - k * (S - F_C)) * ek
    return S - F_C - (Se - F_C) * ek, dS + k * (Se - F_C) * ek


@njit
def _reach(Se: float, c: float, phi_t: float, phi_w: float, F_C: float, k: float,
           build: bool, ect: float) -> tuple[float, float]:
    """(phi_hi, cap): the end of the arc range over which eqs 30-31 rise, and the
    compression the pulley can build up or release there (its grip) [rad, N].

    The relation Q_0(phi) rises from 0 at phi = 0. Where the tension falls away from the
    exit (c < 0) and the centrifugal force is large it can reach a maximum inside the
    active tension arc (d/dphi = 0 at e^{c phi} = k F_C / ((k - c) Se) when building,
    e^{(c + k) phi} = k (Se - F_C) / (-c Se) when releasing); beyond a maximum the first
    root would jump, so the range ends there and the grip is the maximum. Beyond phi_t
    (S^ constant) the relation rises while the exit-side pressure is positive.
    """
    a = Se - F_C
    phi_r = phi_t if phi_t < phi_w else phi_w
    phi_hi = -1.0
    if c < -1e-12 and Se > 1e-200:
        if build:      # arg <= 0 (no centrifugal force): no maximum
            arg = k * F_C / ((k - c) * Se)
        else:          # a <= 0: falls from the start
            arg = k * a / (-c * Se) if a > 0.0 else 1.0
        if arg > 0.0:
            x = math.log(arg) / (c if build else (c + k))
            if x < phi_r:
                phi_hi = x if x > 0.0 else 0.0
    if phi_hi < 0.0:
        if phi_t < phi_w and ((Se * ect - F_C) > 0.0 if build else a > 0.0):
            phi_hi = phi_w
        else:
            phi_hi = phi_r
    return phi_hi, arc_exact(phi_hi, Se, c, phi_t, F_C, k, build)[0]


@njit
def solve_arc(Q0: float, Se: float, c: float, phi_t: float, phi_w: float, F_C: float,
              k: float, build: bool, n_newton: int = 0) -> float:
    """Active compression arc phi in [0, phi_w] [rad] for compression Q0 [N] (eqs 30-31).

    Explicit: a logarithm where S^ is constant (psi > phi_t), else the second-order
    approximation of the exponentials (module docstring), then n_newton Newton steps on
    :func:`arc_exact`. Q0 at or above the grip (:func:`_reach`) gives the end of the range.
    """
    ect = math.exp(c * min(phi_t, phi_w))
    phi_hi, cap = _reach(Se, c, phi_t, phi_w, F_C, k, build, ect)
    if Q0 >= cap:
        return phi_hi
    return _side(Q0, Se, 1.0, c, phi_t, phi_w, F_C, k, build, n_newton, ect, phi_hi)[0]


@njit
def _side(Q0: float, Se: float, rho: float, c: float, phi_t: float, phi_w: float,
          F_C: float, k: float, build: bool, nn: int, ect: float, phi_hi: float):
    """One pulley: (phi_a, N, dN/dS^_A, dN/dQ_0) for 0 <= Q0 <= its grip (:func:`_reach`).

    N is the integral of the radial pressure n over the wrapped angle [N]; rho = Se/S^_A;
    ect = e^{c phi_t}. The partials hold the arc fixed: where the arc relation holds, n is
    continuous at the arc end, so d/dphi_a drops out.
    """
    a = Se - F_C
    # -- the active arc (solve_arc, inlined for the step loop) --
    if Q0 <= 0.0:
        phi = 0.0
    elif phi_hi > phi_t and Q0 > (a - (Se * ect - F_C) * math.exp(-k * phi_t) if build
                                  else Se * ect - F_C - a * math.exp(-k * phi_t)):
        Sc = Se * ect - F_C                    # beyond the active tension arc: exact
        ratio = (a - Q0) / Sc if build else (Sc - Q0) / a
        phi = phi_hi if ratio <= 0.0 else -math.log(ratio) / k
        phi = phi_t if phi < phi_t else (phi_hi if phi > phi_hi else phi)
    elif phi_hi > 0.0:
        phi = _arc_quadratic(Q0, Se, c, phi_hi if phi_hi < phi_t else phi_t, phi_t, F_C, k,
                             build, nn)
    else:
        phi = 0.0
    # -- the integral of n (module docstring) --
    if -1e-9 < c < 1e-9:
        E1t = phi_t
        E1a = phi if phi <= phi_t else phi_t
    else:
        E1t = (ect - 1.0) / c
        E1a = math.expm1(c * phi) / c if phi <= phi_t else E1t
    part = E1a + (ect * (phi - phi_t) if phi > phi_t else 0.0)
    rest = E1t + ect * (phi_w - phi_t) - part  # integral of S^/Se over [phi_a, phi_w]
    idle = phi_w - phi
    if build:
        e = math.expm1(k * phi) / k
        return phi, (a - Q0) * e + Se * rest - F_C * idle, rho * (e + rest), -e
    e = -math.expm1(-k * phi) / k
    return phi, a * e + Se * rest - (Q0 + F_C) * idle, rho * (e + rest), -idle


@njit
def _arc_quadratic(Q0, Se, c, phi_r, phi_t, F_C, k, build, nn):
    """The arc on the two-exponential region [0, phi_r] (0 < Q0 < f(phi_r)): the explicit
    second-order approximation, then nn Newton steps on the exact relation."""
    a = Se - F_C
    h = 0.5 * phi_r
    e1 = math.expm1((c - k if build else c) * h)
    e2 = math.expm1(-k * h)
    b1, d1 = e1 * (2.0 - e1) / (2.0 * h), e1 * e1 / (2.0 * h * h)
    b2, d2 = e2 * (2.0 - e2) / (2.0 * h), e2 * e2 / (2.0 * h * h)
    if build:      # Q0 = Se (1 - e^{(c-k) phi}) - F_C (1 - e^{-k phi})
        lin, sq = -Se * b1 + F_C * b2, -Se * d1 + F_C * d2
    else:          # Q0 = Se (e^{c phi} - 1) + (Se - F_C)(1 - e^{-k phi})
        lin, sq = Se * b1 - a * b2, Se * d1 - a * d2
    disc = lin * lin + 4.0 * sq * Q0
    if lin > 0.0 and disc >= 0.0:
        phi = 2.0 * Q0 / (lin + math.sqrt(disc))
    else:                                      # degenerate quadratic: secant through the ends
        phi = phi_r * Q0 / arc_exact(phi_r, Se, c, phi_t, F_C, k, build)[0]
    if phi > phi_r:
        phi = phi_r
    for _ in range(nn):
        ec, ek = math.exp(c * phi), math.exp(-k * phi)
        S = Se * ec
        if build:
            f, df = a - (S - F_C) * ek, (k * (S - F_C) - c * S) * ek
        else:
            f, df = S - F_C - a * ek, c * S + k * a * ek
        if df <= 0.0:
            break
        phi -= (f - Q0) / df
        phi = 0.0 if phi < 0.0 else (phi_r if phi > phi_r else phi)
    return phi


def clamping_forces(R_p: float, R_s: float, dL: float, T_p: float, omega_p: float,
                    p: VariatorModel) -> VariatorState:
    """Clamping forces from running radii R_p, R_s [m], belt elongation dL [m] (eq 12),
    primary pulley torque T_p [N m] (eq 17) and primary speed omega_p [rad/s] (section 4).
    """
    r = clamping_table(float(R_p), float(R_s), float(dL), float(T_p), float(omega_p), p.vc,
                       p.traction.table())
    return VariatorState(r[0], r[1], r[2], r[3], r[4], r[5], r[6], REGIMES[int(r[7])],
                         r[8], r[9], r[10], r[11])


@njit
def clamping_table(R_p, R_s, dL, T_p, omega_p, vc, rows):
    """:func:`clamping_forces` on the constants ``vc`` (VariatorModel.vc) and the traction
    table ``rows``: the fields of VariatorState as floats, the regime as its index in
    REGIMES. Explicit, no allocation: called every integration step."""
    a = vc[_V_A]
    sphi = (R_p - R_s) / a
    sphi = -1.0 if sphi < -1.0 else (1.0 if sphi > 1.0 else sphi)
    phi = math.asin(sphi)
    cphi = math.sqrt(1.0 - sphi * sphi)
    phi_p, phi_s = _PI + 2.0 * phi, _PI - 2.0 * phi          # wrapped angles (eq 11)
    r_g = R_p / R_s
    under = r_g <= 1.0
    phi_min = phi_p if under else phi_s
    v2 = (omega_p * R_p) ** 2                                  # belt speed squared
    F_B, F_C = vc[_V_MB] * v2, vc[_V_ME] * v2                          # centrifugal, per unit angle
    m = vc[_V_MU1] * math.tanh(omega_p * vc[_V_DR] * (1.0 - r_g) / vc[_V_VRING])
    emp = math.exp(m * phi_min)                                # S^_B / S^_A (eq 27)
    k = mu_peak_table(r_g, rows) / vc[_V_SINB]                     # mu_2 / sin(beta)

    # tension (eqs 24, 25, 27): EA dL = F_B L0 + S^_A G L0 / L
    E1m = (emp - 1.0) / m if (m > 1e-12 or m < -1e-12) else phi_min
    G = (R_p * (E1m + emp * (phi_p - phi_min)) + R_s * (E1m + (phi_s - phi_min))
         + a * cphi * (1.0 + emp))
    L = R_p * phi_p + R_s * phi_s + 2.0 * a * cphi             # eq 11
    gain = vc[_V_EA] * L / (vc[_V_L0] * G)                               # dS^_A / d dL
    SA = (dL - F_B * vc[_V_L0] / vc[_V_EA]) * gain
    if SA <= 0.0:
        SA, gain = 0.0, 0.0
    SB = SA * emp

    # compression (eq 29): T_p = (Q_A - Q_B) R_p + (S_B - S_A)(R_p + delta_R)
    ring = (emp - 1.0) * (R_p + vc[_V_DR]) / R_p                    # ring torque / (R_p S^_A)
    q = T_p / R_p - SA * ring
    drive = q >= 0.0
    # builder (b) and releaser (r): the primary exit is strand A (S^_A), the secondary's B
    if drive:
        Q0, dQ_dSA, dQ_dT = q, -ring, 1.0 / R_p
        Se_b, rho_b, c_b, w_b, Se_r, rho_r, c_r, w_r = SA, 1.0, m, phi_p, SB, emp, -m, phi_s
    else:
        Q0, dQ_dSA, dQ_dT = -q, ring, -1.0 / R_p
        Se_b, rho_b, c_b, w_b, Se_r, rho_r, c_r, w_r = SB, emp, -m, phi_s, SA, 1.0, m, phi_p
    ect_b = math.exp(c_b * phi_min)
    ect_r = math.exp(c_r * phi_min)
    hi_b, cap_b = _reach(Se_b, c_b, phi_min, w_b, F_C, k, True, ect_b)   # grip of each
    hi_r, cap_r = _reach(Se_r, c_r, phi_min, w_r, F_C, k, False, ect_r)
    cap = cap_b if cap_b < cap_r else cap_r
    if cap <= 0.0:
        Q0, dQ_dSA, dQ_dT = 0.0, 0.0, 0.0
    elif Q0 > cap:                                             # macro slip: grip saturates
        # cap is affine in S^_A at its arc: cap = alpha S^_A - F_C (1 - e^{-k phi_hi})
        # (at an interior maximum d cap/d phi = 0, so the arc's motion drops out)
        ph = hi_b if cap_b < cap_r else hi_r
        Q0, dQ_dSA, dQ_dT = cap, (cap + F_C * (1.0 - math.exp(-k * ph))) / SA, 0.0
    nn = int(vc[_V_NN])
    phi_b, Nb, dNb_S, dNb_Q = _side(Q0, Se_b, rho_b, c_b, phi_min, w_b, F_C, k, True, nn,
                                    ect_b, hi_b)
    phi_r, Nr, dNr_S, dNr_Q = _side(Q0, Se_r, rho_r, c_r, phi_min, w_r, F_C, k, False, nn,
                                    ect_r, hi_r)
    if drive:
        N_p, dNp_S, dNp_Q, phi_1, N_s, dNs_S, dNs_Q, phi_2 = Nb, dNb_S, dNb_Q, phi_b, Nr, dNr_S, dNr_Q, phi_r
    else:
        N_p, dNp_S, dNp_Q, phi_1, N_s, dNs_S, dNs_Q, phi_2 = Nr, dNr_S, dNr_Q, phi_r, Nb, dNb_S, dNb_Q, phi_b

    # clamping forces (section 4.1.4): F = integral of n / (2 tan beta)
    inv = 1.0 / vc[_V_2TB]
    if N_p > 0.0:
        F_p = N_p * inv
        dFp_ddL, dFp_dT = (dNp_S + dNp_Q * dQ_dSA) * gain * inv, dNp_Q * dQ_dT * inv
    else:
        F_p = dFp_ddL = dFp_dT = 0.0
    if N_s > 0.0:
        F_s = N_s * inv
        dFs_ddL, dFs_dT = (dNs_S + dNs_Q * dQ_dSA) * gain * inv, dNs_Q * dQ_dT * inv
    else:
        F_s = dFs_ddL = dFs_dT = 0.0
    S_A, S_B = F_B + SA, F_B + SB
    regime = (0.0 if drive else 1.0) if under else (2.0 if drive else 3.0)   # REGIMES
    if S_A <= S_B:
        return (F_p, F_s, S_A, S_B, Q0, phi_1, phi_2, regime, dFp_ddL, dFs_ddL, dFp_dT, dFs_dT)
    return (F_p, F_s, S_B, S_A, Q0, phi_1, phi_2, regime, dFp_ddL, dFs_ddL, dFp_dT, dFs_dT)


def elongation_for_F_s(R_p: float, R_s: float, F_s: float, T_p: float, omega_p: float,
                       p: VariatorModel) -> float:
    """Belt elongation dL [m] at which :func:`clamping_forces` gives secondary force F_s [N]
    (for steady-state initial conditions; Newton on dF_s/d dL, not for the step loop)."""
    if F_s <= 0.0:
        return 0.0
    dL = F_s * p.two_tan_b * p.L0 / (_PI * p.EA)              # zero-torque guess
    for _ in range(60):
        st = clamping_forces(R_p, R_s, dL, T_p, omega_p, p)
        err = st.F_s - F_s
        if abs(err) < 1e-9 * F_s:
            return dL
        slope = st.dF_s_ddL
        if slope <= 0.0:
            dL = 2.0 * dL + 1e-7
            continue
        dL -= err / slope
    raise ValueError(f"no belt elongation gives F_s = {F_s:g} N at T_p = {T_p:g} N m "
                     "(torque beyond the grip of the belt?)")
