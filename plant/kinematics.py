"""Kinematics of the Empact CVT: epicyclic sets, spindles, variator geometry, rigid inverses.

Why one module: the ratio controller, the state estimator and the plant must agree on how
a ratio maps to sheave positions and servo angles; they all call :class:`Kinematics`.

Coordinates (paper section 3.1) ``q = [theta_p, theta_mp, theta_arp, x_p, theta_s,
theta_ms, theta_ars, x_s, theta_d, theta_l, theta_bp, theta_bs]`` [rad, m], absolute: at
r_g = 1 with every spring unstretched all are 0 (x_p = x_s = 0, theta_mp = theta_ms = 0).

Sign conventions
----------------
* Shaft rotations theta_p, theta_s, theta_d, theta_l are positive in the driving sense.
* Eqs 1-8 hold as printed: the primary left annulus is fixed, the primary right annulus
  (the ratio ring, theta_arp) meshes directly with the secondary left annulus, which turns
  at -theta_arp; the suns on the shafts are s_lp (theta_p) and s_rs (theta_s).
* x_p, x_s are the movable-sheave displacements in their CLOSING sense, so the running
  radius grows with x on both pulleys (eq 11: R = R0 + (x + theta_b R_rigid)/(2 tan beta)).
  The paper writes eqs 9-10 in one global axial direction (Figure 2); the two movable
  sheaves sit on opposite sides of the belt, so the secondary closing sense is the
  negative global one (``axial_dir_s = -1``).  The spindle relations (eqs 9-10) therefore
  read, with pitch signs sigma_p = +1, sigma_s = -1 and axial senses d_p = +1, d_s = -1:
      x_np = x_p - d_p sigma_p s (theta_srp - theta_p) = x_p + s z theta_arp          (9)
      x_ns = x_s - d_s sigma_s s (theta_sls - theta_s) = x_s - s z (theta_arp + theta_ars) (10)
  This is what makes the design work as the paper describes: the primary servo alone
  shifts both pulleys (the rigid actuation mode of section 3.3 has theta_ars = 0 at
  r_g = 1), the secondary servo only compensates the difference of the sheave strokes,
  and the ratio ring carries s z (F_p - F_s), so the primary servo torque depends on
  kappa = F_p/F_s.  (Taking eqs 9-10 literally in closing coordinates would make
  theta_arp close both pulleys at once.)
* x_np, x_ns are the nut (thrust-bearing) deflections in the same closing sense; the
  clamping force pushes the bearing back, F_p = -k_tb,p x_np in statics.
* theta_mp > 0 shifts up (x_p grows): the worm turns at theta_worm = w theta_arp with
  w = -d_p sigma_p i_w.  theta_ms > 0 clamps (x_s grows): the chain output turns the
  secondary annulus at sigma_c theta_ms / 64 with sigma_c = d_s sigma_s.
* The pulley bending angles theta_bp, theta_bs open the wedge by theta_b * R at the running
  radius; eq 11 uses R_p0 (the nominal radius), here the rigid radius R0 + x/(2 tan beta),
  which is R_p0 at the point of linearisation.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

__all__ = ["Q_NAMES", "IDX", "N_Q", "Kinematics"]

Q_NAMES = ("theta_p", "theta_mp", "theta_arp", "x_p", "theta_s", "theta_ms", "theta_ars",
           "x_s", "theta_d", "theta_l", "theta_bp", "theta_bs")
IDX = {name: i for i, name in enumerate(Q_NAMES)}
N_Q = len(Q_NAMES)

_NEWTON_TOL = 1e-13    # m, radius step at which the Newton iterations stop
_NEWTON_MAX = 50


def _e(name: str) -> np.ndarray:
    row = np.zeros(N_Q)
    row[IDX[name]] = 1.0
    return row


class Kinematics:
    """Rigid kinematic maps of the Empact CVT for one parameter set (eqs 1-12)."""

    def __init__(self, params):
        g, act = params.geometry, params.actuation
        self.a, self.R0, self.L0, self.beta = g.a, g.R0, g.L0, g.beta
        self.s, self.z = act.s, act.z
        self.i_w, self.n_ms, self.i_pl = act.worm_ratio, act.ms_ratio, act.planetary_ratio
        self.sp, self.ss = act.spindle_sign_p, act.spindle_sign_s
        self.dp, self.ds = 1.0, act.axial_dir_s
        self.two_tan_b = 2.0 * math.tan(self.beta)
        self.c_p = self.dp * self.sp * self.s * self.z     # x_np = x_p + c_p theta_arp
        self.c_s = self.ds * self.ss * self.s * self.z     # x_ns = x_s - c_s (arp + ars)
        self.w = -self.dp * self.sp * self.i_w             # theta_worm = w theta_arp
        self.sigma_c = self.ds * self.ss                   # chain output = sigma_c th_ms/64
        self.rows = self._rows()

    # -- eqs 1-10 as linear rows over q (the same map for angles and rates) ---------------
    def _rows(self) -> dict:
        """Row vectors G with (body rate) = G @ qdot for every moving part (eqs 1-10)."""
        z = self.z
        p, arp, s, ars = _e("theta_p"), _e("theta_arp"), _e("theta_s"), _e("theta_ars")
        r = {
            # primary double epicyclic set, annulus lp fixed (eqs 1-4)
            "shaft_p": p,
            "sun_lp": p,
            "carrier_p": p / (z + 1),                                   # (1)
            "sun_rp": p - z * arp,                                      # (2)
            "planet_lp": -p / (z - 1),                                  # (3)
            "planet_rp": (-p + 2 * z * arp) / (z - 1),                  # (4)
            "annulus_rp": arp,
            # secondary set, annulus ls meshes with the ratio ring (eqs 5-8)
            "shaft_s": s,
            "sun_rs": s,
            "carrier_s": (s + z * ars) / (z + 1),                       # (5)
            "sun_ls": z * arp + s + z * ars,                            # (6)
            "planet_ls": (-2 * z * arp - s - z * ars) / (z - 1),        # (7)
            "planet_rs": (-s + z * ars) / (z - 1),                      # (8)
            "annulus_ls": -arp,
            "annulus_rs": ars,
            # actuation
            "servo_p": _e("theta_mp"),
            "worm": self.w * arp,                                       # rigid with arp
            "servo_s": _e("theta_ms"),
            "chain_out": self.sigma_c * _e("theta_ms") / self.n_ms,     # at the annulus
            "planetary_out": self.sigma_c * _e("theta_ms") / self.i_pl,  # small sprocket
            "sheave_p": _e("x_p"),
            "sheave_s": _e("x_s"),
            "motor_d": _e("theta_d"),
            "motor_l": _e("theta_l"),
            "bend_p": _e("theta_bp"),
            "bend_s": _e("theta_bs"),
        }
        # spindles (eqs 9-10): x_n = x - d sigma s (theta_sun - theta_shaft)
        r["nut_p"] = _e("x_p") - self.dp * self.sp * self.s * (r["sun_rp"] - p)   # (9)
        r["nut_s"] = _e("x_s") - self.ds * self.ss * self.s * (r["sun_ls"] - s)   # (10)
        return r

    def body_rates(self, qd) -> dict:
        """Angular [rad/s] / axial [m/s] rate of every part, from qdot (eqs 1-10)."""
        qd = np.asarray(qd, dtype=float)
        return {name: float(row @ qd) for name, row in self.rows.items()}

    def nut_positions(self, q) -> tuple[float, float]:
        """(x_np, x_ns) [m], the thrust-bearing deflections (eqs 9-10)."""
        q = np.asarray(q, dtype=float)
        return float(self.rows["nut_p"] @ q), float(self.rows["nut_s"] @ q)

    # -- variator geometry (eqs 11-12) -------------------------------------------------
    def radii(self, x_p, x_s, theta_bp=0.0, theta_bs=0.0):
        """Running radii (R_p, R_s) [m] from sheave positions and bending (eq 11)."""
        Rp_rigid = self.R0 + x_p / self.two_tan_b
        Rs_rigid = self.R0 + x_s / self.two_tan_b
        return (Rp_rigid + theta_bp * Rp_rigid / self.two_tan_b,
                Rs_rigid + theta_bs * Rs_rigid / self.two_tan_b)

    def wrap_angle(self, R_p, R_s):
        """phi = arcsin((R_p - R_s)/a) [rad] (below eq 11)."""
        return np.arcsin((R_p - R_s) / self.a)

    def wrapped_angles(self, R_p, R_s):
        """(phi_p, phi_s) = (pi + 2 phi, pi - 2 phi) [rad], belt arcs on the pulleys."""
        phi = self.wrap_angle(R_p, R_s)
        return math.pi + 2 * phi, math.pi - 2 * phi

    def belt_length(self, R_p, R_s):
        """L = 2 a cos(phi) + (pi + 2 phi) R_p + (pi - 2 phi) R_s [m] (eq 11)."""
        phi = self.wrap_angle(R_p, R_s)
        return 2 * self.a * np.cos(phi) + (math.pi + 2 * phi) * R_p + (math.pi - 2 * phi) * R_s

    def elongation(self, x_p, x_s, theta_bp=0.0, theta_bs=0.0):
        """Belt elongation dL = L - L0 [m] (eq 12)."""
        return self.belt_length(*self.radii(x_p, x_s, theta_bp, theta_bs)) - self.L0

    def length_gradient(self, R_p, R_s):
        """(dL/dR_p, dL/dR_s) = (pi + 2 phi, pi - 2 phi): dL/dphi = 0 by eq 11."""
        return self.wrapped_angles(R_p, R_s)

    def radius_gradient(self, x, theta_b=0.0):
        """(dR/dx [-], dR/dtheta_b [m]) of eq 11 at sheave position x and bending theta_b."""
        R_rigid = self.R0 + x / self.two_tan_b
        return (1.0 + theta_b / self.two_tan_b) / self.two_tan_b, R_rigid / self.two_tan_b

    # -- rigid inverse maps (belt unstretched, actuation unloaded) ----------------------
    def radii_for_ratio(self, r_g: float) -> tuple[float, float]:
        """(R_p, R_s) [m] with R_p = r_g R_s and L = L0 (eq 11 with dL = 0).

        Newton in R_s along the ray R_p = r_g R_s (dL/dR_s = r_g (pi + 2 phi) + pi - 2 phi,
        from eq 11 with dL/dphi = 0), started from the r_g = 1 solution scaled; converges
        to 1e-13 m in 3-5 steps over r_g 0.3..3. brentq is the fallback.
        """
        r = float(r_g)
        if not (0.05 < r < 20.0):
            raise ValueError(f"r_g = {r!r} is outside the variator's geometry")
        a, L0 = self.a, self.L0
        R_s = (L0 - 2 * a) / (math.pi * (1 + r))
        for _ in range(_NEWTON_MAX):
            phi = math.asin(max(-1.0, min(1.0, (r - 1) * R_s / a)))
            f = 2 * a * math.cos(phi) + (math.pi + 2 * phi) * r * R_s + (math.pi - 2 * phi) * R_s - L0
            step = f / (r * (math.pi + 2 * phi) + math.pi - 2 * phi)
            R_s -= step
            if abs(step) < _NEWTON_TOL:
                return r * R_s, R_s
        hi = a / (r + 1) * (1 - 1e-12)          # R_p + R_s < a keeps the pulleys apart
        R_s = brentq(lambda x: float(self.belt_length(r * x, x)) - L0, 1e-9, hi, xtol=1e-15)
        return r * R_s, R_s

    def sheaves_for_ratio(self, r_g: float) -> tuple[float, float]:
        """(x_p, x_s) [m] giving ratio r_g with the belt unstretched (eqs 11-12, dL = 0)."""
        R_p, R_s = self.radii_for_ratio(r_g)
        return (R_p - self.R0) * self.two_tan_b, (R_s - self.R0) * self.two_tan_b

    def ratio_from_sheaves(self, x_p, x_s, theta_bp=0.0, theta_bs=0.0):
        """Geometric ratio r_g = R_p / R_s [-] (eq 11, below eq 17)."""
        R_p, R_s = self.radii(x_p, x_s, theta_bp, theta_bs)
        return R_p / R_s

    def servo_angles_for_ratio(self, r_g: float) -> tuple[float, float]:
        """(theta_mp, theta_ms) [rad] for ratio r_g: actuation unloaded (x_np = x_ns = 0,
        worm and chain unstretched), belt unstretched (eqs 9-12)."""
        x_p, x_s = self.sheaves_for_ratio(r_g)
        return self.servo_angles_for_sheaves(x_p, x_s)

    def servo_angles_for_sheaves(self, x_p: float, x_s: float) -> tuple[float, float]:
        """(theta_mp, theta_ms) [rad] that place the sheaves at (x_p, x_s), unloaded (9-10)."""
        theta_arp = -x_p / self.c_p                    # x_np = 0
        theta_ars = x_s / self.c_s - theta_arp         # x_ns = 0
        return self.w * theta_arp, self.sigma_c * self.n_ms * theta_ars

    def ratio_from_servo(self, theta_mp: float) -> float:
        """Ratio r_g [-] from the primary servo angle, rigid and unloaded (inverse of
        servo_angles_for_ratio; the estimator calls it every cycle).

        x_p follows linearly (eq 9 with x_np = 0, worm unstretched); R_s solves eq 11 with
        dL = 0 by Newton (dL/dR_s = pi - 2 phi; L is convex in R_s so the iteration is
        monotone after one step) from R_s = 2 R0 - R_p: 2-4 steps, |error| < 1e-12 in r_g.
        """
        x_p = -self.c_p * (theta_mp / self.w)
        R_p = self.R0 + x_p / self.two_tan_b
        a, L0 = self.a, self.L0
        if not (0.0 < R_p < a):
            raise ValueError(f"theta_mp = {theta_mp!r} rad is outside the variator's geometry")
        R_s = 2 * self.R0 - R_p
        for _ in range(_NEWTON_MAX):
            phi = math.asin(max(-1.0, min(1.0, (R_p - R_s) / a)))
            f = 2 * a * math.cos(phi) + (math.pi + 2 * phi) * R_p + (math.pi - 2 * phi) * R_s - L0
            step = f / (math.pi - 2 * phi)
            R_s -= step
            if abs(step) < _NEWTON_TOL:
                break
        return R_p / R_s

    # -- derivatives along the rigid ratio path -----------------------------------------
    def radii_rates(self, r_g: float) -> tuple[float, float]:
        """(dR_p/dr_g, dR_s/dr_g) [m] along L = L0 (eq 11 differentiated)."""
        R_p, R_s = self.radii_for_ratio(r_g)
        Lp, Ls = self.length_gradient(R_p, R_s)
        dRs = -Lp * R_s / (Lp * r_g + Ls)
        return R_s + r_g * dRs, dRs

    def dx_dr(self, r_g: float) -> tuple[float, float]:
        """(dx_p/dr_g, dx_s/dr_g) [m]: converts a shift rate dx_p/dt into dr_g/dt."""
        dRp, dRs = self.radii_rates(r_g)
        return dRp * self.two_tan_b, dRs * self.two_tan_b

    def dx_p_dr(self, r_g: float) -> float:
        """dx_p/dr_g [m]; the paper shifts with dx_p/dt = 2 mm/s."""
        return self.dx_dr(r_g)[0]

    def dservo_dr(self, r_g: float) -> tuple[float, float]:
        """(dtheta_mp/dr_g, dtheta_ms/dr_g) [rad] along the rigid, unloaded path."""
        dxp, dxs = self.dx_dr(r_g)
        return self.servo_angles_for_sheaves(dxp, dxs)      # the map is linear

    def dtheta_mp_dr(self, r_g: float) -> float:
        return self.dservo_dr(r_g)[0]

    def dtheta_ms_dr(self, r_g: float) -> float:
        return self.dservo_dr(r_g)[1]

    def shift_rates(self, r_g: float, xdot_p: float) -> tuple[float, float, float]:
        """(dr_g/dt [1/s], dtheta_mp/dt, dtheta_ms/dt [rad/s]) for a sheave speed xdot_p [m/s]."""
        rdot = xdot_p / self.dx_p_dr(r_g)
        dmp, dms = self.dservo_dr(r_g)
        return rdot, dmp * rdot, dms * rdot

    # -- statics ----------------------------------------------------------------------
    @property
    def clamp_gain(self) -> float:
        """F_s per T_ms [N/(N m)], friction-free: 64 / (s z) by virtual work on eq 10."""
        return self.n_ms / abs(self.c_s)
