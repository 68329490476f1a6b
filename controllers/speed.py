"""Driveline loops: primary shaft speed with the driving motor, load torque with the load
motor (paper 5.1: "the primary shaft velocity is controlled using a PI controller").

Speed: the setpoint omega_p is ramped (omega_p_rate) into the reference omega_ref. T_d
within +-T_d_max (conditional anti-windup) is a PI split over two sensors plus two
feed-forwards:

    T_d = kp (omega_ref - omega_d) + ki int(omega_ref - omega_p)
          + load_ff r_g T_load + accel_ff J(r_g) a_ref,
    J(r_g) = J_primary + r_g^2 J_secondary   (the driveline at the primary shaft)

with a_ref the reference's acceleration (its slope per cycle).

Why the split: T_d acts on the motor, and the primary shaft sits behind the torque
converter spring (the 24.9 Hz mode, paper 3.3). Proportional action on omega_p is
non-collocated and with kp = 6 N m s/rad it drove that mode unstable on the simulated
rig (26.7 Hz, +-4 rad/s at r_g 0.5); on the motor speed omega_d (collocated) it damps
it. In lock-up omega_d = omega_p at steady state, and the integral acts on omega_p, so the
primary shaft speed is what is held (paper 5.1). The load feed-forward (eq 17, lossless:
the primary torque that holds the speed against the ramped load) makes a load step
hardly move the speed.

Why the inertia feed-forward: without it the integrator carries the torque that
accelerates the driveline (J a, about 10 N m at 30 rad/s^2 and r_g 0.5). When a ramp
ends, that torque is still there: the speed runs through the setpoint (through zero at
the end of a spin-down) while the integrator unwinds. With the feed-forward the
integrator holds only what the model does not know (friction, small rotating parts), and
the torque goes with the acceleration. How the acceleration ends is the setpoint's
shape: a sequence's ramp with `round` fades it out before its target is reached
(rig/sequence/model.py ramp_fraction), so the shafts' inertia torques do too and the
driveshaft's 9 Hz mode is not set ringing (docs/sequences.md, "Ending a run quietly").
A filter here could only round a ramp's end after the setpoint has arrived, lagging it.

Load: the setpoint T_load is the load torque at the SECONDARY shaft (the paper's T_sec),
ramped at T_load_rate. The load motor sits behind the final drive and the fixed gear:
theta_l = load_ratio * theta_s with load_ratio = fixed_gear / final_drive
(plant.params.Driveline), so by virtue of power T_l = -T_load / load_ratio; the minus sign
because a positive load brakes the driving sense of rotation (plant.kinematics sign
conventions: theta_l positive in the driving sense).
"""
from __future__ import annotations

from controllers.filters import RateLimiter
from controllers.gains import LoadGains, SpeedGains
from controllers.pid import PID

__all__ = ["SpeedController", "LoadController"]


class SpeedController:
    """The primary speed loop. ``inertia`` = (J_primary, J_secondary) [kg m^2]: the
    driveline's inertia at the primary and at the secondary shaft, J(r_g) = J_primary +
    r_g^2 J_secondary for the acceleration feed-forward (None: no such feed-forward)."""
    __slots__ = ("g", "pid", "ref", "w_ref", "a_ref", "J_p", "J_s", "T_ff", "dt")

    def __init__(self, gains: SpeedGains, dt: float,
                 inertia: tuple[float, float] | None = None):
        self.g = gains
        self.dt = float(dt)
        self.pid = PID(gains.pid(), dt)
        self.ref = RateLimiter(gains.omega_p_rate, None, dt)    # the ramp
        self.w_ref = 0.0        # rad/s, the reference the loop follows
        self.a_ref = 0.0        # rad/s^2, its acceleration
        self.J_p, self.J_s = (0.0, 0.0) if inertia is None else map(float, inertia)
        self.T_ff = 0.0

    def feed_forward(self, r_g: float, T_load: float) -> float:
        """The load's torque at the primary shaft and the torque that accelerates the
        driveline along the reference [N m]."""
        return (self.g.load_ff * r_g * T_load
                + self.g.accel_ff * (self.J_p + r_g * r_g * self.J_s) * self.a_ref)

    def reset(self, T_d_act: float, omega_p: float, r_g: float, T_load: float,
              omega_d: float | None = None) -> None:
        """Bumpless start at rest on the reference: omega_ref = omega_p, no acceleration."""
        self.ref.reset(omega_p)
        self.w_ref, self.a_ref = float(omega_p), 0.0
        w_d = omega_p if omega_d is None else omega_d
        self.T_ff = ff = self.feed_forward(r_g, T_load) + self.g.kp * (omega_p - w_d)
        self.pid.reset(u0=T_d_act, y=omega_p, r=omega_p, ff=ff)

    def update(self, omega_p_sp: float, omega_p: float, r_g: float, T_load: float,
               omega_d: float | None = None) -> float:
        """omega_p_sp, omega_p, omega_d [rad/s] (omega_d None: omega_p), r_g [-],
        T_load [N m, ramped] -> T_d [N m]."""
        if omega_p_sp == omega_p_sp:                 # a NaN setpoint holds the ramp
            self.ref.update(omega_p_sp)
        w_ref = self.ref.y
        self.a_ref = (w_ref - self.w_ref) / self.dt
        self.w_ref = w_ref
        w_d = omega_p if omega_d is None else omega_d
        self.T_ff = ff = self.feed_forward(r_g, T_load)
        # the PID carries the integral (on omega_p); the proportional part on omega_d
        # enters as a feed-forward so that limits and anti-windup see the whole output
        return self.pid.update(w_ref, omega_p, ff=ff + self.g.kp * (w_ref - w_d))


class LoadController:
    __slots__ = ("g", "ratio", "ref", "T_l", "saturated")

    def __init__(self, gains: LoadGains, load_ratio: float, dt: float):
        if not load_ratio > 0:
            raise ValueError(f"load_ratio must be > 0, got {load_ratio}")
        self.g = gains
        self.ratio = float(load_ratio)
        self.ref = RateLimiter(gains.T_load_rate, None, dt)
        self.T_l = 0.0
        self.saturated = False

    @property
    def T_load(self) -> float:
        """The ramped load torque reference at the secondary shaft [N m]."""
        return self.ref.y

    def reset(self, T_l_act: float) -> None:
        self.ref.reset(-T_l_act * self.ratio)
        self.T_l = float(T_l_act)

    def update(self, T_load_sp: float) -> float:
        """T_load setpoint [N m at the secondary shaft] -> T_l [N m at the load motor]."""
        if T_load_sp == T_load_sp:
            self.ref.update(T_load_sp)
        return self._motor()

    def direct(self, T_load: float) -> float:
        """T_load [N m at the secondary shaft] without the ramp (the road-load emulation
        computes it every cycle) -> T_l; the ramp continues from it afterwards."""
        if T_load == T_load:
            self.ref.reset(T_load)
        return self._motor()

    def _motor(self) -> float:
        T = -self.ref.y / self.ratio
        m = self.g.T_l_max
        self.T_l = T_out = m if T > m else (-m if T < -m else T)
        self.saturated = T_out != T
        return T_out
