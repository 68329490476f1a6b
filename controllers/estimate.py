"""State estimates that the controllers, the safety supervisor and log replay share.

Why one module: a slip or clamping-force figure the supervisor trips on must be the very
number the slip controller regulated and the replay shows. Everything here is computed
from the Measurements of one cycle (COMMON.md keys), no history:

  r_g    [-]  geometric ratio from theta_mp through the rigid, unloaded inverse kinematics
              (plant.kinematics.Kinematics.ratio_from_servo; worm, bearings and belt
              compliance are not corrected: a bias of this order remains)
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
from plant.kinematics import Kinematics

__all__ = ["Estimator", "clamp_for_torque"]


class Estimator:
    """Per-cycle estimates from a Measurements dict; ``update`` sets the attributes.

    ``valid`` is False while theta_mp lies outside the variator's geometry (a broken
    encoder or a wrong zero): r_g then holds its last good value.
    """

    __slots__ = ("kin", "clamp_gain", "traction", "i_fd", "i_fg", "r_g", "nu", "F_s",
                 "T_p", "T_s", "T_s_lm", "valid", "_theta_last")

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

    def ratio(self, theta_mp: float) -> float:
        """r_g from theta_mp [rad]; the last good value if theta_mp is out of range."""
        if theta_mp != self._theta_last:
            try:
                self.r_g = self.kin.ratio_from_servo(theta_mp)
                self.valid = True
            except (ValueError, ZeroDivisionError):
                self.valid = False
            self._theta_last = theta_mp
        return self.r_g

    def update(self, meas: dict) -> "Estimator":
        r_g = self.ratio(meas["theta_mp"])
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


def clamp_for_torque(T_s: float, mu_max: float, R_s: float, beta: float) -> float:
    """F_s [N] that transmits |T_s| [N m] at traction mu_max: eq 16 solved for F_s,
    F_s = |T_s| cos(beta) / (2 mu_max R_s); R_s [m], beta [rad]."""
    return abs(T_s) * math.cos(beta) / (2.0 * mu_max * R_s)
