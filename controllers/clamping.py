"""Clamping force control through the secondary servo torque T_ms (paper 5.1, plus slip).

T_ms = T_base + K_v (omega_ms_ref - omega_ms) + T_fric sat(omega_ms_ref / fric_eps)
       + T_fric_ramp sat(dT_base/dt / ramp_eps)        (open loop only)

* T_base, mode "open_loop" (the paper's strategy): the setpoint T_ms, rate-limited
  (rise fast, fall slower).
* T_base, mode "slip": the slip loop of controllers/slip.py, which lowers the clamping
  force until nu reaches its reference.
* Velocity feedback: omega_ms_ref = dtheta_ms/dr_g * dr_g_ref/dt from the ratio reference;
  it moves M_s along with the unequal secondary sheave travel while shifting and keeps
  the actuator from sticking (paper 5.1); it also damps the 6.9 Hz chain mode. Its
  negative side is bounded at -K_v (|omega_ms_ref| + fb_margin): it may take away the
  torque the reference motion needs, but not cut the clamping force because M_s jumped
  (on the simulated rig a spindle stick-slip at 7 kN, 90 N m made M_s jump at 23 rad/s,
  the unbounded term cut T_ms from 0.13 to 0.06 N m and the belt slipped away).
* Friction feed-forward: the Coulomb level of spindle and chain in the direction of the
  reference velocity (complete above fric_eps, linear below so it does not chatter), and,
  in open loop, in the direction of the base torque's ramp (the spindle travels to take
  up the force). Both vanish at rest: a held ratio and a held setpoint get no static
  offset, so a clamping step ends on the friction hysteresis the paper measured (5.2:
  0.4 N m gives about 18 kN, not 20).

Modes (``mode`` in the log): 0 open_loop, 1 slip, 2 slip with the gross-slip guard
holding, 3 slip requested but handed back to open loop (|omega_p| below omega_p_min).
Every change is bumpless: the base torque continues from its present value; only the
guard jumps, and only upwards (more clamping is always safe).
"""
from __future__ import annotations

from plant.kinematics import Kinematics

from controllers.filters import RateLimiter
from controllers.gains import ClampingGains, SlipGains
from controllers.slip import SlipLoop

__all__ = ["ClampingController", "OPEN_LOOP", "SLIP", "GUARD", "HANDBACK", "MODES"]

OPEN_LOOP, SLIP, GUARD, HANDBACK = 0, 1, 2, 3
MODES = ("open_loop", "slip")          # the setpoint clamp_mode


class ClampingController:
    __slots__ = ("g", "sg", "dt", "slip", "base", "mode", "hold", "T_ol", "fb", "fric",
                 "T_ms", "saturated", "nu_ref")

    def __init__(self, gains: ClampingGains, slip_gains: SlipGains, kin: Kinematics,
                 params, dt: float):
        self.g = gains
        self.sg = slip_gains
        self.dt = float(dt)
        self.slip = SlipLoop(slip_gains, kin, params, dt)
        self.base = RateLimiter(gains.rise, gains.fall, dt)
        self.mode = OPEN_LOOP
        self.hold = 0.0
        self.T_ol = self.fb = self.fric = self.T_ms = self.nu_ref = 0.0
        self.saturated = False

    def reset(self, T_ms_act: float, nu: float = 0.0, T_s_est: float = 0.0) -> None:
        """Bumpless start from the amplifier's present torque, in open-loop mode."""
        self.base.reset(T_ms_act)
        self.T_ms = self.T_ol = float(T_ms_act)
        self.mode = OPEN_LOOP
        self.hold = 0.0
        self.slip.reset_slip(nu)
        self.slip.lp_T.reset(abs(T_s_est))

    def _clip(self, T: float) -> float:
        g = self.g
        return g.T_ms_min if T < g.T_ms_min else (g.T_ms_max if T > g.T_ms_max else T)

    def update(self, T_ms_sp: float, clamp_mode: str, nu_ref: float, omega_ms_ref: float,
               omega_ms: float, nu: float, omega_p: float, r_g: float,
               T_s_sensor: float, T_load: float) -> float:
        """One step -> T_ms [N m].

        T_ms_sp [N m] open-loop setpoint; clamp_mode "open_loop" | "slip" (anything else is
        taken as open_loop: more clamping); nu_ref [-]; omega_ms_ref, omega_ms [rad/s];
        nu [-] slip estimate; omega_p [rad/s]; r_g [-] ratio (reference) for the
        feed-forward; T_s_sensor [N m] secondary torque from the sensors; T_load [N m]
        load setpoint at the secondary shaft.
        """
        g, sg, sl = self.g, self.sg, self.slip
        T_ol = self.T_ol = self._clip(T_ms_sp) if T_ms_sp == T_ms_sp else self.T_ol  # NaN
        sl.torque_estimate(T_s_sensor, T_load)
        sl.filter_slip(nu)
        self.nu_ref = nu_ref = sl.schedule(r_g, nu_ref)
        mode = self.mode
        if clamp_mode != "slip":
            mode = OPEN_LOOP
        else:
            w = omega_p if omega_p >= 0.0 else -omega_p
            engaged = mode == SLIP or mode == GUARD
            if not w >= (sg.omega_p_min if engaged else sg.omega_p_min + sg.omega_p_hyst):
                mode = HANDBACK
            else:
                sl.feed_forward(r_g)
                if not engaged:
                    sl.start(self.base.y, nu_ref)
                    mode = SLIP
                if nu > sg.nu_gross or (sg.t_pred > 0.0 and sl.predicted() > sg.nu_gross):
                    if mode == SLIP:
                        mode = GUARD
                    self.hold = 0.0
                    self.base.reset(sl.guard_torque(T_ol, self.base.y))
                elif mode == GUARD:
                    self.hold = self.hold + self.dt if nu < sg.nu_release else 0.0
                    if self.hold >= sg.hold_time:
                        sl.start(self.base.y, nu_ref)
                        mode = SLIP
        self.mode = mode
        ramp = 0.0
        if mode == SLIP:
            base = self.base.update(sl.target(nu_ref, g.T_ms_max), fall=sg.fall)
            sl.track(base)
        elif mode == GUARD:
            base = self.base.y
        else:
            b0 = self.base.y
            base = self.base.update(T_ol)
            ramp = (base - b0) / (self.dt * g.ramp_eps)
        x = omega_ms_ref / g.fric_eps
        self.fric = g.T_fric * (1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))
        if ramp != 0.0:
            self.fric += g.T_fric_ramp * (1.0 if ramp > 1.0 else (-1.0 if ramp < -1.0 else ramp))
        fb = g.K_v * (omega_ms_ref - omega_ms)
        lo = -g.K_v * ((omega_ms_ref if omega_ms_ref >= 0.0 else -omega_ms_ref) + g.fb_margin)
        self.fb = fb = lo if fb < lo else fb
        T = base + fb + self.fric
        self.T_ms = T_out = self._clip(T)
        self.saturated = T_out != T
        return T_out
