"""Load-time limit check: every setpoint state a sequence passes through, against rig.yaml.

(and against what the controllers will follow, configs/controllers.yaml: the shift-rate
cap, the slip-reference cap and the setpoint ramp rates; a sequence asking for more would
be silently clamped or lag behind its own schedule).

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

With the driver (drive_mode: driver) the primary speed is the vehicle's, and with the
road load (load_mode: road) the load is the vehicle's demand (controllers/road_load.py):

    omega_s = i_final v_vehicle / r_wheel, omega_p = omega_s / r_g
    T_load  = (m_vehicle a_vehicle + F_road(v_vehicle)) r_wheel / i_final
"""
from __future__ import annotations

from dataclasses import dataclass

from controllers.road_load import road_force
from rig.sequence.setpoints import SETPOINTS

__all__ = ["Bounds", "Problem", "GRADE_MAX", "M_VEHICLE_MAX", "R_WHEEL_MAX", "I_FINAL_MAX"]

GRADE_MAX = 0.35          # rad: 35 %, steeper than public roads
M_VEHICLE_MAX = 5000.0    # kg
R_WHEEL_MAX = 1.0         # m
I_FINAL_MAX = 20.0        # -


@dataclass(frozen=True)
class Problem:
    """A state over a limit: ``key`` is the setpoint to blame, ``text`` names the limit."""
    key: str
    text: str


class Bounds:
    """The checks for one rig: limits (rig.safety.limits.Limits), plant ratios and the
    controller gains (controllers.gains.Gains)."""

    def __init__(self, limits, load_ratio: float, clamp_gain: float, gains):
        self.v_eps = gains.road_load.v_eps
        self.limits = limits
        self.load_ratio = float(load_ratio)
        self.clamp_gain = float(clamp_gain)
        self.gains = gains
        self.shift_rate_max = gains.ratio.shift_rate_max
        self.nu_max = min(limits.bands["nu"].soft, gains.slip.nu_ref_max)

    @classmethod
    def for_plant(cls, limits, params, gains) -> "Bounds":
        """Ratios from the plant parameters: Driveline.load_ratio, Kinematics.clamp_gain."""
        from plant.kinematics import Kinematics
        return cls(limits, params.driveline.load_ratio, Kinematics(params).clamp_gain, gains)

    def rate_limit(self, key: str, rising: bool) -> tuple[str, float] | None:
        """(controllers.yaml name, rate [unit/s]) the controllers follow ``key`` at."""
        names = SETPOINTS[key].rate_limits
        if not names:
            return None
        name = names[0 if rising else 1]
        section, attr = name.split(".")
        return name, float(getattr(getattr(self.gains, section), attr))

    def rate_problem(self, key: str, start: float, target: float, rate: float) -> str | None:
        """Why ramping ``key`` from start to target at ``rate`` [unit/s] is refused."""
        if target == start:
            return None
        lim = self.rate_limit(key, target > start)
        if lim is None or rate <= lim[1] * (1 + 1e-12):
            return None
        unit = SETPOINTS[key].rate_unit
        return (f"ramp of {key} from {start:g} to {target:g} at {rate:.6g} {unit} is faster "
                f"than {lim[0]} = {lim[1]:g} {unit} in controllers.yaml (the rig would lag); "
                f"use 'set' for a step")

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
        vehicle = self._vehicle(sp, out)
        if r_g < lim.r_g_min:
            out.append(Problem("r_g", f"r_g = {r_g:g} is below limits.r_g.min = {lim.r_g_min:g}"))
        if r_g > lim.r_g_max:
            out.append(Problem("r_g", f"r_g = {r_g:g} exceeds limits.r_g.max = {lim.r_g_max:g}"))
        rate = sp["shift_rate"]
        if not 0 < rate <= self.shift_rate_max:
            out.append(Problem("shift_rate", f"shift_rate = {rate:g} m/s outside 0 < shift_rate "
                                             f"<= ratio.shift_rate_max = {self.shift_rate_max:g} "
                                             "m/s (controllers.yaml)"))
        w, wk, wname = sp["omega_p"], "omega_p", "omega_p"
        if w < 0:
            out.append(Problem("omega_p", f"omega_p = {w:g} rad/s is negative (the rig drives forward)"))
        if vehicle and sp["drive_mode"] == "driver":
            wk = "v_vehicle"
            w_s = sp["i_final"] * sp["v_vehicle"] / sp["r_wheel"]
            w = w_s / r_g if r_g > 0 else 0.0
            wname = (f"primary speed omega_p = i_final v_vehicle / (r_wheel r_g) = "
                     f"{w_s:.6g} / {r_g:g}")
            sname = (f"omega_s = i_final v_vehicle / r_wheel = {sp['i_final']:g} x "
                     f"{sp['v_vehicle']:g} / {sp['r_wheel']:g}")
        else:
            w_s = r_g * w
            sname = f"omega_s = r_g omega_p = {r_g:g} x {w:g}"
        over(wk, wname, w, "omega_p", "rad/s")
        over(wk, f"driving motor speed omega_d = {wname}", w, "omega_d", "rad/s")
        over(wk, sname, w_s, "omega_s", "rad/s")
        over(wk, f"load motor speed omega_l = {self.load_ratio:g} omega_s",
             self.load_ratio * w_s, "omega_l", "rad/s")
        T, tk, tname = sp["T_load"], "T_load", "T_load"
        if vehicle and sp["load_mode"] == "road":
            tk = "a_vehicle"
            F = sp["m_vehicle"] * sp["a_vehicle"] + road_force(
                sp["v_vehicle"], sp["f0"], sp["f1"], sp["f2"], sp["m_vehicle"], sp["grade"],
                self.v_eps)
            T = F * sp["r_wheel"] / sp["i_final"]
            tname = f"the vehicle's torque at the secondary shaft {T:.6g} N m (F = {F:.6g} N)"
        over(tk, f"load motor torque T_l = {tname} / {self.load_ratio:g}",
             T / self.load_ratio, "T_l", "N m")
        over(tk, f"driving motor torque T_d = r_g T_load = {r_g:g} x {T:.6g}",
             r_g * T, "T_d", "N m")
        over(tk, f"power T_load omega_s = {T:.6g} x {w_s:.6g}", T * w_s, "power", "W")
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
        if 0 <= nu <= self._soft("nu") and nu > self.nu_max:
            out.append(Problem("nu", f"slip reference nu = {nu:g} exceeds slip.nu_ref_max = "
                                     f"{self.nu_max:g} (controllers.yaml)"))
        return out

    def _vehicle(self, sp: dict, out: list) -> bool:
        """The vehicle setpoints' own ranges; True when a mode that uses the vehicle is
        on and the vehicle is complete (its derived checks then apply)."""
        grade = sp["grade"]
        if abs(grade) > GRADE_MAX:
            out.append(Problem("grade", f"grade = {grade:g} rad exceeds {GRADE_MAX:g} rad"))
        if sp["v_vehicle"] < 0:
            out.append(Problem("v_vehicle", f"v_vehicle = {sp['v_vehicle']:g} m/s is negative "
                                            "(the rig drives forward)"))
        for key, hi, unit in (("m_vehicle", M_VEHICLE_MAX, "kg"), ("r_wheel", R_WHEEL_MAX, "m"),
                              ("i_final", I_FINAL_MAX, ""), ("f0", None, "N"),
                              ("f1", None, "N s/m"), ("f2", None, "N s^2/m^2")):
            x = sp[key]
            u = f" {unit}" if unit else ""
            if x < 0 or (hi is not None and x > hi):
                where = f"0 <= {key} <= {hi:g}{u}" if hi is not None else f"{key} >= 0"
                out.append(Problem(key, f"{key} = {x:g}{u} outside {where}"))
        if sp["drive_mode"] != "driver" and sp["load_mode"] != "road":
            return False
        for key in ("m_vehicle", "r_wheel", "i_final"):
            if not sp[key] > 0:
                mode = ("drive_mode driver" if sp["drive_mode"] == "driver"
                        else "load_mode road")
                out.append(Problem(key, f"{mode} needs the vehicle: {key} = {sp[key]:g} must "
                                        "be > 0 (a drive_cycle step sets it from its vehicle "
                                        "file)"))
                return False
        return True
