"""The rig as a vehicle: road-load emulation on the load motor and a driver on the
driving motor (beyond the paper: the drive-cycle procedures of docs/procedures.md).

Road load (coast-down form, 40 CFR 1066.210(d); UN GTR 15 Annex 4), at vehicle speed v::

    F_road(v) = f0 sat(v / v_eps) + f1 v + f2 v |v| + m g sin(alpha)        [N]

sat() regularises the sign of the rolling resistance at standstill (a stationary vehicle
is not pushed backwards by its tyres). The vehicle is seen from the secondary shaft
through the emulated final drive i_final and wheel radius r_wheel:

    v = omega_s r_wheel / i_final,   T_road = F_road r_wheel / i_final,
    J_V = m (r_wheel / i_final)^2    (the vehicle's inertia at the secondary shaft)

**Emulated inertia, and why not by differentiating the speed.** The rig's load side (the
load motor and its fixed gear behind the driveshaft, J_L at the secondary shaft) is some
2 % of the vehicle's J_V. A load torque (J_V - J_L) domega_s/dt from the measured speed
feeds back a differentiated speed with a gain J_V/J_L ~ 40: the speed noise (0.02 rad/s at
1 kHz) becomes hundreds of N m, and with the 6-15 ms between a measurement and the load
motor's torque (inverter frame 5 ms, lag 3 ms; the torque frame 10 ms) the loop
J_L + (J_V - J_L) G(s) crosses zero wherever the phase of G passes -180 deg unless
|G| < J_L/J_V = 0.02 there. Cancelling the measured driveshaft torque instead,
T_load = T_road + (1 - J_L/J_V) LP(T_s - T_road), is stable (1 - kG with |kG| <= 1) but
the emulated inertia then holds only below (J_L/J_V) / (2 tau), 0.2 rad/s at tau = 50 ms:
above it the transmission drives J_L alone. So the vehicle is a model, and the load motor
makes the shaft follow it:

* the virtual vehicle integrates the torque the transmission delivers, measured at the
  driveshaft (T_s = T_ds / the rig's final drive): m dv/dt = T_s i_final / r_wheel -
  F_road(v) - F_brake, with the Coulomb parts (f0, the brake) as stiction (Karnopp): a
  stopped vehicle stays stopped while they hold the rest of the forces, and a vehicle
  that would cross zero speed stops there. No speed is differentiated.
* the load motor holds the shaft on it: T_load = T_ff + kp (omega_l / load_ratio - omega_v)
  + ki int(omega_s - omega_v), omega_v = v i_final / r_wheel, the proportional part on the
  load motor's own speed (collocated, as the driving motor's speed loop: on omega_s,
  across the driveshaft spring, it would excite the 48.9 Hz mode), the integral on the
  secondary shaft (the wheel speed held);
* the feed-forward T_ff = LP(T_s) - J_L domega_v/dt is what keeps J_L on the vehicle's
  acceleration, the measured torque low-passed (two first-order stages, tau_ff each) so
  that the feedback of the driveshaft torque stays small at the 48.9 Hz driveshaft mode.

Driver (the driving motor plays the engine): a PI on the vehicle speed error with the
cycle's own demand as feed-forward,

    F = m a_ref + F_road(v_ref) + PI(v_ref - v)                          [N at the wheels]
    F >= 0: T_d = r_g F r_wheel / (i_final eta_ff), no brake   (T_p = r_g T_s, eq 17)
    F < 0:  T_d = 0 and the service brake F_brake = -F, applied at the wheels by the load
            motor (road mode): a car brakes at its wheels, not through its transmission
    standing (v_ref = 0 and a_ref <= 0): the foot on the brake, F_brake = F_hold, T_d = 0,
            the PI's integral cleared (a launch starts from the feed-forward)

Everything here is pure computation on plain floats (no I/O, no clock), as every
controller of this package.
"""
from __future__ import annotations

import math

from controllers.filters import LowPass, RateLimiter
from controllers.pid import PID, PIDGains

__all__ = ["G", "road_force", "RoadLoad", "Driver"]

G = 9.80665          # m/s^2, standard gravity (the road-load standards' value)


def road_force(v: float, f0: float, f1: float, f2: float, m: float, grade: float,
               v_eps: float) -> float:
    """F_road [N] at vehicle speed v [m/s]: f0 sat(v/v_eps) + f1 v + f2 v|v| + m g
    sin(grade) (coast-down form, 40 CFR 1066.210(d)); f0 [N], f1 [N s/m], f2 [N s^2/m^2],
    m [kg], grade [rad], v_eps [m/s] > 0."""
    x = v / v_eps
    s = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    return f0 * s + f1 * v + f2 * v * abs(v) + m * G * math.sin(grade)


class RoadLoad:
    """The load motor as the vehicle: ``update`` -> T_load [N m at the secondary shaft,
    braking positive] (module docstring).

    ``J_L`` [kg m^2]: the rig's load side (load motor and fixed gear) at the secondary
    shaft; ``gains``: controllers.gains.RoadLoadGains (kp, ki, tau_ff); ``T_max`` [N m] the
    load motor's largest torque at the secondary shaft (anti-windup); ``dt`` [s].
    Attributes after ``update``: v (the virtual vehicle's speed [m/s]), a [m/s^2],
    F_road [N], T_ff [N m], T_load [N m] and the speed loop ``pid``.
    """

    __slots__ = ("J_L", "dt", "pid", "kp", "lp1", "lp2", "v", "a", "F_road", "T_ff",
                 "T_load", "stopped")

    def __init__(self, J_L: float, gains, T_max: float, dt: float):
        if not (J_L >= 0 and dt > 0 and T_max > 0):
            raise ValueError("RoadLoad needs J_L >= 0, T_max > 0 and dt > 0")
        self.J_L, self.dt = float(J_L), float(dt)
        self.kp = gains.kp
        self.pid = PID(PIDGains(kp=0.0, ki=gains.ki, u_min=-T_max, u_max=T_max), dt)
        self.lp1, self.lp2 = LowPass(gains.tau_ff, dt), LowPass(gains.tau_ff, dt)
        self.v = self.a = self.F_road = self.T_ff = self.T_load = 0.0
        self.stopped = False

    def reset(self, omega_s: float, omega_l: float, T_s: float, T_load_now: float,
              sp: dict) -> None:
        """Bumpless start: the virtual vehicle at the measured speed, the output from the
        load torque applied now (omega_l: the load motor's speed at the secondary shaft)."""
        self.v = omega_s * sp["r_wheel"] / sp["i_final"]
        self.a = 0.0
        self.stopped = self.v == 0.0
        self.lp1.reset(T_s)
        self.lp2.reset(T_s)
        self.T_ff = T_s
        self.pid.reset(u0=T_load_now, y=omega_s, r=omega_s,
                       ff=T_s + self.kp * (omega_l - omega_s))
        self.T_load = T_load_now

    def _vehicle(self, T_s: float, sp: dict, F_brake: float) -> float:
        """One step of the virtual vehicle under the wheel force T_s i_final / r_wheel:
        its acceleration [m/s^2] (the speed updated)."""
        m, r_w, i_f = sp["m_vehicle"], sp["r_wheel"], sp["i_final"]
        v = self.v
        F_drive = T_s * i_f / r_w
        # speed-dependent parts, then the Coulomb ones (rolling resistance, brake)
        F_res = sp["f1"] * v + sp["f2"] * v * abs(v) + m * G * math.sin(sp["grade"])
        F_c = sp["f0"] + (F_brake if F_brake > 0.0 else 0.0)
        net = F_drive - F_res
        if self.stopped or v == 0.0:
            if -F_c <= net <= F_c:
                self.stopped, self.v, self.F_road = True, 0.0, F_res + net
                return 0.0
            self.stopped = False
            a = (net - (F_c if net > 0.0 else -F_c)) / m
        else:
            a = (net - (F_c if v > 0.0 else -F_c)) / m
        self.F_road = F_drive - m * a
        v_new = v + a * self.dt
        if v_new * v < 0.0:                       # it would cross zero: it stops there
            a, v_new = -v / self.dt, 0.0
            self.stopped = True
        self.v = v_new
        return a

    def update(self, omega_s: float, omega_l: float, T_s: float, sp: dict,
               F_brake: float = 0.0) -> float:
        """omega_s [rad/s] and T_s [N m] measured at the secondary shaft, omega_l the load
        motor's speed referred to the secondary shaft [rad/s], the vehicle in ``sp``
        (m_vehicle, f0, f1, f2, r_wheel, i_final, grade), the service brake F_brake [N]
        -> T_load [N m]."""
        k = sp["i_final"] / sp["r_wheel"]
        self.a = a = self._vehicle(T_s, sp, F_brake)
        w_v = self.v * k
        self.T_ff = ff = self.lp2.update(self.lp1.update(T_s)) - self.J_L * a * k
        self.T_load = T = self.pid.update(omega_s, w_v, ff=ff + self.kp * (omega_l - w_v))
        return T


class Driver:
    """The driver model on the driving motor: ``update`` -> (T_d [N m], F_brake [N]).

    Gains: controllers.gains.DriverGains (kp [N s/m], ki [N/m], F_max [N], F_hold [N],
    eta_ff [-], T_d_rate [N m/s]); T_d_max [N m] the driving motor's largest torque. Attributes after ``update``: F (the demanded
    force at the wheels [N]), F_ff, F_brake, T_d, v (measured), and the PI's state."""

    __slots__ = ("g", "pid", "rate", "T_d_max", "v_eps", "F", "F_ff", "F_brake", "T_d", "v")

    def __init__(self, gains, T_d_max: float, v_eps: float, dt: float):
        self.g = gains
        self.pid = PID(PIDGains(kp=gains.kp, ki=gains.ki, u_min=-gains.F_max,
                                u_max=gains.F_max), dt)
        self.rate = RateLimiter(gains.T_d_rate, None, dt)
        self.T_d_max, self.v_eps = float(T_d_max), float(v_eps)
        self.F = self.F_ff = self.F_brake = self.T_d = self.v = 0.0

    def _ff(self, v_ref: float, a_ref: float, sp: dict) -> float:
        return sp["m_vehicle"] * a_ref + road_force(v_ref, sp["f0"], sp["f1"], sp["f2"],
                                                    sp["m_vehicle"], sp["grade"], self.v_eps)

    def reset(self, T_d_now: float, omega_s: float, r_g: float, sp: dict) -> None:
        """Bumpless start: the demanded force that gives the driving torque applied now."""
        r_w, i_f = sp["r_wheel"], sp["i_final"]
        self.v = v = omega_s * r_w / i_f
        self.F_ff = ff = self._ff(sp["v_vehicle"], sp["a_vehicle"], sp)
        F0 = T_d_now * i_f * self.g.eta_ff / (r_w * r_g) if r_g > 0.0 else 0.0
        self.pid.reset(u0=F0, y=v, r=sp["v_vehicle"], ff=ff)
        self.rate.reset(T_d_now)
        self.F, self.F_brake, self.T_d = F0, 0.0, T_d_now

    def update(self, omega_s: float, r_g: float, sp: dict) -> tuple[float, float]:
        """omega_s [rad/s] measured, r_g [-] the ratio estimate, the references v_vehicle
        [m/s] and a_vehicle [m/s^2] and the vehicle in ``sp`` -> (T_d, F_brake)."""
        r_w, i_f = sp["r_wheel"], sp["i_final"]
        self.v = v = omega_s * r_w / i_f
        v_ref, a_ref = sp["v_vehicle"], sp["a_vehicle"]
        if v_ref <= 0.0 and a_ref <= 0.0:
            self.pid.reset(u0=0.0, y=v, r=v_ref)
            self.F_ff, self.F = 0.0, -self.g.F_hold
            self.F_brake = self.g.F_hold
            self.T_d = T = self.rate.update(0.0)
            return T, self.F_brake
        self.F_ff = ff = self._ff(v_ref, a_ref, sp)
        self.F = F = self.pid.update(v_ref, v, ff=ff)
        if F >= 0.0:
            T = r_g * F * r_w / (i_f * self.g.eta_ff)
            self.F_brake = 0.0
        else:
            T = 0.0
            self.F_brake = -F
        m = self.T_d_max
        T = m if T > m else (-m if T < -m else T)
        self.T_d = T = self.rate.update(T)
        return T, self.F_brake
