"""The full nonlinear Empact CVT model of paper section 5.1, stepped at a fixed dt.

Why: the simulated rig, the controllers' design runs and CI need the paper's plant: the
12-DOF Lagrangian dynamics of eq 23 with the linearised belt (spring of eq 14 and damper
of eqs 19-22) replaced by the nonlinear variator, so that the clamping forces *result*
from the state, plus LuGre friction and the drives.

Model (generalised forces on q, plant/kinematics.py for the coordinates):

* M, K, D_a of eq 23 from plant/linear.py, with the belt spring and belt damper taken
  out of K and D_a (they are ratio dependent and linear; the variator replaces them).
* Clamping forces F_p, F_s (section 4, eqs 24-31, plant/variator.py) from the running
  radii and the belt elongation dL of eqs 11-12 (plant/kinematics.py) and the primary
  torque T_p. By virtual work on R = R0 + (x + theta_b R_rigid)/(2 tan beta) (eq 11) the
  belt pushes the primary sheave with -F_p 2 tan(beta) dR_p/dq (x_p: -F_p, theta_bp:
  -F_p R_p,rigid) and the secondary likewise. The belt's internal damping (tau_belt of
  the linear model) acts on the band tension: F += tau_belt (dF/d dL) d(dL)/dt, which
  linearises to the damper of the linear model.
* Belt torques (eqs 16-18, plant/traction.py): T_s = 2 mu(nu, r_g) F_s R_s / cos(beta)
  drives theta_s, T_p = r_g T_s opposes theta_p; nu regularised near omega_p = 0.
  ``gross_slip(factor)`` scales mu (fault injection).
* T_p needed by the variator depends on F_s through T_s: the variator is evaluated at
  the previous step's T_p, then one linear pass of the fixed point T_p = r_g T_s(F_s(T_p))
  with the variator's dF/dT_p makes F_p, F_s, T_s and T_p consistent (no second
  evaluation; the loop gain B dF_s/dT_p r_g is about -0.1).
* LuGre friction (plant/friction.py) in the worm mesh, both spindles (nut relative to
  sheave, axial), the secondary gears (at M_s) and the shaft bearings, on their
  kinematic rows (_FRICTION_ROWS); the levels grow with the load each carries, taken
  from the friction-free statics (ring torque s z (F_p - F_s), F_p, F_s, F_s / gain).
  The bristles are updated exactly for the velocity at the start of the step
  (plant/friction.py) and corrected to first order for the mean velocity of the step.
* Drives (plant/actuators.py): servo amplifiers on theta_mp and theta_ms, inverters on
  theta_d and theta_l (T_l is the load motor's own torque in the sense of theta_l; a
  load that brakes the secondary is a negative T_l). Their mean torque over the step
  is applied. The torque converter in lock-up and the driveshaft are springs in K.

Integration (issue 2, item 9): plant/integrator.py, a linearly implicit theta method
(theta = 0.55) on the 12 DOF, with the *exact* tangent of every stiff force in the step
matrix: the belt slip damping c_br = -dT_s/domega, the clamping stiffness dF/d dL, the
couplings of the belt torque to the sheave positions (through r_g, F_s and R_s) and of
the clamping forces to the torque (dF/dT_p): a 6x6 block on theta_p, theta_s, x_p,
theta_bp, x_s, theta_bs (_belt, _block; tests/test_model.py checks it against finite
differences), plus one LuGre tangent per friction element. With exact tangents the
W-method is A-stable for the linearised system; the matrix is refactorised only when a
tangent has moved (asymmetric tolerances: a matrix value above the true one is safe).
The variator's force law has kinks (slack belt, macro-slip saturation of Q_0, D/R):
after each step the belt is evaluated at the new state (the next step's start values)
and compared with its linear prediction; a miss continues the step as Newton's method
on the implicit theta equations. After a very good prediction the next evaluation is
skipped (its values are the prediction), at most every other step.

Sensors and truth are built on request from the stored state (no dict per step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.actuators import ActuatorParams, Inverter, ServoAmp, actuator_params
from plant.integrator import DEFAULT_THETA, ThetaStep
from plant.kinematics import N_Q, Q_NAMES, Kinematics
from plant.linear import assemble
from plant.traction import belt_torque, mu as mu_of, slip_partials
from plant.variator import VariatorModel, VariatorState, clamping_forces
from plant.friction import lugre_constants, lugre_core

__all__ = ["Actuation", "Plant"]

_PI, _asin, _cos = math.pi, math.asin, math.cos

_TP, _TMP, _ARP, _XP, _TS, _TMS, _ARS, _XS, _TD, _TL, _BP, _BS = range(N_Q)
_CLAMP = (_XP, _BP, _XS, _BS)          # the coordinates the clamping forces act on
_B6 = (_TP, _TS) + _CLAMP              # the belt and variator couple these six
_VS_FIELDS = ("F_p", "F_s", "S_0", "S_1", "Q_0", "phi_1", "phi_2", "regime", "dF_p_ddL",
              "dF_s_ddL", "dF_p_dT_p", "dF_s_dT_p")


@dataclass(frozen=True, slots=True)
class Actuation:
    """Commanded torques for one step [N m]: servo amplifier references T_mp, T_ms and
    inverter references T_d (driving motor), T_l (load motor, in the sense of theta_l)."""
    T_mp: float = 0.0
    T_ms: float = 0.0
    T_d: float = 0.0
    T_l: float = 0.0


# Friction sites (section 5.1: worm gear, spindles, bearings, gears): element name of the
# ``friction`` section -> the kinematic row of its sliding velocity (plant/kinematics.py).
# Load (the levels grow with it, plant/friction.py): 0 none, 1 the ring torque
# s z (F_p - F_s) at the worm shaft, 2 F_p, 3 F_s, 4 the M_s torque that holds F_s.
_FRICTION_ROWS = {
    "worm": ("worm", 1),                     # worm mesh, at the worm shaft (w theta_arp)
    "spindle_p": (("nut_p", "sheave_p"), 2),  # nut relative to the sheave, axial (eq 9)
    "spindle_s": (("nut_s", "sheave_s"), 3),  # (eq 10)
    "gears_s": ("servo_s", 4),               # planetary 1:16 + chain 1:4, at the M_s shaft
    "bearings_p": ("shaft_p", 0),
    "bearings_s": ("shaft_s", 0),
}
_TANGENT_TOL = 0.02     # refactorise when a tangent moved by 2 % of its weight (see step)
_TOLS = (_TANGENT_TOL,) * 4 + (0.25, 0.25, 0.25)   # c_br, a_p, k_p, k_s | s_p, s_s, T_s
_TOL_DOWN = 0.2         # ... the first four may fall by this much (over-estimating is safe)
_TOL_FRICTION = 0.05    # a LuGre tangent may rise this much above its matrix value
_TOL_RG = 0.03          # ratio change that renews the geometry of the tangent
_NEWTON_MAX = 4         # Newton corrections of a step at most (see step)
_NEWTON_TOL_F = 5.0     # N: a clamping force this far off its linear prediction ...
_NEWTON_TOL_T = 0.05    # N m: ... or the belt torque this far (plus _NEWTON_REL of it)
_NEWTON_REL = 1e-3
_SKIP_FRAC = 0.25       # a prediction this good lets the next step skip the evaluation,
_SKIP_MIN_F = 500.0     # N: if the belt is clamped (a slack belt may close in a step),
_SKIP_MAX_NU = 0.005    # in micro-slip (the traction curves peak at 1.75-3.5 %),
_SKIP_ARC = 0.8         # and the active arcs short of the wrapped angles,
_SKIP_MIN_Q = 50.0      # N: and away from the D/R boundary (Q_0 = 0), in the same regime;
_SKIP_RUN = 1           # evaluations skipped in a row at most (2 unclamped a slip-controlled run)


class _Friction:
    """One LuGre element placed on the model: sparse row, parameters, load kind."""
    __slots__ = ("name", "p", "i0", "c0", "i1", "c1", "z_max0", "z_max1", "ds", "kappa",
                 "inv_kappa", "load")

    def __init__(self, p, row: np.ndarray):
        nz = [(int(i), float(row[i])) for i in np.flatnonzero(row)]
        if not 1 <= len(nz) <= 2:
            raise ValueError(f"friction element {p.name}: a row on 1 or 2 coordinates expected")
        self.name, self.p = p.name, p
        (self.i0, self.c0), (self.i1, self.c1) = nz[0], (nz[1] if len(nz) == 2 else (nz[0][0], 0.0))
        # bristle deflection bound sgn(v) g(v)/sigma0 <= (Fs + load_s |N|)/sigma0
        self.z_max0, self.z_max1 = p.Fs / p.sigma0, p.load_s / p.sigma0
        self.ds = 1.0 / (p.sigma0 + 0.0)   # set per dt in Plant: 1/(sigma0 + sigma1/h)
        self.kappa = self.inv_kappa = 0.0


class Plant:
    """The nonlinear 12-DOF Empact CVT with drives, stepped by ``step(Actuation)``.

    ``Plant(params, dt=1e-3, r_g=0.5, omega_p=0.0)`` starts in static equilibrium at
    ratio r_g: belt unstretched (dL = 0, so unclamped), every spring unloaded, shafts at
    omega_p and omega_p / r_g (no slip), actuation at rest.
    ``theta`` is the integrator's weight (plant/integrator.py), ``actuators`` overrides
    params.actuators, ``friction=False`` switches LuGre friction off (e.g. to check the
    friction-free clamping gain).
    """

    def __init__(self, params, dt: float = 1e-3, r_g: float = 0.5, omega_p: float = 0.0,
                 *, theta: float = DEFAULT_THETA, actuators: ActuatorParams | None = None,
                 friction: bool = True):
        self.params = params
        self.h = h = float(dt)
        if not (1e-5 <= h <= 0.01):
            raise ValueError(f"dt must be in [1e-5, 0.01] s, got {dt!r}")
        self.kin = kin = Kinematics(params)
        self.var = VariatorModel(params)
        if VariatorState._fields != _VS_FIELDS:           # _belt unpacks it by position
            raise RuntimeError(f"plant/variator.py VariatorState fields changed: {VariatorState._fields}")
        self._tp = params.traction
        self._beta = params.geometry.beta
        self._2tb = kin.two_tan_b
        self._L0 = kin.L0
        self._R0, self._a, self._2a = kin.R0, kin.a, 2 * kin.a
        lin = assemble(params, 1.0, kin)
        self.lin = lin
        k_belt, g_belt = lin.springs["belt"]
        c_belt, _ = lin.dampers["belt"]
        self._tau_belt = c_belt / k_belt
        self._cosb = math.cos(self._beta)
        K = lin.K - k_belt * np.outer(g_belt, g_belt)
        D = lin.D_a - c_belt * np.outer(g_belt, g_belt)
        self.M, self.K, self.D = lin.M, K, D

        act = actuators if actuators is not None else actuator_params(params)
        self.amp_mp, self.amp_ms = ServoAmp(act.mp, h), ServoAmp(act.ms, h)
        self.inv_d, self.inv_l = Inverter(act.d, h), Inverter(act.l, h)

        # friction elements on their kinematic rows
        self.friction = []
        if friction and params.friction is not None:
            for e in params.friction.elements:
                if e.name not in _FRICTION_ROWS:
                    raise ValueError(f"friction element '{e.name}' has no place in the model; "
                                     f"known: {', '.join(_FRICTION_ROWS)}")
                where, load = _FRICTION_ROWS[e.name]
                row = kin.rows[where] if isinstance(where, str) else kin.rows[where[0]] - kin.rows[where[1]]
                fe = _Friction(e, row)
                fe.load = load
                fe.ds = 1.0 / (e.sigma0 + e.sigma1 / h)
                self.friction.append(fe)

        # per-step tangent entries: the 6x6 belt/variator block, then friction c c^T
        entries = [(i, j) for i in _B6 for j in _B6]
        pos = {e: k for k, e in enumerate(entries)}
        self._fr_pos = []
        for fe in self.friction:
            cs = [(fe.i0, fe.c0)] + ([(fe.i1, fe.c1)] if fe.c1 else [])
            lst = []
            for i, ci in cs:
                for j, cj in cs:
                    if (i, j) not in pos:
                        pos[(i, j)] = len(entries)
                        entries.append((i, j))
                    lst.append((pos[(i, j)], ci * cj))
            self._fr_pos.append(lst)
        W = np.zeros((len(self.friction), N_Q))
        for k, fe in enumerate(self.friction):
            W[k, fe.i0] += fe.c0
            W[k, fe.i1] += fe.c1
        self._stepper = st = ThetaStep(self.M, D, K, h, theta, entries=entries,
                                       out_rows=W if len(self.friction) else None)
        self._W = W
        self._n_entries = len(entries)

        self._inv_w = 1.0 / abs(kin.w)
        self._inv_gain = 1.0 / kin.clamp_gain
        self._gross = 1.0
        self.t = 0.0
        self.W_slip = 0.0
        self._T_p = 0.0                 # belt torque of the previous step (variator input)
        self._sensed = {name: (lin.springs[name][0], lin.dampers[name][0],
                               [(int(i), float(lin.springs[name][1][i]))
                                for i in np.flatnonzero(lin.springs[name][1])])
                        for name in ("converter", "driveshaft")}
        self._set_initial(float(r_g), float(omega_p))
        self._init_tolerances(st)
        # friction elements as flat tuples for the step loop, states in lists
        self._fric = [(fe.i0, fe.c0, fe.i1, fe.c1, fe.load, lugre_constants(fe.p, h), fe.inv_kappa,
                       fe.p.sigma0 * h, fe.p.Fs, fe.p.load_s)
                      for fe in self.friction]
        self._fric_z = [(fe.p.sigma2, fe.ds, fe.z_max0, fe.z_max1) for fe in self.friction]
        self._fcache = [None] * len(self._fric)  # last exact update while sliding (step)
        self._z = [0.0] * len(self._fric)       # bristle states [m or rad]
        self._m = [0.0] * len(self._fric)       # tangents in the factorised matrix
        self._low = [0] * len(self._fric)       # steps the tangent stayed below half of m
        # the bounds of the step's friction tangent around m (see step), renewed with m
        self._mhi = [_TOL_FRICTION * fe.inv_kappa for fe in self.friction]
        self._mlo = [-_TANGENT_TOL * fe.inv_kappa for fe in self.friction]
        self._fzn = [0.0] * len(self._fric)     # this step's exact updates: z+, dF/dv, load
        self._fdF = [0.0] * len(self._fric)
        self._fN = [0.0] * len(self._fric)
        self._c_p, self._c_s = kin.c_p, kin.c_s
        self._tan0 = None               # tangents of the current factorisation
        self._E = None                  # belt evaluation at the current state (see step)
        self._Jw = None                 # the belt tangent in the factorised matrix
        self.n_newton = 0               # Newton corrections so far (diagnostics)
        self._skip_ok, self._skipped = False, 0   # skipped: evaluations skipped in a row
        self._last = None

    def _init_tolerances(self, st: ThetaStep) -> None:
        """Weights kappa = v^T A0^-1 u of the rank-one tangent terms (Sherman-Morrison):
        a change d of a coefficient moves the step by about d kappa / (1 + x0 kappa), so
        the factorisation is renewed when |d| > tol (|x0| + 1/kappa)."""
        n = N_Q
        q = self._q
        kin = self.kin
        R_p, R_s = kin.radii(q[_XP], q[_XS], q[_BP], q[_BS])
        r_g = R_p / R_s
        e = np.eye(n)
        u_b = r_g * e[_TP] - e[_TS]
        Rp_x, Rp_b = kin.radius_gradient(q[_XP], q[_BP])
        Rs_x, Rs_b = kin.radius_gradient(q[_XS], q[_BS])
        L_p, L_s = (float(x) for x in kin.length_gradient(R_p, R_s))
        ell = L_p * (Rp_x * e[_XP] + Rp_b * e[_BP]) + L_s * (Rs_x * e[_XS] + Rs_b * e[_BS])
        g_p = self._2tb * (Rp_x * e[_XP] + Rp_b * e[_BP])
        g_s = self._2tb * (Rs_x * e[_XS] + Rs_b * e[_BS])
        c = st.wk + st.wd * self._tau_belt
        kap = (st.wd * st.compliance(u_b, e[_TS]), st.wd * st.compliance(u_b, e[_TP]) / r_g,
               c * st.compliance(g_p, ell), c * st.compliance(g_s, ell))
        # floors of (c_br, a_p, dF_p/d dL, dF_s/d dL, dF_p/dT_p, dF_s/dT_p, T_s, r_g): the
        # first four from kappa; dF/dT_p and T_s only enter small couplings (the torque's
        # effect on the clamping forces, T_s dr_g/dq), so they get wide tolerances
        self._floor = tuple(1.0 / max(abs(k), 1e-300) for k in kap) + (5.0, 5.0, 5.0, 0.0)
        for fe in self.friction:
            row = np.zeros(n)
            row[fe.i0] += fe.c0
            row[fe.i1] += fe.c1
            fe.kappa = st.wd * st.compliance(row, row)
            fe.inv_kappa = 1.0 / max(abs(fe.kappa), 1e-300)

    # -- state ------------------------------------------------------------------------
    def _set_initial(self, r_g: float, omega_p: float) -> None:
        kin = self.kin
        x_p, x_s = kin.sheaves_for_ratio(r_g)
        th_mp, th_ms = kin.servo_angles_for_sheaves(x_p, x_s)
        q = [0.0] * N_Q
        q[_TMP], q[_TMS], q[_XP], q[_XS] = th_mp, th_ms, x_p, x_s
        q[_ARP] = th_mp / kin.w
        q[_ARS] = th_ms / (kin.sigma_c * kin.n_ms)
        R_p, R_s = kin.radii(x_p, x_s)
        dl = self.params.driveline
        v = [0.0] * N_Q
        v[_TP] = v[_TD] = omega_p
        v[_TS] = omega_p * R_p / R_s
        v[_TL] = v[_TS] * dl.fixed_gear_ratio / dl.final_drive_ratio
        self._stepper.set_state(q + v)
        self._q, self._v = q, v
        self._wf = (self._W @ np.array(v)).tolist()   # friction sliding velocities

    def gross_slip(self, factor: float) -> None:
        """Scale the traction coefficient mu of eq 16 by ``factor`` (1: normal) [-]."""
        factor = float(factor)
        if not (0.0 <= factor <= 10.0):
            raise ValueError(f"gross_slip factor must be in [0, 10], got {factor!r}")
        self._gross = factor

    # -- one step ---------------------------------------------------------------------
    def _refactor(self, tan, x) -> None:
        """New LU of the step matrix with the belt/variator tangent ``tan`` (see _belt)
        and the friction elements' matrix values self._m. ``x`` are the tangent scalars
        compared each step (None: keep the previous reference, e.g. a Newton pass)."""
        st = self._stepper
        wd = st.wd
        vals = self._block(wd, st.wk, *tan) + [0.0] * (self._n_entries - 36)
        for lst, m in zip(self._fr_pos, self._m):
            for k, w in lst:
                vals[k] += wd * m * w
        st.factor(vals)
        self._Jw = tan
        if x is not None:
            self._tan0 = x
            sc = [t * (abs(xi) + fl) for t, xi, fl in zip(_TOLS, x[:-1], self._floor)]
            sc.append(_TOL_RG * x[-1])
            sc += [_TOL_DOWN * (abs(xi) + fl) for xi, fl in zip(x[:4], self._floor)]
            self._tsc = sc
            lo = [-s for s in sc[8:]] + [-s for s in sc[4:8]]   # lower bounds of x - x0
            self._band = tuple(v for pair in zip(x, lo, sc[:8]) for v in pair)

    def _belt(self, q, v, T_pred: float) -> tuple:
        """Belt and variator at (q, v): generalised forces on (theta_p, theta_s, x_p,
        theta_bp, x_s, theta_bs) and their tangents (eqs 11-18, 24-31).

        T_pred is the primary torque the variator is evaluated at (the previous step's);
        one linear pass of the fixed point T_p = r_g T_s(F_s(T_p)) with the variator's
        dF/dT_p then makes F_p, F_s, T_s, T_p consistent without a second evaluation.
        Returns (fb, tan, out): fb the six forces, tan the tangent scalars for _block,
        out = (vs, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, phi_p, phi_s) for logging
        (phi_p, phi_s the wrapped angles, eq 11).
        """
        # variator geometry (eqs 11-12): Kinematics.radii, radius_gradient, belt_length
        # and length_gradient with the same expressions in floats (numpy on scalars cost
        # ~5 us here; math.asin and np.arcsin may differ in the last bit)
        x_p, x_s, b_p, b_s = q[_XP], q[_XS], q[_BP], q[_BS]
        R0, tb = self._R0, self._2tb
        Rp_r = R0 + x_p / tb
        Rs_r = R0 + x_s / tb
        R_p = Rp_r + b_p * Rp_r / tb
        R_s = Rs_r + b_s * Rs_r / tb
        phi = _asin((R_p - R_s) / self._a)
        L_p, L_s = _PI + 2 * phi, _PI - 2 * phi
        dL = self._2a * _cos(phi) + L_p * R_p + L_s * R_s - self._L0
        Rp_x, Rp_b = (1.0 + b_p / tb) / tb, Rp_r / tb
        Rs_x, Rs_b = (1.0 + b_s / tb) / tb, Rs_r / tb
        r_g = R_p / R_s

        # clamping forces (section 4) at the torque predicted from the previous step, then
        # one linear pass of the fixed point T_p = r_g T_s(F_s(T_p)) (dF/dT_p of the
        # variator; no second evaluation)
        w_p, w_s = v[_TP], v[_TS]
        vs = clamping_forces(R_p, R_s, dL, T_pred, w_p, self.var)
        Fp0, Fs0, _, _, _, _, _, _, kp, ks, sp, ss = vs

        # belt torque (eqs 16-18): T_s = B F_s with B = 2 mu R_s / cos(beta)
        nu, nu_p, nu_s, nu_r = slip_partials(w_p, w_s, r_g, self._tp)
        T_s0, _, A = belt_torque(nu, r_g, Fs0, R_s, self._beta, self._tp)
        gr = self._gross
        B = T_s0 / Fs0 if Fs0 > 0.0 else 2.0 * R_s / self._cosb * mu_of(nu, r_g, self._tp)
        B *= gr
        A *= gr
        G = 1.0 / (1.0 - B * ss * r_g)               # the T_p -> F_s -> T_s loop
        T_s = G * B * (Fs0 - ss * T_pred)
        T_p = r_g * T_s
        F_p = Fp0 + sp * (T_p - T_pred)
        F_s = Fs0 + ss * (T_p - T_pred)
        if F_p < 0.0:
            F_p = 0.0
        if F_s < 0.0:
            F_s = 0.0

        # tangents of the block (theta_p, theta_s, x_p, theta_bp, x_s, theta_bs):
        # dT_s = G (A dnu + B dF_s|_T + B ss T_s dr_g + T_s/R_s dR_s), dnu from eq 18;
        # on CLAMP: dL/dq = ell, dr_g/dq = rho, dR_s/dq = sig, force directions g, gs
        tb = self._2tb
        g = (tb * Rp_x, tb * Rp_b, tb * Rs_x, tb * Rs_b)   # F_p on the first two, F_s on the others
        ell = (L_p * Rp_x, L_p * Rp_b, L_s * Rs_x, L_s * Rs_b)
        iRs = 1.0 / R_s
        GA = G * A
        dTw_p, dTw_s = GA * nu_p, GA * nu_s            # dT_s/domega_p, dT_s/domega_s
        cq = G * (A * nu_r + B * ss * T_s) * iRs       # times (Rp_x, Rp_b, -r_g Rs_x, ...)
        ck = G * B * ks
        cR = G * T_s * iRs
        cs = cR - cq * r_g
        dTq = (cq * Rp_x + ck * ell[0], cq * Rp_b + ck * ell[1],
               cs * Rs_x + ck * ell[2], cs * Rs_b + ck * ell[3])                # dT_s/dq
        ti = T_s * iRs
        tr = ti * r_g
        dTpq = (r_g * dTq[0] + ti * Rp_x, r_g * dTq[1] + ti * Rp_b,
                r_g * dTq[2] - tr * Rs_x, r_g * dTq[3] - tr * Rs_b)             # dT_p/dq
        dLdot = ell[0] * v[_XP] + ell[1] * v[_BP] + ell[2] * v[_XS] + ell[3] * v[_BS]
        tau = self._tau_belt
        # clamping force on the sheaves incl. the belt's internal damping tau dF/d dL
        Fp_d = F_p + tau * kp * dLdot
        Fs_d = F_s + tau * ks * dLdot
        fb = (-T_p, T_s, -g[0] * Fp_d, -g[1] * Fp_d, -g[2] * Fs_d, -g[3] * Fs_d)
        tan = (r_g, dTw_p, dTw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau)
        return fb, tan, (vs, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, L_p, L_s)

    @staticmethod
    def _block(wd, wk, r_g, dTw_p, dTw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau) -> list:
        """The 36 weighted tangent values of the block (theta_p, theta_s, x_p, theta_bp,
        x_s, theta_bs), row-major: wd C (columns theta_p, theta_s: belt slip) and
        wk K + wd C_belt (columns x_p .. theta_bs: clamping stiffness, slip geometry,
        the belt's internal damping tau dF/d dL)."""
        wkd = wk + wd * tau
        rows = []
        # theta_p: f = -T_p = -r_g T_s;  theta_s: f = T_s
        rows.append([wd * r_g * dTw_p, wd * r_g * dTw_s] + [wk * d for d in dTpq])
        rows.append([-wd * dTw_p, -wd * dTw_s] + [-wk * d for d in dTq])
        # sheaves: f = -g F_p (primary) or -g F_s (secondary), dF = k d(dL) + s dT_p
        cw = (r_g * dTw_p, r_g * dTw_s)                 # dT_p/domega
        for i in range(4):
            a = g[i] * (sp if i < 2 else ss)
            b = g[i] * (kp if i < 2 else ks)
            rows.append([wd * a * cw[0], wd * a * cw[1]]
                        + [wkd * b * ell[k] + wk * a * dTpq[k] for k in range(4)])
        return [x for r in rows for x in r]

    def step(self, a: Actuation) -> None:
        """Advance by dt with the commanded torques ``a`` held over the step.

        One linearly implicit step (plant/integrator.py) with the exact tangents; then
        the belt and variator are evaluated at the new state (the next step's start
        values, so this costs nothing) and compared with their linear prediction. Where
        the variator's force law has a kink inside the step (a slack belt closing,
        macro-slip saturation of Q_0, a D/R switch) the prediction misses and the step
        continues as Newton's method on the implicit theta step (the belt forces
        re-linearised at the iterate), at most _NEWTON_MAX corrections.
        """
        h = self.h
        q, v = self._q, self._v
        st = self._stepper
        wkv = st.wkv

        # drives: mean torque over the step
        T_mp = self.amp_mp.step(a.T_mp)
        T_ms = self.amp_ms.step(a.T_ms)
        T_d = self.inv_d.step(a.T_d, v[_TD])
        T_l = self.inv_l.step(a.T_l, v[_TL])

        E = self._E
        if E is None:
            E = self._belt(q, v, self._T_p)
        fb, tan, out_b = E
        r_g, dTw_p, dTw_s, _, _, kp, ks, sp, ss = tan[:9]
        T_s, T_p, F_p, F_s = out_b[2], out_b[3], out_b[4], out_b[5]

        # renew the factorisation only when a tangent has moved (exact tangents keep the
        # W-method stable; see plant/integrator.py and _init_tolerances)
        t0 = self._tan0
        if t0 is None:
            refresh = True
        else:
            # stiffness-like tangents may fall further than rise before a refresh: a
            # matrix value above the true one only over-damps, one below it by more
            # than 1 - 1/(2 theta) would not be stable (plant/integrator.py).
            # _band: (x0, lower, upper bound of x - x0) for each of the eight scalars
            (a0, l0, u0, a1, l1, u1, a2, l2, u2, a3, l3, u3,
             a4, l4, u4, a5, l5, u5, a6, l6, u6, a7, l7, u7) = self._band
            refresh = not (l0 <= -dTw_s - a0 <= u0 and l1 <= dTw_p - a1 <= u1
                           and l2 <= kp - a2 <= u2 and l3 <= ks - a3 <= u3
                           and l4 <= sp - a4 <= u4 and l5 <= ss - a5 <= u5
                           and l6 <= T_s - a6 <= u6 and l7 <= r_g - a7 <= u7)

        f = [fb[0], T_mp, 0.0, fb[2], fb[1], T_ms, 0.0, fb[4], T_d, T_l, fb[3], fb[5]]

        # LuGre friction at the velocity at the start of the step, linearised in the step;
        # loads (the levels grow with them) from the friction-free statics of eqs 9-10.
        # Its tangent jumps with the sign of a near-zero velocity while sticking (0 or
        # twice the bristle stiffness sigma0 h + sigma1): the matrix value m follows the
        # upper envelope at once, and comes down only after 3 steps below half of it.
        # It never goes below 0: a falling slope (Stribeck, or the sigma1 term while a
        # bristle beyond its steady state relaxes within the step) is a negative damping,
        # and with it in the matrix the step's growth factor (1 + (1 - theta) z)/(1 -
        # theta z) has a pole at z = h lambda = 1/theta: on the worm (-0.11 N m s/rad,
        # 1 + kappa m -> 0) a sliding onset became a blow-up of the ratio ring within one
        # step, the sheaves 10 mm/s and the belt slack (dL -0.1 mm). Kept out of the
        # matrix it acts explicitly, F at the start velocity (a matrix value above the
        # true one only over-damps, see plant/integrator.py).
        fric = self._fric
        if fric:
            T_ring = self._c_p * F_p - self._c_s * F_s           # on the ratio ring
            loads = (0.0, (T_ring if T_ring >= 0.0 else -T_ring) * self._inv_w, F_p, F_s,
                     F_s * self._inv_gain)
            zs, ms, lows, mhi, mlo = self._z, self._m, self._low, self._mhi, self._mlo
            zns, fdF, Ns = self._fzn, self._fdF, self._fN
            cache = self._fcache
            wf = self._wf
            k = -1
            for w, (i0, c0, i1, c1, load, kc, inv_kappa, s0h, gs0, gs1) in zip(wf, fric):
                k += 1
                N = loads[load]
                # deep in steady sliding (sigma0 |v| h / g > 50: the bristle is at its
                # steady state z_ss after every step) at nearly the same speed and load,
                # the last exact update, moved along its slope, is that update to 1e-6
                c = cache[k]
                if c is not None:
                    cw = c[0]
                    if (w * cw > 0.0 and -1e-3 < (w - cw) / cw < 1e-3
                            and -1e-3 < (N - c[1]) / (c[1] + 1.0) < 1e-3
                            and s0h * (w if w > 0.0 else -w) > 50.0 * (gs0 + gs1 * N)):
                        zn, dF = c[2], c[4]
                        F = c[3] + dF * (w - cw)
                    else:
                        zn, F, dF = lugre_core(zs[k], w, N, kc)
                        cache[k] = (w, N, zn, F, dF)
                else:
                    zn, F, dF = lugre_core(zs[k], w, N, kc)
                    cache[k] = (w, N, zn, F, dF)
                f[i0] -= c0 * F
                if c1:
                    f[i1] -= c1 * F
                zns[k], fdF[k], Ns[k] = zn, dF, N
                mt = dF if dF > 0.0 else 0.0
                if mt > mhi[k]:             # m + _TOL_FRICTION (m + 1/kappa)
                    ms[k], lows[k] = mt, 0
                    mhi[k] = mt + _TOL_FRICTION * (mt + inv_kappa)
                    mlo[k] = 0.5 * mt - _TANGENT_TOL * inv_kappa
                    refresh = True
                elif mt < mlo[k]:           # 0.5 m - _TANGENT_TOL / kappa
                    lows[k] += 1
                    if lows[k] >= 3:
                        ms[k], lows[k] = mt, 0
                        mhi[k] = mt + _TOL_FRICTION * (mt + inv_kappa)
                        mlo[k] = 0.5 * mt - _TANGENT_TOL * inv_kappa
                        refresh = True
                elif lows[k]:
                    lows[k] = 0
        if refresh:
            self._refactor(tan, (-dTw_s, dTw_p, kp, ks, sp, ss, T_s, r_g))
        J = self._Jw          # the tangent in the matrix (within tolerance of tan)
        rg, Jw_p, Jw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau = J

        # stiffness-tangent correction - h theta K_W v of the W-method (block rows)
        v0, v1_, v2, v3 = v[_XP], v[_BP], v[_XS], v[_BS]
        dLdot = ell[0] * v0 + ell[1] * v1_ + ell[2] * v2 + ell[3] * v3
        dTs_dt = dTq[0] * v0 + dTq[1] * v1_ + dTq[2] * v2 + dTq[3] * v3
        dTp_dt = dTpq[0] * v0 + dTpq[1] * v1_ + dTpq[2] * v2 + dTpq[3] * v3
        dFp = wkv * (kp * dLdot + sp * dTp_dt)
        dFs = wkv * (ks * dLdot + ss * dTp_dt)
        f[_TP] -= wkv * dTp_dt
        f[_TS] += wkv * dTs_dt
        f[_XP] -= g[0] * dFp
        f[_BP] -= g[1] * dFp
        f[_XS] -= g[2] * dFs
        f[_BS] -= g[3] * dFs

        out = st.solve(f)

        # belt and variator at the new state; Newton corrections where they are off.
        # After a step whose prediction was within _SKIP_FRAC of the tolerances the next
        # evaluation is skipped (at most _SKIP_RUN in a row): the new state's belt forces
        # are then their linear prediction, and the evaluation after it checks both steps.
        qb, vb, Eb = q, v, E               # the iterate the prediction starts from
        skip = self._skip_ok and self._skipped < _SKIP_RUN
        for it in range(_NEWTON_MAX + 1):
            q1, v1 = out[:N_Q], out[N_Q:2 * N_Q]
            # linear prediction of T_s, F_p, F_s from Eb with its own tangent
            rg, Tw_p, Tw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau = Eb[1]
            d0, d1, d2, d3 = q1[_XP] - qb[_XP], q1[_BP] - qb[_BP], q1[_XS] - qb[_XS], q1[_BS] - qb[_BS]
            dwp, dws = v1[_TP] - vb[_TP], v1[_TS] - vb[_TS]
            dw = Tw_p * dwp + Tw_s * dws
            dTs = dw + dTq[0] * d0 + dTq[1] * d1 + dTq[2] * d2 + dTq[3] * d3
            dTp = rg * dw + dTpq[0] * d0 + dTpq[1] * d1 + dTpq[2] * d2 + dTpq[3] * d3
            ddL = ell[0] * d0 + ell[1] * d1 + ell[2] * d2 + ell[3] * d3
            ob = Eb[2]
            Ts1, Tp1 = ob[2] + dTs, ob[3] + dTp
            Fp1, Fs1 = ob[4] + kp * ddL + sp * dTp, ob[5] + ks * ddL + ss * dTp
            if skip:
                dLd = ell[0] * v1[_XP] + ell[1] * v1[_BP] + ell[2] * v1[_XS] + ell[3] * v1[_BS]
                Fpd, Fsd = Fp1 + tau * kp * dLd, Fs1 + tau * ks * dLd
                E1 = ((-Tp1, Ts1, -g[0] * Fpd, -g[1] * Fpd, -g[2] * Fsd, -g[3] * Fsd), Eb[1],
                      (ob[0], ob[1], Ts1, Tp1, Fp1, Fs1) + ob[6:])
                self._skipped += 1
                break
            E1 = self._belt(q1, v1, T_p)
            o1 = E1[2]
            eT, eP, eS = o1[2] - Ts1, o1[4] - Fp1, o1[5] - Fs1
            Fm = o1[4] if o1[4] > o1[5] else o1[5]
            tolF = _NEWTON_TOL_F + _NEWTON_REL * Fm
            tolT = _NEWTON_TOL_T + _NEWTON_REL * (o1[2] if o1[2] > -o1[2] else -o1[2])
            self._skipped = 0
            if -tolT < eT < tolT and -tolF < eP < tolF and -tolF < eS < tolF:
                sF, sT = _SKIP_FRAC * tolF, _SKIP_FRAC * tolT
                # ... and only far from the kinks: clamped, in micro-slip, the active
                # compression arcs short of the wrapped angles (no macro-slip saturation)
                vs1, nu1 = o1[0], o1[1]
                self._skip_ok = (it == 0 and -sT < eT < sT and -sF < eP < sF and -sF < eS < sF
                                 and o1[4] > _SKIP_MIN_F and o1[5] > _SKIP_MIN_F
                                 and -_SKIP_MAX_NU < nu1 < _SKIP_MAX_NU
                                 and vs1[5] < _SKIP_ARC * o1[10] and vs1[6] < _SKIP_ARC * o1[11]
                                 and vs1[4] > _SKIP_MIN_Q and vs1[7] == ob[0][7])
                break
            self._skip_ok = False
            if it == _NEWTON_MAX:
                break
            # residual of the theta step on the block rows, theta (f_B(new) - prediction
            # with the matrix tangent J that the solve used)
            rg, Jw_p, Jw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau = J
            dw = Jw_p * dwp + Jw_s * dws
            dTs = dw + dTq[0] * d0 + dTq[1] * d1 + dTq[2] * d2 + dTq[3] * d3
            dTp = rg * dw + dTpq[0] * d0 + dTpq[1] * d1 + dTpq[2] * d2 + dTpq[3] * d3
            ddL = ell[0] * d0 + ell[1] * d1 + ell[2] * d2 + ell[3] * d3
            ddLdot = (ell[0] * (v1[_XP] - vb[_XP]) + ell[1] * (v1[_BP] - vb[_BP])
                      + ell[2] * (v1[_XS] - vb[_XS]) + ell[3] * (v1[_BS] - vb[_BS]))
            dFpd = kp * ddL + sp * dTp + tau * kp * ddLdot
            dFsd = ks * ddL + ss * dTp + tau * ks * ddLdot
            fb1, fbb = E1[0], Eb[0]
            th = st.theta
            r = [0.0] * N_Q
            r[_TP] = th * (fb1[0] - fbb[0] + dTp)
            r[_TS] = th * (fb1[1] - fbb[1] - dTs)
            r[_XP] = th * (fb1[2] - fbb[2] + g[0] * dFpd)
            r[_BP] = th * (fb1[3] - fbb[3] + g[1] * dFpd)
            r[_XS] = th * (fb1[4] - fbb[4] + g[2] * dFsd)
            r[_BS] = th * (fb1[5] - fbb[5] + g[3] * dFsd)
            self._refactor(E1[1], None)      # Newton: the tangent at the iterate
            J = self._Jw
            out = st.correct(r)
            qb, vb, Eb = q1, v1, E1
            self.n_newton += 1
        if fric:
            # bristles: exact update at the start velocity, corrected to first order for
            # the mean velocity over the step (the force used), within |z| <= g_max/sigma0
            nf = len(fric)
            k = 0
            for wbar, (s2, ds, zm0, zm1), zn, dF, w, N in zip(
                    out[2 * N_Q:2 * N_Q + nf], self._fric_z, zns, fdF, wf, Ns):
                z = zn + (dF - s2) * ds * (wbar - w)
                zm = zm0 + zm1 * N
                zs[k] = zm if z > zm else (-zm if z < -zm else z)
                k += 1
            self._wf = out[2 * N_Q + nf:]
        self._q, self._v = q1, v1
        self._E = E1
        self._T_p = T_p
        self.W_slip += abs(T_s * (r_g * v[_TP] - v[_TS])) * h
        self.t += h

    # -- outputs ----------------------------------------------------------------------
    def _spring_torque(self, name: str) -> float:
        """Spring + damper torque k g.q + c g.qd of a named spring of eq 14 [N m]."""
        k, c, row = self._sensed[name]
        q, v = self._q, self._v
        return sum((k * q[i] + c * v[i]) * gi for i, gi in row)

    @property
    def sensors(self) -> dict:
        """What the rig's sensors see, true values [rad, rad/s, N m] (COMMON.md keys).

        T_in: torque converter spring + damper (input shaft); T_ds: driveshaft spring +
        damper (at the driveshaft); T_lm: the driveshaft torque at the load motor,
        T_ds / fixed_gear_ratio (fixed-gear inertia lumped into J_l)."""
        q, v = self._q, self._v
        T_ds = self._spring_torque("driveshaft")
        return {
            "theta_mp": q[_TMP], "omega_mp": v[_TMP], "T_mp_act": self.amp_mp.T_act,
            "theta_ms": q[_TMS], "omega_ms": v[_TMS], "T_ms_act": self.amp_ms.T_act,
            "omega_p": v[_TP], "omega_s": v[_TS],
            "theta_d": q[_TD], "omega_d": v[_TD], "T_d_act": self.inv_d.T_act,
            "theta_l": q[_TL], "omega_l": v[_TL], "T_l_act": self.inv_l.T_act,
            "T_in": self._spring_torque("converter"),
            "T_ds": T_ds,
            "T_lm": T_ds / self.params.driveline.fixed_gear_ratio,
        }

    def variator_state(self) -> tuple:
        """The belt and variator at the current state, as the step sees them:
        (VariatorState, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, phi_p, phi_s) [SI].

        The step's own evaluation is reused; where the step skipped it (a linear
        prediction, see step) it is made here, and not kept: reading the state must not
        change the trajectory."""
        E = self._E
        if E is None or self._skipped:
            E = self._belt(self._q, self._v, self._T_p)
        return E[2]

    @property
    def truth(self) -> dict:
        """The full internal state for logging [SI]: r_g, nu, x_p, x_s, F_p, F_s, S_0, S_1,
        Q_0, phi_1, phi_2, T_p, T_s, omega_p, omega_s, regime, W_slip, dL, R_p, R_s and
        q_<name>, qd_<name> for the 12 coordinates. F_p, F_s, T_s, T_p are the consistent
        values of the step (T_p fixed point); S_0 .. regime those of the variator
        evaluated at the step's predicted T_p."""
        vs, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL = self.variator_state()[:10]
        q, v = self._q, self._v
        d = {"t": self.t, "r_g": r_g, "nu": nu, "x_p": q[_XP], "x_s": q[_XS],
             "F_p": F_p, "F_s": F_s, "S_0": vs.S_0, "S_1": vs.S_1, "Q_0": vs.Q_0,
             "phi_1": vs.phi_1, "phi_2": vs.phi_2, "T_p": T_p, "T_s": T_s,
             "omega_p": v[_TP], "omega_s": v[_TS], "regime": vs.regime,
             "W_slip": self.W_slip, "dL": dL, "R_p": R_p, "R_s": R_s}
        for i, name in enumerate(Q_NAMES):
            d["q_" + name] = q[i]
            d["qd_" + name] = v[i]
        return d
