"""Slip control (beyond the paper; conclusions and section 3.4): regulate the variator slip
nu to a reference near the traction maximum by LOWERING the clamping force.

Law (relative correction around a torque feed-forward)::

    T_ff   = sf * F_s(T_s_est) / clamp_gain,  F_s = |T_s| cos(beta) / (2 mu_max R_s)  (eq 16)
    T_base = max(T_ff, F_s_min / clamp_gain)                           (clamping floor)
    u      = PI(db(nu - nu_ref) / g), limited to [u_min, u_max]; g = mu/mu' at (nu_ref, r_g)
             (the error counts up_factor times when positive: clamp up fast, release slowly;
             db: deadband of +-nu_band, so the PI does not hunt against a stuck spindle)
    T_ms   = T_base * (1 + notch(u)), limited to [floor, T_ms_max]

Why multiplicative: with the load holding T_s, mu F_s is constant, so
d nu = -(mu/mu') dF_s/F_s = -g du: the loop gain in u is g, independent of the load; a
load step is taken by the feed-forward at once and the integrator keeps its meaning.
Why the PI acts on e/g: g goes from about 0.02 (low slip, OD) to 0.1 and more near the
traction maximum; dividing by it (the traction curve of plant/traction.py is the
controller's model) makes the loop kp_rel + 2 pi crossover_hz / s everywhere, so 1 Hz
stays a decade below the 6.9 Hz actuation resonance (paper 3.3, conclusions), where the
notch removes what is left. More slip than wanted (e > 0) raises u, hence T_ms.

Where mu' is small or negative (at and past the maximum, paper 3.4: c_br < 0, RHP poles)
no loop this slow can hold the slip: the reference is limited to slips where
g <= g_max (a table over r_g built once from the traction curve), and the gross-slip
guard in controllers/clamping.py clamps up at once above nu_gross, or earlier when the
slip, extrapolated t_pred ahead at its present rate, would be there.

mu_max(r_g) is plant.traction.mu_peak, R_s(r_g) plant.kinematics.Kinematics.radii_for_ratio,
g from plant.traction.mu_and_slope; all at the ratio reference, refreshed every 0.001 of
ratio (< 0.1 % error) and when the reference changes.
"""
from __future__ import annotations

from functools import lru_cache

from plant import traction
from plant.kinematics import Kinematics

from controllers.estimate import clamp_for_torque
from controllers.filters import LowPass, Notch
from controllers.gains import SlipGains
from controllers.pid import PID

__all__ = ["SlipLoop"]

# R_s, mu_max and g are refreshed when the ratio has moved by this much: < 0.1 % of R_s
_R_TOL = 1e-3
# the table of the largest admissible slip reference over r_g
_TAB_R0, _TAB_DR, _TAB_N = 0.2, 0.01, 331          # r_g 0.2 .. 3.5


def _g(nu: float, r_g: float, tp) -> float:
    """g = mu/mu' [-] at slip nu and ratio r_g (inf where the curve is flat or falling)."""
    m, d = traction.mu_and_slope(nu, r_g, tp)
    return m / d if d > 0.0 else float("inf")


@lru_cache(maxsize=16)
def nu_limit_table(tp, g_max: float) -> tuple:
    """Largest slip with mu/mu' <= g_max, on the grid r_g = 0.2 + 0.01 k (bisection:
    g grows with slip up to the maximum of the traction curve)."""
    out = []
    for k in range(_TAB_N):
        r = _TAB_R0 + _TAB_DR * k
        lo, hi = 0.0, 0.2
        if _g(hi, r, tp) <= g_max:
            out.append(hi)
            continue
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _g(mid, r, tp) <= g_max:
                lo = mid
            else:
                hi = mid
        out.append(lo)
    return tuple(out)


class SlipLoop:
    """The slip PI and its feed-forward; ``clamping.ClampingController`` runs the modes."""

    __slots__ = ("g", "kin", "traction", "beta", "clamp_gain", "T_floor", "pid", "lp_nu",
                 "lp_T", "notch", "T_ff", "T_base", "u_n", "nu_f", "T_s_est", "_r", "_Rs",
                 "_mu", "nu_lim", "gs", "nu_ref", "_sched", "_table", "_i_before", "_T_target",
                 "lp_dnu", "dnu", "dt")

    def __init__(self, gains: SlipGains, kin: Kinematics, params, dt: float):
        if params.traction is None:
            raise ValueError("slip control needs the traction section of the plant "
                             "parameters (mu_max for the feed-forward)")
        self.g = gains
        self.kin = kin
        self.traction = params.traction
        self.beta = params.geometry.beta
        self.clamp_gain = kin.clamp_gain
        self.T_floor = gains.F_s_min / self.clamp_gain
        self.pid = PID(gains.pid(), dt)
        self.lp_nu = LowPass(gains.tau_nu, dt)
        self.lp_T = LowPass(gains.tau_T, dt)
        self.lp_dnu = LowPass(gains.tau_dnu, dt)
        self.dnu = 0.0
        self.dt = float(dt)
        self.notch = Notch(gains.notch_hz, gains.notch_q, dt)
        self.T_ff = self.T_base = self.u_n = self.nu_f = self.T_s_est = 0.0
        self._r = -1.0
        self._Rs = self._mu = 0.0
        self._table = nu_limit_table(params.traction, gains.g_max)
        self.nu_lim = gains.nu_ref_max
        self.gs = gains.g_max
        self.nu_ref = 0.0
        self._sched = (-1.0, -1.0)
        self._i_before = 0.0
        self._T_target = 0.0

    def torque_estimate(self, T_s_sensor: float, T_load_sp: float) -> float:
        """|T_s| [N m] from the configured source, low-passed (runs every cycle)."""
        src = self.g.torque_source
        a, b = abs(T_s_sensor), abs(T_load_sp)
        x = a if src == "sensor" else (b if src == "setpoint" else (a if a > b else b))
        self.T_s_est = self.lp_T.update(x)
        return self.T_s_est

    def reset_slip(self, nu: float) -> None:
        """Filters at rest at slip ``nu`` (bumpless start)."""
        self.lp_nu.reset(nu)
        self.nu_f = nu
        self.lp_dnu.reset(0.0)
        self.dnu = 0.0

    def filter_slip(self, nu: float) -> float:
        """nu_f [-] (low-passed) and its rate dnu [1/s] (differenced, low-passed)."""
        nu_prev = self.nu_f
        self.nu_f = self.lp_nu.update(nu)
        self.dnu = self.lp_dnu.update((self.nu_f - nu_prev) / self.dt)
        return self.nu_f

    def predicted(self) -> float:
        """nu [-] t_pred ahead at the present rate: the guard's early trigger. Why: at LOW
        ratio the traction curve is flat beyond its maximum, a spindle stick-slip drops
        F_s in steps and the slip then runs from 1.5 to 5 % in about 150 ms, faster than
        the 6.9 Hz actuation can clamp up once nu itself is past nu_gross."""
        return self.nu_f + self.g.t_pred * self.dnu

    def feed_forward(self, r_g: float) -> float:
        """T_base [N m] for the current torque estimate at ratio r_g (floor included)."""
        if not -_R_TOL < r_g - self._r < _R_TOL:     # refreshed every 0.001 of ratio
            self._Rs = self.kin.radii_for_ratio(r_g)[1]
            self._mu = traction.mu_peak(r_g, self.traction)
            self._r = r_g
        F = self.g.safety_factor * clamp_for_torque(self.T_s_est, self._mu, self._Rs,
                                                    self.beta)
        self.T_ff = F / self.clamp_gain
        self.T_base = self.T_ff if self.T_ff > self.T_floor else self.T_floor
        return self.T_base

    def schedule(self, r_g: float, nu_ref: float) -> float:
        """The admissible slip reference at r_g and the scheduling variable g -> nu_ref."""
        r0, n0 = self._sched
        if nu_ref != n0 or not -_R_TOL < r_g - r0 < _R_TOL:
            g = self.g
            x = (r_g - _TAB_R0) / _TAB_DR
            k = int(x)
            k = 0 if k < 0 else (_TAB_N - 2 if k > _TAB_N - 2 else k)
            w = x - k
            w = 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)
            tab = self._table
            lim = tab[k] + w * (tab[k + 1] - tab[k])
            if g.nu_ref_max < lim:
                lim = g.nu_ref_max
            self.nu_lim = lim
            nu = 0.0 if not nu_ref > 0.0 else (lim if nu_ref > lim else nu_ref)
            gs = _g(nu, r_g, self.traction) if nu > 0.0 else 0.0
            self.gs = g.g_min if gs < g.g_min else (g.g_max if gs > g.g_max else gs)
            self.nu_ref = nu
            self._sched = (r_g, nu_ref)
        return self.nu_ref

    def start(self, T_ms_now: float, nu_ref: float) -> None:
        """Bumpless entry: the correction starts at what the current T_ms means."""
        g = self.g
        u0 = T_ms_now / self.T_base - 1.0
        u0 = g.u_max if u0 > g.u_max else (g.u_min if u0 < g.u_min else u0)
        self.pid.reset(u0=u0, y=0.0, r=0.0)
        self.notch.reset(u0)
        self.u_n = u0

    def target(self, nu_ref: float, T_ms_max: float) -> float:
        """One PI step; the T_ms [N m] the loop asks for (before the rate limit)."""
        # e = (nu - nu_ref) / g, up_factor times larger when positive: more slip than
        # wanted -> more clamping, quickly; less -> release slowly
        e = self.nu_f - nu_ref
        band = self.g.nu_band
        if band > 0.0:                  # deadband: no hunting against the spindle's stiction
            e = e - band if e > band else (e + band if e < -band else 0.0)
        e = e / self.gs
        if e > 0.0:
            e *= self.g.up_factor
        self._i_before = self.pid.i
        u = self.pid.update(0.0, -e)
        self.u_n = un = self.notch.update(u)
        T = self.T_base * (1.0 + un)
        self._T_target = T              # unclipped: track() sees the floor as a limit too
        lo = self.T_floor
        return lo if T < lo else (T_ms_max if T > T_ms_max else T)

    def track(self, T_applied: float) -> None:
        """Conditional anti-windup against the floor, T_ms_max and the rate limits: while
        the applied torque is held above the target (floor, fall rate) the integrator may
        not run further down, while held below it (T_ms_max, rise rate) not further up.

        Why not back-calculation to the applied value: the feed-forward flickers with the
        torque estimate; tracking the slowly falling applied value after each dip would
        ratchet the integrator upwards (more clamping than the slip asks for)."""
        pid = self.pid
        if T_applied > self._T_target:
            if pid.i < self._i_before:
                pid.i = self._i_before
        elif T_applied < self._T_target:
            if pid.i > self._i_before:
                pid.i = self._i_before

    def guard_torque(self, T_open_loop: float, T_now: float) -> float:
        """T_ms [N m] the gross-slip guard jumps to: at least the open-loop value, the top
        of the slip loop's authority and the present command."""
        T = self.T_base * (1.0 + self.g.u_max)
        if T_open_loop > T:
            T = T_open_loop
        return T if T > T_now else T_now
