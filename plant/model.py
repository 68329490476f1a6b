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
  mu is the curves' times ``traction.scale`` (this belt against the measured curves);
  ``gross_slip(factor)`` scales it further (fault injection).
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
* End stops of the sheaves' stroke (params.Stops, the ``stops:`` section): beyond the
  primary's travel (r_g_min .. r_g_max) and the secondary's (secondary_margin further),
  a stiff spring and damper push the sheave back, never pull; their stiffness enters
  the step matrix while in contact.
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
on the implicit theta equations, relaxed from the third correction on (on the slack/taut
kink of the belt full Newton steps cycle between the two sides, each further apart).
Where it still does not converge (gross slip near standstill, where the falling traction
curve with dnu/domega ~ 1/omega_p is faster than the step) the step is done again from
its start as 4 steps of dt/4 of a twin plant, and such a step of dt/4 that does not
converge either as 4 of dt/16 (a belt chattering between slack and taut under hundreds
of N m near standstill needs them); a state that is no longer finite is a
PlantError, which the simulator reports instead of crashing. After a very good prediction the next evaluation is
skipped (its values are the prediction), at most every other step.

The per-step arithmetic (belt and variator evaluation, LuGre, the step with its tangent
bookkeeping and Newton corrections) is compiled: plant/stepkernel.py, on the flat arrays
this class sets up (plant/jit.py says why). Sensors and truth are built on request from
the stored state (no dict per step); truth_values() gives them as a tuple for logging.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant import stepkernel as sk
from plant.actuators import N_C as N_DC, N_S as N_DS, S_TACT
from plant.actuators import (ActuatorParams, Inverter, ServoAmp, actuator_params, as_reference,
                             drives_step)
from plant.config import ConfigError
from plant.integrator import DEFAULT_THETA, ThetaStep
from plant.kinematics import N_Q, Q_NAMES, Kinematics
from plant.linear import assemble
from plant.variator import REGIMES, VariatorModel, VariatorState
from plant.friction import lugre_constants

__all__ = ["Actuation", "Plant", "PlantError"]


class PlantError(RuntimeError):
    """The model cannot go on: its state left the range where it is defined (a numerical
    failure of the step, or a geometry the variator equations do not cover). The plant
    is then dead: the caller reports it and stops stepping it."""


_TP, _TMP, _ARP, _XP, _TS, _TMS, _ARS, _XS, _TD, _TL, _BP, _BS = range(N_Q)
_CLAMP = (_XP, _BP, _XS, _BS)          # the coordinates the clamping forces act on
_B6 = (_TP, _TS) + _CLAMP              # the belt and variator couple these six
_VS_FIELDS = ("F_p", "F_s", "S_0", "S_1", "Q_0", "phi_1", "phi_2", "regime", "dF_p_ddL",
              "dF_s_ddL", "dF_p_dT_p", "dF_s_dT_p")


_REAL = frozenset((float, int))    # torque references taken as they are (bool is not)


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
_TANGENT_TOL, _TOL_FRICTION = sk.TANGENT_TOL, sk.TOL_FRICTION   # (plant/stepkernel.py)
_SENSED = ("converter", "driveshaft")  # springs whose torque a sensor measures (T_in, T_ds)
_N = N_Q
_Q0 = sk._OUT_Q                                 # q, qd pairs in the outputs row
_T_IN, _T_DS = sk.N_TRUTH, sk.N_TRUTH + 1       # the sensed torques after the truth row


def _unpack(E) -> tuple:
    """A belt evaluation array (plant/stepkernel.py E layout) as (fb, tan, out) tuples."""
    e = E.tolist()
    fb = tuple(e[0:6])
    t = e[6:30]
    tan = (t[0], t[1], t[2], tuple(t[3:7]), tuple(t[7:11]), t[11], t[12], t[13], t[14],
           tuple(t[15:19]), tuple(t[19:23]), t[23])
    o = e[30:53]
    vs = VariatorState(*o[0:7], REGIMES[int(o[7])], *o[8:12])
    return fb, tan, (vs,) + tuple(o[12:23])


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
                 friction: bool = True, _depth: int = 0):
        try:
            self._build(params, dt, r_g, omega_p, theta, actuators, friction, _depth)
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError,
                ZeroDivisionError) as exc:
            # parameters that load (each within its own range) but make no model together,
            # e.g. a stiffness of 1e300: the file named, not a numpy traceback
            raise ConfigError(f"the plant model cannot be built from these parameters "
                              f"({type(exc).__name__}: {exc}); check the stiffness, inertia "
                              f"and damping values", getattr(params, "path", "") or
                              "plant parameters") from None
        if not (np.isfinite(self.M).all() and np.isfinite(self.K).all()
                and np.isfinite(self._buf).all()):
            raise ConfigError("the plant model cannot be built from these parameters (its "
                              "matrices or initial state are not finite); check the "
                              "stiffness, inertia and damping values",
                              getattr(params, "path", "") or "plant parameters")

    def _build(self, params, dt, r_g, omega_p, theta, actuators, friction, _depth) -> None:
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
        # the four drives, each a view of its row of DS (state) and DC (constants)
        self._DS, self._DC = DS, DC = np.zeros((4, N_DS)), np.zeros((4, N_DC))
        self.amp_mp, self.amp_ms = ServoAmp(act.mp, h, DS[0], DC[0]), ServoAmp(act.ms, h, DS[1], DC[1])
        self.inv_d, self.inv_l = Inverter(act.d, h, DS[2], DC[2]), Inverter(act.l, h, DS[3], DC[3])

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

        # the compiled step's arrays (plant/stepkernel.py layouts)
        KC = np.zeros(sk.N_KC)
        KC[sk.K_H], KC[sk.K_WD], KC[sk.K_WK], KC[sk.K_WKV] = h, st.wd, st.wk, st.wkv
        KC[sk.K_THETA], KC[sk.K_R0], KC[sk.K_2TB] = st.theta, kin.R0, self._2tb
        KC[sk.K_A], KC[sk.K_2A], KC[sk.K_L0], KC[sk.K_TAU] = kin.a, 2 * kin.a, kin.L0, self._tau_belt
        KC[sk.K_BETA], KC[sk.K_COSB] = self._beta, self._cosb
        KC[sk.K_INVW], KC[sk.K_INVGAIN] = 1.0 / abs(kin.w), 1.0 / kin.clamp_gain
        KC[sk.K_CP], KC[sk.K_CS], KC[sk.K_EPS] = kin.c_p, kin.c_s, self._tp.omega_eps
        stops = getattr(params, "stops", None)
        if stops is not None:               # the stroke's ends in x_p, x_s (eq 11 inverse)
            # the ratio's travel ends on the primary; the secondary's stroke reaches
            # further by stops.secondary_margin, so that it can still clamp the belt
            # (move out, lengthening the belt's path) with the ratio at either end
            xp_lo, xs_hi = kin.sheaves_for_ratio(stops.r_g_min)
            xp_hi, xs_lo = kin.sheaves_for_ratio(stops.r_g_max)
            m = stops.secondary_margin
            KC[sk.K_XP_LO], KC[sk.K_XP_HI] = xp_lo, xp_hi
            KC[sk.K_XS_LO], KC[sk.K_XS_HI] = xs_lo - m, xs_hi + m
            KC[sk.K_KSTOP], KC[sk.K_CSTOP] = stops.k, stops.c
        self._KC = KC
        self._ST = ST = np.zeros(sk.N_ST)   # t, W_slip, T_p of the previous step, ...
        ST[sk.S_GROSS] = self._tp.scale     # eq 16's mu factor (gross_slip: x factor)
        self._buf = st._buf                 # [q; v; f], the integrator's state
        self._sensed = {name: (lin.springs[name][0], lin.dampers[name][0],
                               [(int(i), float(lin.springs[name][1][i]))
                                for i in np.flatnonzero(lin.springs[name][1])])
                        for name in _SENSED}
        width = 3 + 2 * max(len(row) for _, _, row in self._sensed.values())
        self._SPR = np.zeros((len(_SENSED), width))     # sensed springs (sk.outputs)
        for r, name in enumerate(_SENSED):
            k, c, row = self._sensed[name]
            self._SPR[r, :3] = k, c, len(row)
            for j, (i, g) in enumerate(row):
                self._SPR[r, 3 + 2 * j:5 + 2 * j] = i, g
        self._out = np.zeros(sk.N_TRUTH + len(_SENSED))
        self._out_list, self._out_at, self._list_at, self._n_step = None, -1, -1, 0
        self._set_initial(float(r_g), float(omega_p))
        self._init_tolerances(st)
        KC[sk.K_FLOOR:sk.K_FLOOR + 8] = self._floor
        # friction elements: constants and state, one row each
        nf = len(self.friction)
        FC = np.zeros((nf, sk.N_FC))
        FS = np.zeros((nf, sk.N_FS))
        FP = np.full((nf, 4), -1, dtype=np.int64)
        FW = np.zeros((nf, 4))
        wf = self._W @ self._buf[N_Q:2 * N_Q]          # sliding velocities
        for k, fe in enumerate(self.friction):
            FC[k, :5] = fe.i0, fe.c0, fe.i1, fe.c1, fe.load
            FC[k, sk.F_KC:sk.F_KC + 11] = lugre_constants(fe.p, h)
            FC[k, sk.F_INVK:] = (fe.inv_kappa, fe.p.Fs, fe.p.load_s, fe.p.sigma2, fe.ds,
                                 fe.z_max0, fe.z_max1)
            # the bounds of the step's friction tangent around m (Plant.step)
            FS[k, sk.Z_MHI] = _TOL_FRICTION * fe.inv_kappa
            FS[k, sk.Z_MLO] = -_TANGENT_TOL * fe.inv_kappa
            FS[k, sk.Z_WF] = wf[k]
            for j, (pos, w) in enumerate(self._fr_pos[k]):
                FP[k, j], FW[k, j] = pos, w
        self._FC, self._FS = FC, FS
        self._FS_init = FS.copy() if _depth else None  # a twin's fresh start (_substeps)
        self._E = np.zeros(sk.N_E)          # belt evaluation at the current state
        self._J = np.zeros(24)              # the belt tangent in the factorised matrix
        self._band = np.zeros(24)
        self._kernel = sk.step_kernel
        self._saved = (np.empty(2 * N_Q), np.empty(sk.N_ST), np.empty(sk.N_E), np.empty_like(FS))
        # the dt/SUBSTEPS twin (_substeps) and its own, SUBSTEP_LEVELS deep, made now: not
        # inside a real-time cycle
        self._fine = Plant(params, dt=h / self.SUBSTEPS, theta=theta, actuators=act,
                           friction=friction, _depth=_depth + 1) if (
                               _depth < self.SUBSTEP_LEVELS and h / self.SUBSTEPS >= 1e-5) else None
        self.n_substepped = 0               # steps done again as sub-steps (diagnostics)
        self._kargs = (ST, KC, self.var.vc, self._tp.table(), self._E, self._J, self._band,
                       FC, FS, FP, FW, st._A0, st._ei, st._Gam, st._Phi, st._B, st._PQ,
                       self._buf) + self._saved + (self._SPR, self._out)
        self._warm()

    def _warm(self) -> None:
        """Compile (or load from the cache) the step now, on copies of the state: a
        real-time loop must not meet the compiler, or the cache load, in its first cycle."""
        args = tuple(a if not a.flags.writeable else a.copy() for a in self._kargs)
        self._kernel(0.0, 0.0, 0.0, 0.0, *args)
        self._evaluation()
        self._outputs()
        self._out_at = self._list_at = -1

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

    def gross_slip(self, factor: float) -> None:
        """Scale the traction coefficient mu of eq 16 by ``factor`` (1: normal) [-], on top
        of the belt's own ``traction.scale``."""
        factor = float(factor)
        if not (0.0 <= factor <= 10.0):
            raise ValueError(f"gross_slip factor must be in [0, 10], got {factor!r}")
        self._ST[sk.S_GROSS] = factor * self._tp.scale
        self._out_at = self._list_at = -1

    # -- one step ---------------------------------------------------------------------
    def _belt(self, q, v, T_pred: float) -> tuple:
        """Belt and variator at (q, v) (plant/stepkernel.py belt_eval, eqs 11-18, 24-31), as
        (fb, tan, out) for tests and studies: fb the six forces on (theta_p, theta_s, x_p,
        theta_bp, x_s, theta_bs), tan the tangent scalars (r_g, dT_s/domega_p,
        dT_s/domega_s, dT_s/dq, dT_p/dq, k_p, k_s, s_p, s_s, g, ell, tau) for _block, out =
        (VariatorState, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, phi_p, phi_s)."""
        E = np.empty(sk.N_E)
        sk.belt_eval(np.asarray(q, dtype=float), np.asarray(v, dtype=float), float(T_pred),
                     self._ST[sk.S_GROSS], self._KC, self.var.vc, self._tp.table(), E)
        return _unpack(E)

    @staticmethod
    def _block(wd, wk, r_g, dTw_p, dTw_s, dTq, dTpq, kp, ks, sp, ss, g, ell, tau) -> list:
        """The 36 weighted tangent values of the block, row-major (stepkernel.block_vals)."""
        T = np.array([r_g, dTw_p, dTw_s, *dTq, *dTpq, kp, ks, sp, ss, *g, *ell, tau], dtype=float)
        out = np.zeros(36)
        sk.block_vals(float(wd), float(wk), T, out)
        return out.tolist()

    def step(self, a: Actuation) -> None:
        """Advance by dt with the commanded torques ``a`` held over the step.

        One linearly implicit step (plant/integrator.py) with the exact tangents; then
        the belt and variator are evaluated at the new state (the next step's start
        values, so this costs nothing) and compared with their linear prediction. Where
        the variator's force law has a kink inside the step (a slack belt closing,
        macro-slip saturation of Q_0, a D/R switch) the prediction misses and the step
        continues as Newton's method on the implicit theta step (the belt forces
        re-linearised at the iterate), at most NEWTON_MAX corrections
        (plant/stepkernel.py: the compiled arithmetic). A step whose Newton iteration
        does not converge is done again from its start as SUBSTEPS shorter steps.
        """
        buf = self._buf
        # drives: mean torque over the step (plant/actuators.py)
        T_mp, T_ms, T_d, T_l = a.T_mp, a.T_ms, a.T_d, a.T_l
        if not (type(T_mp) in _REAL and type(T_ms) in _REAL and type(T_d) in _REAL
                and type(T_l) in _REAL):       # not a number: no torque, counted
            T_mp, T_ms, T_d, T_l = (as_reference(T_mp), as_reference(T_ms),
                                    as_reference(T_d), as_reference(T_l))
        T_mp, T_ms, T_d, T_l = drives_step(T_mp, T_ms, T_d, T_l, buf[_N + _TD], buf[_N + _TL],
                                           self._DS, self._DC)
        n = self._n_step = self._n_step + 1
        code = self._advance(T_mp, T_ms, T_d, T_l)
        if code == sk.STEP_OK:
            self._out_at = n            # the kernel left the outputs of the new state
        elif code == sk.STEP_FAILED:
            raise PlantError(f"the plant model failed at t = {self.t:.4f} s: its state "
                             "is no longer finite (a numerical blow-up of the step, or a "
                             "geometry outside the variator equations)")

    def _advance(self, T_mp: float, T_ms: float, T_d: float, T_l: float) -> int:
        """One step with these mean drive torques: STEP_OK (the kernel's own, its outputs
        left), STEP_UNCONVERGED (done, as sub-steps, or a last level's iterate that
        stands) or STEP_FAILED (the state is no longer finite)."""
        try:
            code = self._kernel(T_mp, T_ms, T_d, T_l, *self._kargs)
        except np.linalg.LinAlgError:
            code = sk.STEP_FAILED
        if code == sk.STEP_OK:
            return code
        if self._fine is None:
            return code                 # the last level: an iterate that is finite stands
        # Newton did not converge (or the state broke): the slip or contact dynamics are
        # faster than the step here (gross slip near standstill on a falling traction
        # curve, dnu/domega ~ 1/omega_p; a belt chattering between slack and taut). The
        # step is done again from its start as SUBSTEPS steps of dt/SUBSTEPS with the same
        # drive torques, each of them again so if it does not converge either.
        sv = self._saved                # the state at the start of the step (the kernel's)
        self._buf[:2 * _N] = sv[0]
        self._ST[:] = sv[1]
        self._E[:] = sv[2]
        self._FS[:] = sv[3]
        return sk.STEP_UNCONVERGED if self._substeps(T_mp, T_ms, T_d, T_l) else sk.STEP_FAILED

    SUBSTEPS = 4        # steps of dt/4 for a step whose Newton iteration did not converge
    SUBSTEP_LEVELS = 2  # and of dt/16 for such a step of dt/4

    def _substeps(self, T_mp, T_ms, T_d, T_l) -> bool:
        """The step as SUBSTEPS steps of a twin plant at dt/SUBSTEPS (the same model; its
        own step matrices), the state handed over and back: q, v, the bristles, the
        belt evaluation. Returns False if the state is no longer finite."""
        fine = self._fine
        ST, FST, FS, FFS = self._ST, fine._ST, self._FS, fine._FS
        fine._buf[:2 * _N] = self._buf[:2 * _N]
        FFS[:] = fine._FS_init                     # its own tangent bookkeeping, fresh
        FFS[:, sk.Z_Z] = FS[:, sk.Z_Z]
        FFS[:, sk.Z_WF] = FS[:, sk.Z_WF]
        FST[:] = 0.0
        FST[sk.S_TP], FST[sk.S_GROSS] = ST[sk.S_TP], ST[sk.S_GROSS]
        for _ in range(self.SUBSTEPS):
            if fine._advance(T_mp, T_ms, T_d, T_l) == sk.STEP_FAILED:
                return False
        self._buf[:2 * _N] = fine._buf[:2 * _N]
        FS[:, sk.Z_Z] = FFS[:, sk.Z_Z]
        FS[:, sk.Z_WF] = FFS[:, sk.Z_WF]
        FS[:, sk.Z_CV] = 0.0                       # the sliding cache is per step size
        self._E[:] = fine._E
        ST[sk.S_HASE], ST[sk.S_SKIPPED], ST[sk.S_SKIPOK] = 1.0, FST[sk.S_SKIPPED], 0.0
        ST[sk.S_HAST0] = 0.0                       # a new factorisation next step
        ST[sk.S_TP] = FST[sk.S_TP]
        ST[sk.S_WSLIP] += FST[sk.S_WSLIP]
        ST[sk.S_NEWTON] += FST[sk.S_NEWTON]
        ST[sk.S_NFACTOR] += FST[sk.S_NFACTOR]
        ST[sk.S_T] += self.h
        self.n_substepped += 1
        return True

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return float(self._ST[sk.S_T])

    @property
    def W_slip(self) -> float:
        """Slip work of the belt so far, integral of |T_s (r_g omega_p - omega_s)| [J]."""
        return float(self._ST[sk.S_WSLIP])

    @property
    def n_newton(self) -> int:
        """Newton corrections so far (diagnostics)."""
        return int(self._ST[sk.S_NEWTON])

    @property
    def n_factor(self) -> int:
        """Factorisations of the step matrix so far (diagnostics)."""
        return int(self._ST[sk.S_NFACTOR]) + self._stepper.n_factor

    @property
    def _q(self) -> list:
        return self._buf[:_N].tolist()

    @property
    def _v(self) -> list:
        return self._buf[_N:2 * _N].tolist()

    @property
    def _m(self) -> list:
        """The friction elements' tangents in the factorised matrix [SI]."""
        return self._FS[:, sk.Z_M].tolist()

    @property
    def _T_p(self) -> float:
        return float(self._ST[sk.S_TP])

    # -- outputs ----------------------------------------------------------------------
    @property
    def sensors(self) -> dict:
        """What the rig's sensors see, true values [rad, rad/s, N m] (COMMON.md keys).

        T_in: torque converter spring + damper (input shaft); T_ds: driveshaft spring +
        damper (at the driveshaft); T_lm: the driveshaft torque at the load motor,
        T_ds / fixed_gear_ratio (fixed-gear inertia lumped into J_l)."""
        o = self._outputs()
        T_ds = o[_T_DS]
        T_mp_act, T_ms_act, T_d_act, T_l_act = self._DS[:, S_TACT].tolist()
        return {
            "theta_mp": o[_Q0 + 2 * _TMP], "omega_mp": o[_Q0 + 2 * _TMP + 1],
            "T_mp_act": T_mp_act,
            "theta_ms": o[_Q0 + 2 * _TMS], "omega_ms": o[_Q0 + 2 * _TMS + 1],
            "T_ms_act": T_ms_act,
            "omega_p": o[_Q0 + 2 * _TP + 1], "omega_s": o[_Q0 + 2 * _TS + 1],
            "theta_d": o[_Q0 + 2 * _TD], "omega_d": o[_Q0 + 2 * _TD + 1],
            "T_d_act": T_d_act,
            "theta_l": o[_Q0 + 2 * _TL], "omega_l": o[_Q0 + 2 * _TL + 1],
            "T_l_act": T_l_act,
            "T_in": o[_T_IN],
            "T_ds": T_ds,
            "T_lm": T_ds / self.params.driveline.fixed_gear_ratio,
        }

    def _outputs(self) -> list:
        """The truth row and sensed torques (stepkernel.outputs) of the current step,
        computed once per step however often they are read."""
        n = self._n_step
        if self._list_at != n:
            if self._out_at != n:
                sk.outputs(self._buf, self._ST, self._KC, self.var.vc, self._tp.table(),
                           self._E, self._SPR, self._out)
                self._out_at = n
            self._out_list = self._out.tolist()
            self._list_at = n
        return self._out_list

    def _evaluation(self) -> np.ndarray:
        """The belt evaluation at the current state as the step sees it (E layout): the
        step's own, or, where the step skipped it (a linear prediction, see step), made
        here and not kept: reading the state must not change the trajectory."""
        ST = self._ST
        if ST[sk.S_HASE] == 0.0 or ST[sk.S_SKIPPED] != 0.0:
            E = np.empty(sk.N_E)
            buf = self._buf
            sk.belt_eval(buf[:_N], buf[_N:2 * _N], ST[sk.S_TP], ST[sk.S_GROSS], self._KC,
                         self.var.vc, self._tp.table(), E)
            return E
        return self._E

    def variator_state(self) -> tuple:
        """The belt and variator at the current state, as the step sees them:
        (VariatorState, nu, T_s, T_p, F_p, F_s, r_g, R_p, R_s, dL, phi_p, phi_s) [SI]."""
        return _unpack(self._evaluation())[2]

    def truth_values(self) -> tuple:
        """The values of :attr:`truth` in the order of :attr:`truth_keys` (for logging:
        no dict per step)."""
        row = self._outputs()[:sk.N_TRUTH]
        row[16] = REGIMES[int(row[16])]
        return tuple(row)

    truth_keys = ("t", "r_g", "nu", "x_p", "x_s", "F_p", "F_s", "S_0", "S_1", "Q_0", "phi_1",
                  "phi_2", "T_p", "T_s", "omega_p", "omega_s", "regime", "W_slip", "dL", "R_p",
                  "R_s") + tuple(x for name in Q_NAMES for x in ("q_" + name, "qd_" + name))

    @property
    def truth(self) -> dict:
        """The full internal state for logging [SI]: r_g, nu, x_p, x_s, F_p, F_s, S_0, S_1,
        Q_0, phi_1, phi_2, T_p, T_s, omega_p, omega_s, regime, W_slip, dL, R_p, R_s and
        q_<name>, qd_<name> for the 12 coordinates. F_p, F_s, T_s, T_p are the consistent
        values of the step (T_p fixed point); S_0 .. regime those of the variator
        evaluated at the step's predicted T_p."""
        return dict(zip(self.truth_keys, self.truth_values()))
