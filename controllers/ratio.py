"""Ratio control (paper 5.1): PID on the primary servo position theta_mp -> T_mp.

The sequence sets a ratio r_g and a shift rate (primary sheave speed |dx_p/dt| [m/s], the
paper's 2 mm/s). ``RatioReference`` turns them into a rate-limited ratio trajectory
r_g_ref(t) with |dr_g_ref/dt| = shift_rate / |dx_p/dr_g(r_g_ref)|, and from it, through the
variator geometry of plant/kinematics.py, the servo references: theta_mp_ref, omega_mp_ref
(for the PID's rate term and feed-forward) and omega_ms_ref (for the clamping loop's
velocity feedback, which lets M_s follow the unequal secondary sheave travel).
"""
from __future__ import annotations

import math

from plant.kinematics import Kinematics

from controllers.gains import RatioGains
from controllers.pid import PID

__all__ = ["RatioReference", "RatioController"]


class RatioReference:
    """Rate-limited ratio reference and the servo references it implies.

    Attributes after ``update``: r_g_ref [-], r_g_dot_ref [1/s], theta_mp_ref,
    theta_ms_ref [rad], omega_mp_ref, omega_ms_ref [rad/s], x_p_dot_ref [m/s].
    The rate is taken at the current reference (explicit step); the reference lands
    exactly on the setpoint. A setpoint outside the variator's geometry, or a shift rate
    that is not > 0, holds the reference where it is.
    """

    __slots__ = ("kin", "dt", "shift_rate_max", "r_g_ref", "r_g_dot_ref", "theta_mp_ref",
                 "theta_ms_ref", "omega_mp_ref", "omega_ms_ref", "x_p_dot_ref", "_r_cached")

    def __init__(self, kin: Kinematics, dt: float, shift_rate_max: float, r_g0: float = 1.0):
        self.kin = kin
        self.dt = float(dt)
        self.shift_rate_max = float(shift_rate_max)
        self.reset(r_g0)

    def reset(self, r_g: float) -> None:
        self.r_g_ref = float(r_g)
        self.r_g_dot_ref = self.omega_mp_ref = self.omega_ms_ref = self.x_p_dot_ref = 0.0
        self._r_cached = None
        self._angles()

    def _angles(self) -> None:
        if self.r_g_ref != self._r_cached:
            self.theta_mp_ref, self.theta_ms_ref = self.kin.servo_angles_for_ratio(self.r_g_ref)
            self._r_cached = self.r_g_ref

    def update(self, r_g_sp: float, shift_rate: float) -> float:
        r = self.r_g_ref
        diff = r_g_sp - r
        if diff == 0.0 or not shift_rate > 0.0 or not math.isfinite(r_g_sp):
            self.r_g_dot_ref = self.omega_mp_ref = self.omega_ms_ref = self.x_p_dot_ref = 0.0
            return r
        rate = shift_rate if shift_rate < self.shift_rate_max else self.shift_rate_max
        kin = self.kin
        dxp, dxs = kin.dx_dr(r)
        dxp, dxs = float(dxp), float(dxs)
        step_max = rate * self.dt / abs(dxp)
        step = diff if -step_max <= diff <= step_max else math.copysign(step_max, diff)
        try:
            theta_mp, theta_ms = kin.servo_angles_for_ratio(r + step)
        except ValueError:                      # setpoint beyond the geometry: hold
            self.r_g_dot_ref = self.omega_mp_ref = self.omega_ms_ref = self.x_p_dot_ref = 0.0
            return r
        self.r_g_ref = r + step
        self._r_cached = self.r_g_ref
        self.theta_mp_ref, self.theta_ms_ref = theta_mp, theta_ms
        rdot = step / self.dt
        self.r_g_dot_ref = rdot
        dmp, dms = kin.servo_angles_for_sheaves(dxp, dxs)   # linear map: d theta / d r_g
        self.omega_mp_ref = dmp * rdot
        self.omega_ms_ref = dms * rdot
        self.x_p_dot_ref = dxp * rdot
        return self.r_g_ref


class RatioController:
    """theta_mp_ref -> T_mp: PID with the rate term on omega_mp_ref - omega_mp (the
    amplifier's measured rate, so no differentiated position noise) and a viscous plus
    Coulomb feed-forward on omega_mp_ref."""

    __slots__ = ("g", "pid", "T_ff")

    def __init__(self, gains: RatioGains, dt: float):
        self.g = gains
        self.pid = PID(gains.pid(), dt)
        self.T_ff = 0.0

    def feed_forward(self, omega_mp_ref: float) -> float:
        g = self.g
        x = omega_mp_ref / g.ff_eps
        sat = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        return g.ff_viscous * omega_mp_ref + g.ff_coulomb * sat

    def reset(self, T_mp_act: float, theta_mp: float, theta_mp_ref: float) -> None:
        self.T_ff = 0.0
        self.pid.reset(u0=T_mp_act, y=theta_mp, r=theta_mp_ref)

    def update(self, theta_mp_ref: float, omega_mp_ref: float, theta_mp: float,
               omega_mp: float) -> float:
        self.T_ff = ff = self.feed_forward(omega_mp_ref)
        return self.pid.update(theta_mp_ref, theta_mp, ff=ff, rate_ref=omega_mp_ref,
                               rate_meas=omega_mp)
