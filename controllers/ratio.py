"""Ratio control (paper 5.1): PID on the primary servo position theta_mp -> T_mp.

The sequence sets a ratio r_g and a shift rate (primary sheave speed |dx_p/dt| [m/s], the
paper's 2 mm/s). ``RatioReference`` turns them into a rate-limited ratio trajectory
r_g_ref(t) with |dr_g_ref/dt| = shift_rate / |dx_p/dr_g(r_g_ref)|, and from it, through the
variator geometry of plant/kinematics.py, the servo references: theta_mp_ref, omega_mp_ref
(for the PID's rate term and feed-forward) and omega_ms_ref (for the clamping loop's
velocity feedback, which lets M_s follow the unequal secondary sheave travel).
"""
from __future__ import annotations

from plant.kinematics import Kinematics

from controllers.gains import RatioGains
from controllers.pid import PID

__all__ = ["RatioReference", "RatioTrim", "RatioController"]

# derivatives along the ratio path are refreshed when the ratio moved by this much
_R_TOL = 1e-3


class RatioReference:
    """Rate-limited ratio reference and the servo references it implies.

    The primary sheave position x_p is linear in theta_mp (eq 9, worm rigid), so a sheave
    speed limit is a rate limit on theta_mp_ref: theta_mp_ref ramps at
    |dtheta_mp/dx_p| * shift_rate towards the angle of the setpoint ratio and lands on
    it exactly; r_g_ref = ratio_from_servo(theta_mp_ref). omega_mp_ref is the step of
    theta_mp_ref per dt; omega_ms_ref = dtheta_ms/dr_g * dr_g_ref/dt with the derivatives
    (Kinematics.dservo_dr) refreshed every 0.001 of ratio (< 1 % error), which is what
    keeps a shifting step to one Newton solve of eq 11.

    Attributes after ``update``: r_g_ref [-], r_g_dot_ref [1/s], theta_mp_ref [rad],
    omega_mp_ref, omega_ms_ref [rad/s], x_p_dot_ref [m/s], dth_mp_dr, dth_ms_dr [rad]
    (at r_g_ref). A setpoint outside the variator's geometry (or not finite) is ignored,
    and a shift rate that is not > 0 holds the reference where it is.
    """

    __slots__ = ("kin", "dt", "shift_rate_max", "dth_dx", "r_g_ref", "r_g_dot_ref",
                 "theta_mp_ref", "omega_mp_ref", "omega_ms_ref", "x_p_dot_ref", "_sp",
                 "_theta_target", "dth_mp_dr", "dth_ms_dr", "_r_d")

    def __init__(self, kin: Kinematics, dt: float, shift_rate_max: float, r_g0: float = 1.0):
        self.kin = kin
        self.dt = float(dt)
        self.shift_rate_max = float(shift_rate_max)
        # the map sheaves -> servo angles is linear: dtheta_mp/dx_p [rad/m]
        self.dth_dx = float(kin.servo_angles_for_sheaves(1.0, 0.0)[0])
        self.reset(r_g0)

    def reset(self, r_g: float) -> None:
        self.r_g_ref = self._sp = float(r_g)
        self.theta_mp_ref = self.kin.servo_angles_for_ratio(self.r_g_ref)[0]
        self._theta_target = self.theta_mp_ref
        self._r_d = -1.0
        self._derivatives(self.r_g_ref)
        self._hold()

    def _hold(self) -> None:
        self.r_g_dot_ref = self.omega_mp_ref = self.omega_ms_ref = self.x_p_dot_ref = 0.0

    def _derivatives(self, r: float) -> None:
        if not -_R_TOL < r - self._r_d < _R_TOL:
            dmp, dms = self.kin.dservo_dr(r)
            self.dth_mp_dr, self.dth_ms_dr = float(dmp), float(dms)
            self._r_d = r

    def update(self, r_g_sp: float, shift_rate: float) -> float:
        if r_g_sp != self._sp:
            try:
                self._theta_target = self.kin.servo_angles_for_ratio(r_g_sp)[0]
                self._sp = r_g_sp
            except (ValueError, TypeError):      # NaN or beyond the geometry: ignored
                pass
        diff = self._theta_target - self.theta_mp_ref
        if diff == 0.0 or not shift_rate > 0.0:
            self._hold()
            return self.r_g_ref
        rate = shift_rate if shift_rate < self.shift_rate_max else self.shift_rate_max
        step_max = rate * self.dt * abs(self.dth_dx)
        r_old = self.r_g_ref
        if -step_max <= diff <= step_max:
            step = diff
            self.theta_mp_ref = self._theta_target
            r = self._sp
        else:
            step = step_max if diff > 0.0 else -step_max
            self.theta_mp_ref += step
            r = self.kin.ratio_from_servo(self.theta_mp_ref)
        inv_dt = 1.0 / self.dt
        rdot = (r - r_old) * inv_dt
        self._derivatives(r)
        self.omega_mp_ref = step * inv_dt
        self.x_p_dot_ref = self.omega_mp_ref / self.dth_dx
        self.omega_ms_ref = self.dth_ms_dr * rdot
        self.r_g_dot_ref = rdot
        self.r_g_ref = r
        return r


class RatioTrim:
    """Slow integral trim of theta_mp_ref so that the ESTIMATED ratio meets r_g_ref.

    Why: theta_mp_ref comes from the rigid, unloaded geometry (paper 5.1), but the belt
    stretches by 0.1-0.6 mm under the clamping force and the worm and bearings give, so
    at r_g 2 the true ratio sits 1.3 % below a perfectly held servo angle. The estimate
    from both servo angles (controllers/estimate.py) sees it; this loop closes it:
    d theta_trim/dt = trim_rate * (r_g_ref - r_g_est) * dtheta_mp/dr_g, limited to
    +-trim_max of ratio. While the reference moves it runs at ``rate_shift`` (0: not at
    all): the stretch error grows with the ratio during a shift (0.1 % at r_g 0.5, 1.3 %
    at 2, 0.2 N m) and is much larger than the servo's tracking lag (0.07 %), so
    trimming along keeps the ratio on the reference when the shift ends instead of 1.3 %
    short of it (which the trim at rest would then have to close after the fact).

    Hysteresis (relative ratio error |r_g_ref - r_g_est| / r_g_ref): after a shift the
    trim runs until the error is below ``band_in`` and then rests until it exceeds
    ``band_out``. Why: every upward correction of the ratio at a held secondary servo
    torque forces the secondary sheave open against its spindle friction and leaves F_s
    on the upper branch of the friction hysteresis (at r_g 2, 0.4 N m: 20.6 kN instead
    of the 18 kN the paper measures, section 5.2); the belt stretch of a clamping step
    (0.35 % at r_g 2, 0.2 -> 0.4 N m) stays inside the band, and a trim at rest leaves
    the reference constant so that the ratio servo can hand the hold to the worm
    friction (RatioController). band_in = band_out = 0: always on.
    """

    __slots__ = ("dt", "rate", "trim_max", "band_in", "band_out", "rate_shift", "theta",
                 "active")

    def __init__(self, rate: float, trim_max: float, dt: float, band_in: float = 0.0,
                 band_out: float = 0.0, rate_shift: float = 0.0):
        self.dt = float(dt)
        self.rate, self.trim_max = float(rate), float(trim_max)
        self.band_in, self.band_out = float(band_in), float(band_out)
        self.rate_shift = float(rate_shift)
        self.theta = 0.0
        self.active = True

    @classmethod
    def from_gains(cls, g: RatioGains, dt: float) -> "RatioTrim":
        return cls(g.trim_rate, g.trim_max, dt, g.trim_band_in, g.trim_band_out,
                   g.trim_rate_shift)

    def reset(self, theta: float = 0.0) -> None:
        self.theta = float(theta)
        self.active = True

    def update(self, r_g_ref: float, r_g_est: float, dth_dr: float, at_rest: bool,
               valid: bool) -> float:
        """-> theta_trim [rad] to add to theta_mp_ref; dth_dr = dtheta_mp/dr_g at r_g_ref."""
        if not at_rest:
            self.active = True               # after every shift: trim into band_in
            rate = self.rate_shift
        else:
            rate = self.rate
        if valid and rate > 0.0:
            e = r_g_ref - r_g_est
            if at_rest:
                rel = (e if e >= 0.0 else -e) / r_g_ref
                if self.active:
                    if rel < self.band_in:
                        self.active = False
                elif rel > self.band_out:
                    self.active = True
            if self.active:
                th = self.theta + rate * self.dt * e * dth_dr
                lim = self.trim_max * (dth_dr if dth_dr > 0.0 else -dth_dr)
                self.theta = lim if th > lim else (-lim if th < -lim else th)
        return self.theta


class RatioController:
    """theta_mp_ref -> T_mp: PID with the rate term on omega_mp_ref - omega_mp (the
    amplifier's measured rate, so no differentiated position noise) and a viscous plus
    Coulomb feed-forward on omega_mp_ref.

    Hold mode (paper 5.2: the worm friction provides the hold torque, T_mp ~ 0 while not
    shifting): once the reference has been constant for ``hold_delay`` and the position
    error is within ``hold_band``, the PID goes to manual and its output decays to zero
    with time constant ``hold_tau`` (slowly: a sudden drop lets the wound-up worm break
    away and the ratio drifts); the integrator tracks the output, so the PID re-engages
    bumplessly when the reference moves or the error exceeds ``hold_exit``.
    ``holding`` is the mode (hold_band = 0: never).
    """

    __slots__ = ("g", "pid", "T_ff", "holding", "rest", "_ref_prev", "_decay", "dt")

    def __init__(self, gains: RatioGains, dt: float):
        self.g = gains
        self.dt = float(dt)
        self.pid = PID(gains.pid(), dt)
        self.T_ff = 0.0
        self._decay = 1.0 - dt / gains.hold_tau if gains.hold_tau > dt else 0.0
        self.holding = False
        self.rest = 0.0
        self._ref_prev = float("nan")

    def feed_forward(self, omega_mp_ref: float) -> float:
        g = self.g
        x = omega_mp_ref / g.ff_eps
        sat = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        return g.ff_viscous * omega_mp_ref + g.ff_coulomb * sat

    def reset(self, T_mp_act: float, theta_mp: float, theta_mp_ref: float) -> None:
        self.T_ff = 0.0
        self.pid.reset(u0=T_mp_act, y=theta_mp, r=theta_mp_ref)
        self.pid.set_auto()
        self.holding = False
        self.rest = 0.0
        self._ref_prev = float("nan")

    def _hold(self, theta_mp_ref: float, omega_mp_ref: float, theta_mp: float) -> None:
        """The hold mode's state machine, before the PID step."""
        g, pid = self.g, self.pid
        if omega_mp_ref != 0.0 or theta_mp_ref != self._ref_prev:
            self.rest = 0.0
        else:
            self.rest += self.dt
        self._ref_prev = theta_mp_ref
        e = theta_mp_ref - theta_mp
        e = e if e >= 0.0 else -e
        if self.holding:
            if self.rest == 0.0 or not e <= g.hold_exit:
                self.holding = False
                pid.set_auto()
        elif self.rest >= g.hold_delay and e < g.hold_band:
            self.holding = True
        if self.holding:
            pid.set_manual(pid.u * self._decay)

    def update(self, theta_mp_ref: float, omega_mp_ref: float, theta_mp: float,
               omega_mp: float) -> float:
        if self.g.hold_band > 0.0:
            self._hold(theta_mp_ref, omega_mp_ref, theta_mp)
        self.T_ff = ff = self.feed_forward(omega_mp_ref)
        return self.pid.update(theta_mp_ref, theta_mp, ff=ff, rate_ref=omega_mp_ref,
                               rate_meas=omega_mp)
