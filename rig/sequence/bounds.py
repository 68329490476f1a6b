"""Load-time limit check: every setpoint state a sequence passes through, against rig.yaml.

Why at load time: a sequence that would drive the rig past a limit is refused before any
frame is sent, with the file, line, step and the limit named, instead of being clamped
(and warned about) halfway through a test.

Besides each setpoint's own range, the derived motor quantities are checked in the
stationary, lossless picture (the supervisor still clamps the real commands):

    omega_d = omega_p                     lock-up torque converter (paper, section 2)
    omega_s = r_g omega_p                 r_g = omega_s / omega_p without slip
    omega_l = load_ratio omega_s          plant.params Driveline.load_ratio
    T_l     = T_load / load_ratio         load motor torque for T_load at the secondary
    T_d     = r_g T_load                  T_p = r_g T_s (R_s/R_p = 1/r_g), lossless belt
    power   = |T_load omega_s|            mechanical power of either motor
    F_s     = clamp_gain T_ms             plant.kinematics Kinematics.clamp_gain (eq 10)
"""
from __future__ import annotations

from dataclasses import dataclass

from rig.sequence.setpoints import SETPOINTS, SHIFT_RATE_MAX

__all__ = ["Bounds", "Problem"]


@dataclass(frozen=True)
class Problem:
    """A state over a limit: ``key`` is the setpoint to blame, ``text`` names the limit."""
    key: str
    text: str


class Bounds:
    """The checks for one rig: limits (rig.safety.limits.Limits) and plant ratios."""

    def __init__(self, limits, load_ratio: float, clamp_gain: float):
        self.limits = limits
        self.load_ratio = float(load_ratio)
        self.clamp_gain = float(clamp_gain)

    @classmethod
    def for_plant(cls, limits, params) -> "Bounds":
        """Ratios from the plant parameters: Driveline.load_ratio, Kinematics.clamp_gain."""
        from plant.kinematics import Kinematics
        return cls(limits, params.driveline.load_ratio, Kinematics(params).clamp_gain)

    def _soft(self, name: str) -> float:
        return self.limits.bands[name].soft

    def problems(self, sp: dict) -> list[Problem]:
        """Every limit the setpoint state ``sp`` exceeds (empty when fine)."""
        lim = self.limits
        out: list[Problem] = []

        def over(key: str, what: str, value: float, band: str, unit: str) -> None:
            soft = self._soft(band)
            u = f" {unit}" if unit != "-" else ""
            if abs(value) > soft * (1 + 1e-12):
                out.append(Problem(key, f"{what} = {value:.6g}{u} exceeds limits.{band}.soft = "
                                        f"{soft:g}{u}"))

        r_g = sp["r_g"]
        if r_g < lim.r_g_min:
            out.append(Problem("r_g", f"r_g = {r_g:g} is below limits.r_g.min = {lim.r_g_min:g}"))
        if r_g > lim.r_g_max:
            out.append(Problem("r_g", f"r_g = {r_g:g} exceeds limits.r_g.max = {lim.r_g_max:g}"))
        rate = sp["shift_rate"]
        if not 0 < rate <= SHIFT_RATE_MAX:
            out.append(Problem("shift_rate", f"shift_rate = {rate:g} m/s outside "
                                             f"{SETPOINTS['shift_rate'].bound}"))
        w = sp["omega_p"]
        if w < 0:
            out.append(Problem("omega_p", f"omega_p = {w:g} rad/s is negative (the rig drives forward)"))
        over("omega_p", "omega_p", w, "omega_p", "rad/s")
        over("omega_p", "driving motor speed omega_d = omega_p", w, "omega_d", "rad/s")
        w_s = r_g * w
        over("omega_p", f"omega_s = r_g omega_p = {r_g:g} x {w:g}", w_s, "omega_s", "rad/s")
        over("omega_p", f"load motor speed omega_l = {self.load_ratio:g} omega_s",
             self.load_ratio * w_s, "omega_l", "rad/s")
        T = sp["T_load"]
        over("T_load", f"load motor torque T_l = T_load / {self.load_ratio:g}",
             T / self.load_ratio, "T_l", "N m")
        over("T_load", f"driving motor torque T_d = r_g T_load = {r_g:g} x {T:g}",
             r_g * T, "T_d", "N m")
        over("T_load", f"power T_load omega_s = {T:g} x {w_s:.6g}", T * w_s, "power", "W")
        T_ms = sp["T_ms"]
        if T_ms < 0:
            out.append(Problem("T_ms", f"T_ms = {T_ms:g} N m is negative (it would open the "
                                       "secondary pulley)"))
        over("T_ms", "T_ms", T_ms, "T_ms", "N m")
        over("T_ms", f"clamping force F_s = {self.clamp_gain:.4g} N/(N m) x T_ms",
             self.clamp_gain * T_ms, "F_s", "N")
        nu = sp["nu"]
        if nu < 0:
            out.append(Problem("nu", f"slip reference nu = {nu:g} is negative"))
        over("nu", "slip reference nu", nu, "nu", "-")
        return out
