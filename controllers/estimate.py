"""State estimates that the controllers, the safety supervisor and log replay share.

Why one module: a slip or clamping-force figure the supervisor trips on must be the very
number the slip controller regulated and the replay shows. Everything here is computed
from the Measurements of one cycle (COMMON.md keys), no history:

  r_g    [-]  geometric ratio R_p/R_s from BOTH servo angles, each corrected for the
              static deflection of its transmission spring (worm, chain: plant/linear.py
              springs, loaded by the amplifier torques T_mp_act, T_ms_act), then the sheave
              positions through the inverse of the linear map
              Kinematics.servo_angles_for_sheaves (eqs 9-10) and Kinematics.radii (eq 11).
              Why not theta_mp alone (Kinematics.ratio_from_servo): that assumes the belt
              unstretched and the worm unloaded; the clamping force stretches the belt by
              0.1-0.6 mm and the servo winds the worm spring by T_mp / k_worm, so on the
              simulated rig theta_mp alone reads r_g up to 1.4 % high (r_g 2, 90 N m,
              0.4 N m), i.e. 1.4 %-points of slip. With both servos and the two spring
              corrections the static error is within 0.1 % over the paper's operating
              points; the thrust-bearing deflection (F_p is not measured) remains.
  nu     [-]  variator slip, eq 18, regularised near omega_p = 0: plant.traction.slip,
              the same function (and omega_eps) the plant model uses
  F_s    [N]  secondary clamping force, F_s = clamp_gain * T_ms_act (friction-free statics
              of eq 10, about 50 kN/Nm; spindle and chain friction make the real force
              lower while the servo moves, paper 5.2)
  T_p    [N m] primary (input) torque = T_in (input shaft sensor, inertia neglected)
  T_s    [N m] secondary torque = T_ds / final_drive_ratio (driveshaft sensor)
  T_s_lm [N m] the same from the load-side sensor, T_lm * fixed_gear / final_drive
"""
from __future__ import annotations

import math

from plant import traction
from plant.kinematics import IDX, Kinematics
from plant.linear import assemble

__all__ = ["Estimator", "clamp_for_torque"]


class Estimator:
    """Per-cycle estimates from a Measurements dict; ``update`` sets the attributes.

    ``valid`` is False while theta_mp lies outside the variator's geometry (a broken
    encoder or a wrong zero): r_g then holds its last good value.
    """

    __slots__ = ("kin", "clamp_gain", "traction", "i_fd", "i_fg", "r_g", "nu", "F_s",
                 "T_p", "T_s", "T_s_lm", "valid", "_theta_last", "_inv", "c_mp", "c_ms")

    def __init__(self, kin: Kinematics, params):
        if params.traction is None:
            raise ValueError("the plant parameters have no traction section (needed for "
                             "the slip regularisation, plant/traction.py)")
        self.kin = kin
        self.clamp_gain = kin.clamp_gain
        self.traction = params.traction
        self.i_fd = params.driveline.final_drive_ratio
        self.i_fg = params.driveline.fixed_gear_ratio
        self.r_g = 1.0
        self.nu = self.F_s = self.T_p = self.T_s = self.T_s_lm = 0.0
        self.valid = True
        self._theta_last = None
        # (theta_mp, theta_ms) = A (x_p, x_s) is linear (eqs 9-10): invert A once
        a11, a21 = kin.servo_angles_for_sheaves(1.0, 0.0)
        a12, a22 = kin.servo_angles_for_sheaves(0.0, 1.0)
        det = a11 * a22 - a12 * a21
        self._inv = (a22 / det, -a12 / det, -a21 / det, a11 / det)
        # static compliance of worm and chain at their servo: theta_rigid = theta - c T
        springs = assemble(params, 1.0, kin).springs
        self.c_mp = _servo_compliance(springs["worm"], "theta_mp")
        self.c_ms = _servo_compliance(springs["chain"], "theta_ms")

    def sheaves(self, theta_mp: float, theta_ms: float) -> tuple[float, float]:
        """(x_p, x_s) [m] from the servo angles [rad], actuation rigid (eqs 9-10)."""
        b11, b12, b21, b22 = self._inv
        return b11 * theta_mp + b12 * theta_ms, b21 * theta_mp + b22 * theta_ms

    def ratio(self, theta_mp: float, theta_ms: float | None = None, T_mp: float = 0.0,
              T_ms: float = 0.0) -> float:
        """r_g from the servo angles [rad] and torques [N m] (spring deflections); the last
        good value if they are out of range. Without theta_ms (a log that lacks it) the
        ratio comes from theta_mp alone (Kinematics.ratio_from_servo, belt unstretched:
        up to 1.4 % high under load, see the module docstring)."""
        key = (theta_mp, theta_ms, T_mp, T_ms)
        if theta_ms is None and key != self._theta_last:
            try:
                self.r_g = self.kin.ratio_from_servo(theta_mp - self.c_mp * T_mp)
                self.valid = True
            except (ValueError, ZeroDivisionError):
                self.valid = False
            self._theta_last = key
        elif key != self._theta_last:
            x_p, x_s = self.sheaves(theta_mp - self.c_mp * T_mp, theta_ms - self.c_ms * T_ms)
            R_p, R_s = self.kin.radii(x_p, x_s)
            ok = R_p > 0.0 and R_s > 0.0 and R_p + R_s < self.kin.a
            if ok:
                self.r_g = R_p / R_s
            self.valid = ok
            self._theta_last = key
        return self.r_g

    def update(self, meas: dict) -> "Estimator":
        r_g = self.ratio(meas["theta_mp"], meas["theta_ms"], meas["T_mp_act"],
                         meas["T_ms_act"])
        self.nu = traction.slip(meas["omega_p"], meas["omega_s"], r_g, self.traction)
        self.F_s = self.clamp_gain * meas["T_ms_act"]
        self.T_p = meas.get("T_in", 0.0)
        T_ds = meas.get("T_ds", 0.0)
        self.T_s = T_ds / self.i_fd
        self.T_s_lm = meas.get("T_lm", 0.0) * self.i_fg / self.i_fd
        return self

    def as_dict(self) -> dict:
        """The Estimates keys of COMMON.md (r_g, nu, F_s_est) plus the torques."""
        return {"r_g": self.r_g, "nu": self.nu, "F_s_est": self.F_s, "T_p_est": self.T_p,
                "T_s_est": self.T_s, "T_s_lm_est": self.T_s_lm,
                "est_valid": 1.0 if self.valid else 0.0}


def _servo_compliance(spring, coord: str) -> float:
    """Compliance [rad/(N m)] of a transmission spring seen at the servo coordinate:
    in statics the servo torque T loads the spring (k, row g) with k e g_servo = T, and
    the servo stands e / g_servo beyond its rigid position: c = 1 / (k g_servo^2)."""
    k, g = spring
    g_servo = float(g[IDX[coord]])
    return 1.0 / (float(k) * g_servo * g_servo)


def clamp_for_torque(T_s: float, mu_max: float, R_s: float, beta: float) -> float:
    """F_s [N] that transmits |T_s| [N m] at traction mu_max: eq 16 solved for F_s,
    F_s = |T_s| cos(beta) / (2 mu_max R_s); R_s [m], beta [rad]."""
    return abs(T_s) * math.cos(beta) / (2.0 * mu_max * R_s)
