"""Linear 12-DOF model of the Empact CVT (paper section 3.2, eqs 13-23).

Why assembled from energies: the paper gives the structure (which bodies move how, which
nine springs store energy) but not the matrices.  Each body i has a velocity map G_i (a
row over qdot, from plant/kinematics.py, eqs 1-10) and an inertia J_i, each spring j a
deformation map g_j and a stiffness k_j; then
    T = 1/2 qd^T M qd,  M = sum_i J_i G_i^T G_i                          (eq 13)
    V = 1/2 q^T K q,    K = sum_j k_j g_j g_j^T                          (eq 14)
    L_a = qd^T D_a qd,  D_a = sum_j tau_j k_j g_j g_j^T + sum_b b_b G_b^T G_b   (eq 15)
so a changed gear, spring or sign convention changes the matrices consistently, and the
per-spring maps give Figure 3's energy distribution.  Only the belt row depends on r_g0:
dL = (pi + 2 phi) dR_p + (pi - 2 phi) dR_s (eq 11 linearised, dL/dphi = 0) with
dR = (dx + R dtheta_b) / (2 tan beta) (eq 11), and its stiffness is EA / L0: a band of
tension S = EA dL / L0 (eq 24 with S uniform), the same constant the variator model of
section 4 uses, so the nonlinear clamping-force model linearises to this spring.

q = [theta_p, theta_mp, theta_arp, x_p, theta_s, theta_ms, theta_ars, x_s, theta_d,
theta_l, theta_bp, theta_bs] (COMMON.md); deviations from the operating point at r_g0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.kinematics import IDX, N_Q, Q_NAMES, Kinematics

__all__ = ["SPRINGS", "LinearModel", "assemble", "belt_damping", "belt_damping_coefficient",
           "first_order"]

# The nine elastic elements of section 3.2, in the order of Figure 3's legend.
SPRINGS = ("worm", "chain", "belt", "bearing_p", "bearing_s", "bending_p", "bending_s",
           "converter", "driveshaft")


@dataclass(frozen=True)
class LinearModel:
    """M, K, D_a at r_g0 with the pieces they were assembled from."""
    r_g0: float
    M: np.ndarray                 # (12, 12) mass matrix [kg m^2, kg]
    K: np.ndarray                 # (12, 12) stiffness matrix [N m/rad, N/m]
    D_a: np.ndarray               # (12, 12) damping matrix of eq 15
    springs: dict                 # name -> (k, g): V_j = 1/2 k (g . q)^2
    bodies: dict                  # name -> (J, G): T_i = 1/2 J (G . qd)^2
    dampers: dict                 # name -> (c, g): L = c (g . qd)^2
    q_names: tuple = Q_NAMES

    def spring_energies(self, q) -> dict:
        """Elastic energy 1/2 k (g . q)^2 of each spring [J] at deviation q."""
        q = np.asarray(q, dtype=float)
        return {name: 0.5 * k * float(g @ q) ** 2 for name, (k, g) in self.springs.items()}


def _e(name: str) -> np.ndarray:
    row = np.zeros(N_Q)
    row[IDX[name]] = 1.0
    return row


def _bodies(params, kin: Kinematics) -> dict:
    """name -> (inertia, velocity row); all four epicyclic sets have equal dimensions."""
    J = params.inertia
    r = kin.rows
    n = J.n_planets
    orbit = 2 * n * J.m_planet * (J.r_sun * (kin.z + 1) / 2) ** 2   # two sets per carrier
    return {
        # primary driveline and epicyclic set (eqs 1-4)
        "motor_d": (J.J_d, r["motor_d"]),
        "shaft_p": (J.J_p, r["shaft_p"]),
        "sun_lp": (J.J_sun, r["sun_lp"]),
        "sun_rp": (J.J_sun + J.J_spindle, r["sun_rp"]),
        "carrier_p": (J.J_carrier, r["carrier_p"]),
        "orbit_p": (orbit, r["carrier_p"]),
        "planets_lp": (n * J.J_planet, r["planet_lp"]),
        "planets_rp": (n * J.J_planet, r["planet_rp"]),
        "ring_p": (J.J_ring_p, r["annulus_rp"]),
        "worm": (J.J_worm, r["worm"]),
        "servo_p": (J.J_mp, r["servo_p"]),
        # secondary driveline and epicyclic set (eqs 5-8)
        "shaft_s": (J.J_s, r["shaft_s"]),
        "sun_rs": (J.J_sun, r["sun_rs"]),
        "sun_ls": (J.J_sun + J.J_spindle, r["sun_ls"]),
        "carrier_s": (J.J_carrier, r["carrier_s"]),
        "orbit_s": (orbit, r["carrier_s"]),
        "planets_ls": (n * J.J_planet, r["planet_ls"]),
        "planets_rs": (n * J.J_planet, r["planet_rs"]),
        "annulus_ls": (J.J_annulus, r["annulus_ls"]),
        "ring_s": (J.J_ring_s, r["annulus_rs"]),
        "sprocket": (J.J_sprocket, r["planetary_out"]),
        "planetary": (J.J_planetary, r["servo_s"]),
        "servo_s": (J.J_ms, r["servo_s"]),
        "motor_l": (J.J_l, r["motor_l"]),
        # translating parts (eqs 9-10) and pulley bending
        "sheave_p": (J.m_sheave_p, r["sheave_p"]),
        "nut_p": (J.m_nut, r["nut_p"]),
        "sheave_s": (J.m_sheave_s, r["sheave_s"]),
        "nut_s": (J.m_nut, r["nut_s"]),
        "bend_p": (J.J_bend_p, r["bend_p"]),
        "bend_s": (J.J_bend_s, r["bend_s"]),
    }


def _belt_row(kin: Kinematics, r_g0: float) -> np.ndarray:
    """d(dL)/dq at the unstretched belt of ratio r_g0 (eqs 11-12 linearised)."""
    x_p, x_s = kin.sheaves_for_ratio(r_g0)
    R_p, R_s = kin.radii(x_p, x_s)
    L_Rp, L_Rs = kin.length_gradient(R_p, R_s)
    dRp_dx, dRp_db = kin.radius_gradient(x_p)
    dRs_dx, dRs_db = kin.radius_gradient(x_s)
    g = np.zeros(N_Q)
    g[IDX["x_p"]], g[IDX["theta_bp"]] = L_Rp * dRp_dx, L_Rp * dRp_db
    g[IDX["x_s"]], g[IDX["theta_bs"]] = L_Rs * dRs_dx, L_Rs * dRs_db
    return g


def _belt_EA(params) -> float:
    """EA of the bands [N]: the one value the variator model (eq 24) uses too."""
    if params.variator is None:
        raise ValueError("the belt spring needs EA from the variator section of the plant "
                         "parameters")
    return params.variator.EA


def _springs(params, kin: Kinematics, r_g0: float) -> dict:
    """name -> (k, g) for the nine springs of eq 14, g the deformation per unit q."""
    k, r, dl = params.stiffness, kin.rows, params.driveline
    return {
        "worm": (k.k_worm, r["servo_p"] - r["worm"]),                  # M_p -> worm
        "chain": (k.k_chain, r["chain_out"] - r["annulus_rs"]),        # M_s/64 -> ring
        "belt": (_belt_EA(params) / kin.L0, _belt_row(kin, r_g0)),     # on dL (11-12)
        "bearing_p": (k.k_bearing_p, r["nut_p"]),                      # x_np (9)
        "bearing_s": (k.k_bearing_s, r["nut_s"]),                      # x_ns (10)
        "bending_p": (k.k_bend_p, r["bend_p"]),
        "bending_s": (k.k_bend_s, r["bend_s"]),
        "converter": (k.k_tc, r["motor_d"] - r["shaft_p"]),            # lock-up
        "driveshaft": (k.k_ds, r["shaft_s"] / dl.final_drive_ratio
                       - r["motor_l"] / dl.fixed_gear_ratio),
    }


def _dampers(params, springs: dict, kin: Kinematics) -> dict:
    """name -> (c, g): spring dampers c = tau k on the same g, and body viscosity."""
    d, r = params.damping, kin.rows
    tau = {"worm": d.tau_worm, "chain": d.tau_chain, "belt": d.tau_belt,
           "bearing_p": d.tau_bearing, "bearing_s": d.tau_bearing, "bending_p": d.tau_bend,
           "bending_s": d.tau_bend, "converter": d.tau_tc, "driveshaft": d.tau_ds}
    out = {name: (tau[name] * k, g) for name, (k, g) in springs.items()}
    out.update({
        "visc_d": (d.b_d, r["motor_d"]), "visc_l": (d.b_l, r["motor_l"]),
        "visc_p": (d.b_p, r["shaft_p"]), "visc_s": (d.b_s, r["shaft_s"]),
        "visc_mp": (d.b_mp, r["servo_p"]), "visc_ms": (d.b_ms, r["servo_s"]),
        "spindle_p": (d.b_spindle, r["sun_rp"] - r["shaft_p"]),
        "spindle_s": (d.b_spindle, r["sun_ls"] - r["shaft_s"]),
    })
    return out


def _quadratic(terms) -> np.ndarray:
    """sum_i w_i g_i g_i^T for (w, g) pairs, as one matrix product."""
    w = np.array([t[0] for t in terms])
    G = np.array([t[1] for t in terms])
    return (G.T * w) @ G


def assemble(params, r_g0: float = 1.0, kin: Kinematics | None = None) -> LinearModel:
    """M, K, D_a (eqs 13-15) linearised at ratio r_g0 with the belt unstretched."""
    kin = kin or Kinematics(params)
    bodies = _bodies(params, kin)
    springs = _springs(params, kin, float(r_g0))
    dampers = _dampers(params, springs, kin)
    return LinearModel(r_g0=float(r_g0), M=_quadratic(bodies.values()),
                       K=_quadratic(springs.values()), D_a=_quadratic(dampers.values()),
                       springs=springs, bodies=bodies, dampers=dampers)


def belt_damping_coefficient(mu_slope: float, F_s0: float, R_p0: float, omega_p0: float,
                             beta: float, r_g0: float) -> float:
    """c_br = 2 mu'(nu0, r_g0) F_s0 R_p0 / (omega_p0 cos(beta) r_g0) [N m s/rad] (eq 19)."""
    return 2.0 * mu_slope * F_s0 * R_p0 / (omega_p0 * math.cos(beta) * r_g0)


def belt_damping(c_br: float, r_g0: float, omega_ratio: float | None = None) -> np.ndarray:
    """D_v of eq 22: the Hessian of Q = 1/2 c_br (omega_ratio w_p - w_s)^2 (eq 20).

    omega_ratio = omega_s0/omega_p0 = r_g0 (1 - nu0) (eq 18); default r_g0 (no slip).
    Rank one between theta_p and theta_s, indefinite when c_br < 0.
    """
    g = np.zeros(N_Q)
    g[IDX["theta_p"]] = r_g0 if omega_ratio is None else omega_ratio
    g[IDX["theta_s"]] = -1.0
    return c_br * np.outer(g, g)


def first_order(M: np.ndarray, D: np.ndarray, K: np.ndarray) -> np.ndarray:
    """State matrix A of x = [q, qd] for M qdd + D qd + K q = 0 (eq 23)."""
    n = M.shape[0]
    Minv_K = np.linalg.solve(M, K)
    Minv_D = np.linalg.solve(M, D)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-Minv_K, -Minv_D]])
