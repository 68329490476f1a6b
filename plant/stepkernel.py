"""The compiled step of plant/model.py: belt and variator, LuGre friction, the linearly
implicit theta step with its tangent bookkeeping and Newton corrections.

Why a separate module: plant/model.py's Plant owns the parameters, the set-up and the
outputs; this is the per-step arithmetic it calls, in numba's nopython mode
(plant/jit.py), on flat float arrays whose layouts are the constants below. The method
(tangents, tolerances, prediction, skipping, Newton) is documented in plant/model.py's
module docstring and Plant.step; each function here names the equations it evaluates.

Array layouts (all float64):

* E, a belt evaluation (:func:`belt_eval`), N_E values:
  E_FB..+6   generalised forces on (theta_p, theta_s, x_p, theta_bp, x_s, theta_bs) in
             that order (-T_p, T_s, -g F_p,d ...),
  E_TAN..+24 the tangent scalars: r_g, dT_s/domega_p, dT_s/domega_s, dT_s/dq (4),
             dT_p/dq (4), dF_p/d dL, dF_s/d dL, dF_p/dT_p, dF_s/dT_p, g (4), ell (4), tau,
             with q = (x_p, theta_bp, x_s, theta_bs),
  E_OUT..+23 the variator state (VariatorState fields, regime as its index), then nu,
             T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, phi_p, phi_s.
* KC, model constants (K_*); ST, scalar state (S_*); FC / FS one row per friction
  element, constants (F_*) and state (Z_*); BAND the refactorisation band, 3 per scalar
  (reference, lower, upper bound of the change).
"""
from __future__ import annotations

import math

import numpy as np

from plant.integrator import factor_into
from plant.jit import njit
from plant.friction import lugre_core
from plant.traction import belt_torque_table, mu_slope_table, slip_partials_eps
from plant.variator import clamping_table

# coordinates (plant/kinematics.py Q_NAMES)
_TP, _TMP, _ARP, _XP, _TS, _TMS, _ARS, _XS, _TD, _TL, _BP, _BS = range(12)
NQ = 12

# E layout
E_FB, E_TAN, E_OUT = 0, 6, 30
N_E = 53
_T_RG, _T_WP, _T_WS, _T_DTQ, _T_DTPQ, _T_KP, _T_KS, _T_SP, _T_SS, _T_G, _T_ELL, _T_TAU = (
    6, 7, 8, 9, 13, 17, 18, 19, 20, 21, 25, 29)
_O_VS = 30                      # VariatorState: F_p, F_s, S_0, S_1, Q_0, phi_1, phi_2, regime, ...
(_O_NU, _O_TS, _O_TP, _O_FP, _O_FS, _O_RG, _O_RP, _O_RS, _O_DL, _O_LP, _O_LS) = range(42, 53)

# KC: model constants
(K_H, K_WD, K_WK, K_WKV, K_THETA, K_R0, K_2TB, K_A, K_2A, K_L0, K_TAU, K_BETA, K_COSB,
 K_INVW, K_INVGAIN, K_CP, K_CS, K_EPS) = range(18)
K_FLOOR = 18                    # 8 floors of the tangent tolerances (Plant._init_tolerances)
# end stops (params.Stops): x_p and x_s bounds [m], stiffness [N/m], damping [N s/m]
K_XP_LO, K_XP_HI, K_XS_LO, K_XS_HI, K_KSTOP, K_CSTOP = range(26, 32)
N_KC = 32

# ST: scalar state
(S_T, S_WSLIP, S_TP, S_GROSS, S_SKIPOK, S_SKIPPED, S_NEWTON, S_NFACTOR, S_HASE,
 S_HAST0, S_STOP_P, S_STOP_S) = range(12)
N_ST = 12                       # S_STOP_*: 1 while that sheave is on an end stop

# FC: friction constants per element; F_KC..+11 lugre_constants
(F_I0, F_C0, F_I1, F_C1, F_LOAD) = range(5)
F_KC = 5
F_INVK, F_GS0, F_GS1, F_S2, F_DS, F_ZM0, F_ZM1 = range(16, 23)
N_FC = 23
# FS: friction state per element
(Z_Z, Z_M, Z_LOW, Z_MHI, Z_MLO, Z_ZN, Z_DF, Z_N, Z_CV, Z_CW, Z_CN, Z_CZN, Z_CF, Z_CDF,
 Z_WF) = range(15)
N_FS = 15

# tolerances (plant/model.py step docstring and _init_tolerances)
TANGENT_TOL = 0.02      # refactorise when a tangent moved by 2 % of its weight
_TOLS = (TANGENT_TOL, TANGENT_TOL, TANGENT_TOL, TANGENT_TOL, 0.25, 0.25, 0.25)
TOL_DOWN = 0.2          # c_br, a_p, k_p, k_s may fall by this much (over-estimating is safe)
TOL_FRICTION = 0.05     # a LuGre tangent may rise this much above its matrix value
TOL_RG = 0.03           # ratio change that renews the geometry of the tangent
NEWTON_MAX = 12          # Newton corrections of a step at most
NEWTON_TOL_F = 5.0      # N: a clamping force this far off its linear prediction ...
NEWTON_TOL_T = 0.05     # N m: ... or the belt torque this far (plus NEWTON_REL of it)
NEWTON_REL = 1e-3
SKIP_FRAC = 0.25        # a prediction this good lets the next step skip the evaluation,
SKIP_MIN_F = 500.0      # N: if the belt is clamped (a slack belt may close in a step),
SKIP_MAX_NU = 0.005     # in micro-slip (the traction curves peak at 1.75-3.5 %),
SKIP_ARC = 0.8          # and the active arcs short of the wrapped angles,
SKIP_MIN_Q = 50.0       # N: and away from the D/R boundary (Q_0 = 0), in the same regime;
SKIP_RUN = 1            # evaluations skipped in a row at most
STEP_OK, STEP_UNCONVERGED, STEP_FAILED = 0, 1, 2   # step_kernel's result


@njit
def belt_eval(q, v, T_pred, gross, KC, VC, TR, E):
    """Belt and variator at (q, v) into E (module docstring): eqs 11-12 (geometry), 24-31
    (clamping forces at the predicted primary torque T_pred, then one linear pass of the
    fixed point T_p = r_g T_s(F_s(T_p)) with the variator's dF/dT_p), 16-18 (belt torque
    and slip) and the exact tangents of the six block rows. ``gross`` scales mu."""
    # variator geometry (eqs 11-12), the expressions of plant/kinematics.py
    b_p, b_s = q[_BP], q[_BS]
    tb = KC[K_2TB]
    R_p, R_s, Rp_r, Rs_r = _radii(q, KC)
    phi = math.asin((R_p - R_s) / KC[K_A])
    L_p, L_s = math.pi + 2 * phi, math.pi - 2 * phi
    dL = KC[K_2A] * math.cos(phi) + L_p * R_p + L_s * R_s - KC[K_L0]
    Rp_x, Rp_b = (1.0 + b_p / tb) / tb, Rp_r / tb
    Rs_x, Rs_b = (1.0 + b_s / tb) / tb, Rs_r / tb
    r_g = R_p / R_s

    w_p, w_s = v[_TP], v[_TS]
    vs = clamping_table(R_p, R_s, dL, T_pred, w_p, VC, TR)
    Fs0, Fp0 = vs[1], vs[0]
    kp, ks, sp, ss = vs[8], vs[9], vs[10], vs[11]

    # belt torque (eqs 16-18): T_s = B F_s with B = 2 mu R_s / cos(beta)
    nu, nu_p, nu_s, nu_r = slip_partials_eps(w_p, w_s, r_g, KC[K_EPS])
    T_s0, _, A = belt_torque_table(nu, r_g, Fs0, R_s, KC[K_BETA], TR)
    if Fs0 > 0.0:
        B = T_s0 / Fs0
    else:
        B = 2.0 * R_s / KC[K_COSB] * mu_slope_table(nu, r_g, TR)[0]
    B *= gross
    A *= gross
    G = 1.0 / (1.0 - B * ss * r_g)               # the T_p -> F_s -> T_s loop
    T_s = G * B * (Fs0 - ss * T_pred)
    T_p = r_g * T_s
    F_p = Fp0 + sp * (T_p - T_pred)
    F_s = Fs0 + ss * (T_p - T_pred)
    if F_p < 0.0:
        F_p = 0.0
    if F_s < 0.0:
        F_s = 0.0

    # tangents: dT_s = G (A dnu + B dF_s|_T + B ss T_s dr_g + T_s/R_s dR_s), dnu from eq 18
    g0, g1, g2, g3 = tb * Rp_x, tb * Rp_b, tb * Rs_x, tb * Rs_b
    l0, l1, l2, l3 = L_p * Rp_x, L_p * Rp_b, L_s * Rs_x, L_s * Rs_b
    iRs = 1.0 / R_s
    GA = G * A
    dTw_p, dTw_s = GA * nu_p, GA * nu_s
    cq = G * (A * nu_r + B * ss * T_s) * iRs
    ck = G * B * ks
    cR = G * T_s * iRs
    cs = cR - cq * r_g
    q0, q1, q2, q3 = cq * Rp_x + ck * l0, cq * Rp_b + ck * l1, cs * Rs_x + ck * l2, cs * Rs_b + ck * l3
    ti = T_s * iRs
    tr = ti * r_g
    p0, p1, p2, p3 = (r_g * q0 + ti * Rp_x, r_g * q1 + ti * Rp_b,
                      r_g * q2 - tr * Rs_x, r_g * q3 - tr * Rs_b)
    dLdot = l0 * v[_XP] + l1 * v[_BP] + l2 * v[_XS] + l3 * v[_BS]
    tau = KC[K_TAU]
    Fp_d = F_p + tau * kp * dLdot                # incl. the belt's internal damping
    Fs_d = F_s + tau * ks * dLdot
    E[0], E[1], E[2], E[3], E[4], E[5] = -T_p, T_s, -g0 * Fp_d, -g1 * Fp_d, -g2 * Fs_d, -g3 * Fs_d
    E[_T_RG], E[_T_WP], E[_T_WS] = r_g, dTw_p, dTw_s
    E[9], E[10], E[11], E[12] = q0, q1, q2, q3
    E[13], E[14], E[15], E[16] = p0, p1, p2, p3
    E[_T_KP], E[_T_KS], E[_T_SP], E[_T_SS] = kp, ks, sp, ss
    E[21], E[22], E[23], E[24] = g0, g1, g2, g3
    E[25], E[26], E[27], E[28] = l0, l1, l2, l3
    E[_T_TAU] = tau
    for i in range(12):
        E[_O_VS + i] = vs[i]
    E[_O_NU], E[_O_TS], E[_O_TP], E[_O_FP], E[_O_FS] = nu, T_s, T_p, F_p, F_s
    E[_O_RG], E[_O_RP], E[_O_RS], E[_O_DL], E[_O_LP], E[_O_LS] = r_g, R_p, R_s, dL, L_p, L_s


@njit
def _radii(q, KC):
    """Running radii (R_p, R_s) of eq 11 with pulley bending, and their rigid parts (the
    expressions of plant/kinematics.py radii) [m]."""
    R0, tb = KC[K_R0], KC[K_2TB]
    Rp_r = R0 + q[_XP] / tb
    Rs_r = R0 + q[_XS] / tb
    return Rp_r + q[_BP] * Rp_r / tb, Rs_r + q[_BS] * Rs_r / tb, Rp_r, Rs_r


@njit
def _in_geometry(q, KC) -> bool:
    """Whether the sheave positions q give running radii eq 11 can wrap a belt around:
    positive, and |R_p - R_s| well short of the shaft distance (finite)."""
    R_p, R_s, _, _ = _radii(q, KC)
    d = (R_p - R_s) / KC[K_A]
    return R_p > 0.0 and R_s > 0.0 and -0.95 < d < 0.95


@njit
def block_vals(wd, wk, T, out):
    """The 36 weighted tangent values of the block (theta_p, theta_s, x_p, theta_bp, x_s,
    theta_bs), row-major: the Jacobian of belt_eval's forces (eqs 11-18, 24-31, and the
    belt damper of eqs 19-22), from the tangent scalars T (E_TAN layout) into out[:36]: wd C
    (columns theta_p, theta_s: belt slip) and wk K + wd C_belt (columns x_p .. theta_bs:
    clamping stiffness, slip geometry, the belt's internal damping tau dF/d dL)."""
    r_g, dTw_p, dTw_s = T[0], T[1], T[2]
    kp, ks, sp, ss, tau = T[11], T[12], T[13], T[14], T[23]
    wkd = wk + wd * tau
    # theta_p: f = -T_p = -r_g T_s;  theta_s: f = T_s
    out[0], out[1] = wd * r_g * dTw_p, wd * r_g * dTw_s
    out[6], out[7] = -wd * dTw_p, -wd * dTw_s
    for k in range(4):
        out[2 + k] = wk * T[7 + k]
        out[8 + k] = -wk * T[3 + k]
    # sheaves: f = -g F_p (primary) or -g F_s (secondary), dF = k d(dL) + s dT_p
    cw0, cw1 = r_g * dTw_p, r_g * dTw_s              # dT_p/domega
    for i in range(4):
        a = T[15 + i] * (sp if i < 2 else ss)
        b = T[15 + i] * (kp if i < 2 else ks)
        o = 12 + 6 * i
        out[o], out[o + 1] = wd * a * cw0, wd * a * cw1
        for k in range(4):
            out[o + 2 + k] = wkd * b * T[19 + k] + wk * a * T[7 + k]


@njit
def refactor(E, x, J, BAND, ST, KC, FC, FS, FP, FW, A0, EI, GAM, PHI, BM, PQ):
    """New step matrix with the belt tangent of E and the friction matrix values FS[:, Z_M];
    J takes the tangent. With x (the eight compared scalars: -dT_s/domega_s, dT_s/domega_p,
    k_p, k_s, s_p, s_s, T_s, r_g) the band of the change tolerated is renewed; x = None
    (a Newton pass) keeps it (Plant._init_tolerances: the floors)."""
    n_e = EI.shape[0]
    vals = np.zeros(n_e)
    wd, wk = KC[K_WD], KC[K_WK]
    J[:] = E[E_TAN:E_TAN + 24]
    if J[2] > 0.0:
        # a falling traction curve (macro slip, mu' < 0) is a negative slip damping; in
        # the matrix it puts a pole in the step's growth factor (1 + (1 - theta) z) /
        # (1 - theta z) at z = 1/theta, which at low speed (dnu/domega ~ 1/omega_p) is
        # reached: kept out of the matrix it acts through the Newton residual (a matrix
        # value above the true one only over-damps, plant/integrator.py), as LuGre's
        J[1] = 0.0
        J[2] = 0.0
    block_vals(wd, wk, J, vals)
    # the end stops' stiffness and damping on x_p, x_s while in contact (block entries
    # (x_p, x_p) = 14 and (x_s, x_s) = 28: _B6 order theta_p, theta_s, x_p, theta_bp, ...)
    ks = wk * KC[K_KSTOP] + wd * KC[K_CSTOP]
    if ST[S_STOP_P] != 0.0:
        vals[14] += ks
    if ST[S_STOP_S] != 0.0:
        vals[28] += ks
    for k in range(FC.shape[0]):
        m = FS[k, Z_M]
        for j in range(FP.shape[1]):
            if FP[k, j] >= 0:
                vals[FP[k, j]] += wd * m * FW[k, j]
    factor_into(A0, EI, vals, GAM, PHI, BM, PQ)
    ST[S_NFACTOR] += 1.0
    if x is not None:
        ST[S_HAST0] = 1.0
        for i in range(8):
            fl = KC[K_FLOOR + i]
            xi = x[i]
            axi = xi if xi >= 0.0 else -xi
            up = TOL_RG * xi if i == 7 else _TOLS[i] * (axi + fl)
            lo = -TOL_DOWN * (axi + fl) if i < 4 else -up
            BAND[3 * i], BAND[3 * i + 1], BAND[3 * i + 2] = xi, lo, up


@njit
def _predict(J, d0, d1, d2, d3, dwp, dws):
    """Linear change of (T_s, T_p, dL) (eqs 16-17, 12) for a step (d: x_p, theta_bp, x_s,
    theta_bs; dw: omega_p, omega_s) with the tangent scalars J (E_TAN layout)."""
    dw = J[1] * dwp + J[2] * dws
    dTs = dw + J[3] * d0 + J[4] * d1 + J[5] * d2 + J[6] * d3
    dTp = J[0] * dw + J[7] * d0 + J[8] * d1 + J[9] * d2 + J[10] * d3
    ddL = J[19] * d0 + J[20] * d1 + J[21] * d2 + J[22] * d3
    return dTs, dTp, ddL


@njit
def step_kernel(T_mp, T_ms, T_d, T_l, ST, KC, VC, TR, E, J, BAND, FC, FS, FP, FW,
                A0, EI, GAM, PHI, BM, PQ, buf, SVY, SVST, SVE, SVFS, SPR, OUT):
    """One step of Plant.step (its docstring; plant/model.py module docstring) with the
    mean drive torques over the step [N m]. buf = [q; v; f] is the integrator's state
    (plant/integrator.py ThetaStep), PQ its affine step map. Returns STEP_OK,
    STEP_UNCONVERGED (Newton ran out of corrections, or one left the geometry) or
    STEP_FAILED (the new state is not finite). The state at the start is kept in SVY,
    SVST, SVE, SVFS (for the caller to do the step again), and on STEP_OK OUT holds
    :func:`outputs` of the new state."""
    SVY[:] = buf[:2 * NQ]
    SVST[:] = ST
    SVE[:] = E
    SVFS[:, :] = FS
    h = KC[K_H]
    wkv = KC[K_WKV]
    q = buf[0:NQ].copy()
    v = buf[NQ:2 * NQ].copy()
    gross = ST[S_GROSS]
    if ST[S_HASE] == 0.0:
        belt_eval(q, v, ST[S_TP], gross, KC, VC, TR, E)
        ST[S_HASE] = 1.0
    r_g, dTw_p, dTw_s = E[_T_RG], E[_T_WP], E[_T_WS]
    kp, ks, sp, ss = E[_T_KP], E[_T_KS], E[_T_SP], E[_T_SS]
    T_s, T_p, F_p, F_s = E[_O_TS], E[_O_TP], E[_O_FP], E[_O_FS]

    # renew the factorisation only when a tangent has moved (Plant.step)
    x = np.empty(8)
    x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7] = -dTw_s, dTw_p, kp, ks, sp, ss, T_s, r_g
    refresh = ST[S_HAST0] == 0.0
    if not refresh:
        for i in range(8):
            d = x[i] - BAND[3 * i]
            if not (BAND[3 * i + 1] <= d <= BAND[3 * i + 2]):
                refresh = True
                break

    f = buf[2 * NQ:3 * NQ]
    f[_TP], f[_TMP], f[_ARP], f[_XP] = E[0], T_mp, 0.0, E[2]
    f[_TS], f[_TMS], f[_ARS], f[_XS] = E[1], T_ms, 0.0, E[4]
    f[_TD], f[_TL], f[_BP], f[_BS] = T_d, T_l, E[3], E[5]

    # LuGre friction at the velocity at the start of the step, linearised in the step
    # (Plant.step: loads from the friction-free statics, the matrix value m follows the
    # upper envelope of the tangent at once and comes down after 3 steps below half of it,
    # never below 0)
    nf = FC.shape[0]
    if nf:
        T_ring = KC[K_CP] * F_p - KC[K_CS] * F_s
        aT = T_ring if T_ring >= 0.0 else -T_ring
        for k in range(nf):
            load = int(FC[k, F_LOAD])
            if load == 0:
                N = 0.0
            elif load == 1:
                N = aT * KC[K_INVW]
            elif load == 2:
                N = F_p
            elif load == 3:
                N = F_s
            else:
                N = F_s * KC[K_INVGAIN]
            w = FS[k, Z_WF]
            # deep in steady sliding at nearly the same speed and load, the last exact
            # update moved along its slope is that update to 1e-6
            hit = False
            if FS[k, Z_CV] != 0.0:
                cw = FS[k, Z_CW]
                cN = FS[k, Z_CN]
                aw = w if w > 0.0 else -w
                if (w * cw > 0.0 and -1e-3 < (w - cw) / cw < 1e-3
                        and -1e-3 < (N - cN) / (cN + 1.0) < 1e-3
                        and FC[k, F_KC + 8] * aw > 50.0 * (FC[k, F_GS0] + FC[k, F_GS1] * N)):
                    zn, dF = FS[k, Z_CZN], FS[k, Z_CDF]
                    F = FS[k, Z_CF] + dF * (w - cw)
                    hit = True
            if not hit:
                zn, F, dF = lugre_core(FS[k, Z_Z], w, N, FC[k, F_KC:F_KC + 11])
                FS[k, Z_CV], FS[k, Z_CW], FS[k, Z_CN] = 1.0, w, N
                FS[k, Z_CZN], FS[k, Z_CF], FS[k, Z_CDF] = zn, F, dF
            i0, c0, i1, c1 = int(FC[k, F_I0]), FC[k, F_C0], int(FC[k, F_I1]), FC[k, F_C1]
            f[i0] -= c0 * F
            if c1 != 0.0:
                f[i1] -= c1 * F
            FS[k, Z_ZN], FS[k, Z_DF], FS[k, Z_N] = zn, dF, N
            mt = dF if dF > 0.0 else 0.0
            inv_kappa = FC[k, F_INVK]
            if mt > FS[k, Z_MHI]:
                FS[k, Z_M], FS[k, Z_LOW] = mt, 0.0
                FS[k, Z_MHI] = mt + TOL_FRICTION * (mt + inv_kappa)
                FS[k, Z_MLO] = 0.5 * mt - TANGENT_TOL * inv_kappa
                refresh = True
            elif mt < FS[k, Z_MLO]:
                FS[k, Z_LOW] += 1.0
                if FS[k, Z_LOW] >= 3.0:
                    FS[k, Z_M], FS[k, Z_LOW] = mt, 0.0
                    FS[k, Z_MHI] = mt + TOL_FRICTION * (mt + inv_kappa)
                    FS[k, Z_MLO] = 0.5 * mt - TANGENT_TOL * inv_kappa
                    refresh = True
            elif FS[k, Z_LOW] != 0.0:
                FS[k, Z_LOW] = 0.0
    # mechanical end stops of the sheave stroke (params.Stops): a stiff spring and damper
    # beyond the stroke that push back and never pull, stiffness and damping in the step
    # matrix while in contact (a contact change renews it)
    k_stop, c_stop = KC[K_KSTOP], KC[K_CSTOP]
    if k_stop > 0.0:
        for i, lo, hi, flag in ((_XP, KC[K_XP_LO], KC[K_XP_HI], S_STOP_P),
                                (_XS, KC[K_XS_LO], KC[K_XS_HI], S_STOP_S)):
            xi = q[i]
            pen = xi - hi if xi > hi else (xi - lo if xi < lo else 0.0)
            F = -k_stop * pen - c_stop * v[i]
            touch = pen != 0.0 and F * pen < 0.0
            if touch != (ST[flag] != 0.0):
                ST[flag] = 1.0 if touch else 0.0
                refresh = True
            if touch:
                f[i] += F - wkv * k_stop * v[i]     # - h theta K v of the W-method
    if refresh:
        refactor(E, x, J, BAND, ST, KC, FC, FS, FP, FW, A0, EI, GAM, PHI, BM, PQ)

    # stiffness-tangent correction - h theta K_W v of the W-method (block rows), with the
    # tangent in the matrix J
    v0, v1_, v2, v3 = v[_XP], v[_BP], v[_XS], v[_BS]
    dLdot = J[19] * v0 + J[20] * v1_ + J[21] * v2 + J[22] * v3
    dTs_dt = J[3] * v0 + J[4] * v1_ + J[5] * v2 + J[6] * v3
    dTp_dt = J[7] * v0 + J[8] * v1_ + J[9] * v2 + J[10] * v3
    dFp = wkv * (J[11] * dLdot + J[13] * dTp_dt)
    dFs = wkv * (J[12] * dLdot + J[14] * dTp_dt)
    f[_TP] -= wkv * dTp_dt
    f[_TS] += wkv * dTs_dt
    f[_XP] -= J[15] * dFp
    f[_BP] -= J[16] * dFp
    f[_XS] -= J[17] * dFs
    f[_BS] -= J[18] * dFs

    n2 = 2 * NQ
    out = np.dot(PQ, buf)
    buf[:n2] = out[:n2]

    # belt and variator at the new state; Newton corrections where they are off (Plant.step)
    qb, vb, Eb = q, v, E
    E1 = np.empty(N_E)
    skip = ST[S_SKIPOK] != 0.0 and ST[S_SKIPPED] < SKIP_RUN
    r_left = np.zeros(NQ)
    relaxed = False
    out_prev = out.copy()
    exhausted = False
    q1 = out[0:NQ].copy()
    v1 = out[NQ:n2].copy()
    for it in range(NEWTON_MAX + 1):
        q1 = out[0:NQ].copy()
        v1 = out[NQ:n2].copy()
        # linear prediction of T_s, F_p, F_s from Eb with its own tangent
        Tb = Eb[E_TAN:E_TAN + 24]
        d0, d1, d2, d3 = q1[_XP] - qb[_XP], q1[_BP] - qb[_BP], q1[_XS] - qb[_XS], q1[_BS] - qb[_BS]
        dwp, dws = v1[_TP] - vb[_TP], v1[_TS] - vb[_TS]
        dTs, dTp, ddL = _predict(Tb, d0, d1, d2, d3, dwp, dws)
        Ts1, Tp1 = Eb[_O_TS] + dTs, Eb[_O_TP] + dTp
        Fp1 = Eb[_O_FP] + Tb[11] * ddL + Tb[13] * dTp
        Fs1 = Eb[_O_FS] + Tb[12] * ddL + Tb[14] * dTp
        if skip:
            dLd = Tb[19] * v1[_XP] + Tb[20] * v1[_BP] + Tb[21] * v1[_XS] + Tb[22] * v1[_BS]
            tau = Tb[23]
            Fpd, Fsd = Fp1 + tau * Tb[11] * dLd, Fs1 + tau * Tb[12] * dLd
            E1[:] = Eb
            E1[0], E1[1] = -Tp1, Ts1
            E1[2], E1[3], E1[4], E1[5] = -Tb[15] * Fpd, -Tb[16] * Fpd, -Tb[17] * Fsd, -Tb[18] * Fsd
            E1[_O_TS], E1[_O_TP], E1[_O_FP], E1[_O_FS] = Ts1, Tp1, Fp1, Fs1
            ST[S_SKIPPED] += 1.0
            break
        if it > 0 and not _in_geometry(q1, KC):
            # a correction threw the sheaves out of the variator's geometry (eq 11 has no
            # solution there): the iterate before it stands, as after NEWTON_MAX
            out[:] = out_prev
            buf[:n2] = out[:n2]
            E1[:] = Eb
            exhausted = True
            break
        belt_eval(q1, v1, T_p, gross, KC, VC, TR, E1)
        oT, oP, oS = E1[_O_TS], E1[_O_FP], E1[_O_FS]
        eT, eP, eS = oT - Ts1, oP - Fp1, oS - Fs1
        Fm = oP if oP > oS else oS
        tolF = NEWTON_TOL_F + NEWTON_REL * Fm
        tolT = NEWTON_TOL_T + NEWTON_REL * (oT if oT > -oT else -oT)
        ST[S_SKIPPED] = 0.0
        good = -tolT < eT < tolT and -tolF < eP < tolF and -tolF < eS < tolF
        if good and not relaxed:
            sF, sT = SKIP_FRAC * tolF, SKIP_FRAC * tolT
            # ... and only far from the kinks: clamped, in micro-slip, the active
            # compression arcs short of the wrapped angles (no macro-slip saturation)
            nu1 = E1[_O_NU]
            ok = (it == 0 and -sT < eT < sT and -sF < eP < sF and -sF < eS < sF
                  and oP > SKIP_MIN_F and oS > SKIP_MIN_F
                  and -SKIP_MAX_NU < nu1 < SKIP_MAX_NU
                  and E1[_O_VS + 5] < SKIP_ARC * E1[_O_LP] and E1[_O_VS + 6] < SKIP_ARC * E1[_O_LS]
                  and E1[_O_VS + 4] > SKIP_MIN_Q and E1[_O_VS + 7] == Eb[_O_VS + 7])
            ST[S_SKIPOK] = 1.0 if ok else 0.0
            break
        ST[S_SKIPOK] = 0.0
        if it == NEWTON_MAX:
            exhausted = True
            break
        # residual of the theta step on the block rows, theta (f_B(new) - prediction with
        # the matrix tangent J that the solve used)
        dTs, dTp, ddL = _predict(J, d0, d1, d2, d3, dwp, dws)
        ddLdot = (J[19] * (v1[_XP] - vb[_XP]) + J[20] * (v1[_BP] - vb[_BP])
                  + J[21] * (v1[_XS] - vb[_XS]) + J[22] * (v1[_BS] - vb[_BS]))
        tau = J[23]
        dFpd = J[11] * ddL + J[13] * dTp + tau * J[11] * ddLdot
        dFsd = J[12] * ddL + J[14] * dTp + tau * J[12] * ddLdot
        th = KC[K_THETA]
        r = r_left.copy()                      # plus what a relaxed correction left
        r[_TP] += th * (E1[0] - Eb[0] + dTp)
        r[_TS] += th * (E1[1] - Eb[1] - dTs)
        r[_XP] += th * (E1[2] - Eb[2] + J[15] * dFpd)
        r[_BP] += th * (E1[3] - Eb[3] + J[16] * dFpd)
        r[_XS] += th * (E1[4] - Eb[4] + J[17] * dFsd)
        r[_BS] += th * (E1[5] - Eb[5] + J[18] * dFsd)
        refactor(E1, None, J, BAND, ST, KC, FC, FS, FP, FW, A0, EI, GAM, PHI, BM, PQ)
        # Newton on a force law with a kink (the belt going slack and taut) can cycle
        # between the two sides, every step further apart; from the third correction on
        # it is relaxed (half a step, the rest carried into the next residual), which
        # converges there; the prediction test then passes only with nothing left
        alpha = 1.0 if it < 2 or good else 0.5
        relaxed = alpha < 1.0
        for i in range(NQ):
            r_left[i] = (1.0 - alpha) * r[i]
        out_prev[:] = out
        for i in range(out.shape[0]):          # dv += (A/h)^-1 r (ThetaStep.correct)
            acc = 0.0
            for j in range(NQ):
                acc += PQ[i, n2 + j] * r[j]
            out[i] += alpha * acc
        buf[:n2] = out[:n2]
        qb, vb, Eb = q1, v1, E1
        E1 = np.empty(N_E)
        ST[S_NEWTON] += 1.0
    if nf:
        # bristles: exact update at the start velocity, corrected to first order for the
        # mean velocity over the step (the force used), within |z| <= g_max/sigma0
        for k in range(nf):
            wbar = out[n2 + k]
            z = FS[k, Z_ZN] + (FS[k, Z_DF] - FC[k, F_S2]) * FC[k, F_DS] * (wbar - FS[k, Z_WF])
            zm = FC[k, F_ZM0] + FC[k, F_ZM1] * FS[k, Z_N]
            FS[k, Z_Z] = zm if z > zm else (-zm if z < -zm else z)
            FS[k, Z_WF] = out[n2 + nf + k]
    E[:] = E1
    ST[S_TP] = T_p
    rel = r_g * v[_TP] - v[_TS]
    ST[S_WSLIP] += abs(T_s * rel) * h
    ST[S_T] += h
    acc = 0.0                                  # the new state finite? (x - x: 0 or NaN)
    for i in range(n2):
        acc += buf[i] - buf[i]
    if acc != 0.0:
        return STEP_FAILED
    if exhausted:
        return STEP_UNCONVERGED
    outputs(buf, ST, KC, VC, TR, E, SPR, OUT)
    return STEP_OK


# outputs: the /plant/truth row (Plant.truth_keys order, the regime as its index in
# plant.variator.REGIMES), then the sensed spring torques (Plant: converter, driveshaft)
N_TRUTH = 45
_OUT_Q = 21                     # q_<name>, qd_<name> pairs start here


@njit
def outputs(buf, ST, KC, VC, TR, E, SPR, out):
    """The truth row and the sensed spring + damper torques (eq 14: k g.q + c g.qd, SPR a
    row per spring: k, c, n, then n pairs of coordinate and g) into out, from the state.
    Where the step skipped the belt evaluation (a linear prediction, Plant.step) it is
    made here into a scratch array and not kept: reading must not change the trajectory."""
    if ST[S_HASE] == 0.0 or ST[S_SKIPPED] != 0.0:
        Ev = np.empty(N_E)
        belt_eval(buf[0:NQ], buf[NQ:2 * NQ], ST[S_TP], ST[S_GROSS], KC, VC, TR, Ev)
    else:
        Ev = E
    out[0], out[1], out[2], out[3], out[4] = ST[S_T], Ev[_O_RG], Ev[_O_NU], buf[_XP], buf[_XS]
    out[5], out[6], out[7], out[8] = Ev[_O_FP], Ev[_O_FS], Ev[_O_VS + 2], Ev[_O_VS + 3]
    out[9], out[10], out[11] = Ev[_O_VS + 4], Ev[_O_VS + 5], Ev[_O_VS + 6]
    out[12], out[13], out[14], out[15] = Ev[_O_TP], Ev[_O_TS], buf[NQ + _TP], buf[NQ + _TS]
    out[16], out[17], out[18], out[19], out[20] = (Ev[_O_VS + 7], ST[S_WSLIP], Ev[_O_DL],
                                                   Ev[_O_RP], Ev[_O_RS])
    for i in range(NQ):
        out[_OUT_Q + 2 * i] = buf[i]
        out[_OUT_Q + 2 * i + 1] = buf[NQ + i]
    for s in range(SPR.shape[0]):
        k, c = SPR[s, 0], SPR[s, 1]
        acc = 0.0
        for j in range(int(SPR[s, 2])):
            i = int(SPR[s, 3 + 2 * j])
            acc += (k * buf[i] + c * buf[NQ + i]) * SPR[s, 4 + 2 * j]
        out[N_TRUTH + s] = acc
