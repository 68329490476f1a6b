"""The ONE table of what a sequence may set, and the names a condition may read.

Why a table: the parser (which keys are setpoints), the limit check (what bounds each),
the executor (defaults, which may be ramped), `rig check` and docs/sequences.md all read it, so a
new controller setpoint is one row here.

Units are SI. ``bound`` names the configs/rig.yaml limit (or the rule) that a target of
the setpoint is checked against when the sequence loads (rig/sequence/bounds.py);
``rate_limits`` name the configs/controllers.yaml rates (rising, falling) at which the
controllers follow the setpoint: a `ramp` faster than that is refused, since the rig
would lag behind the sequence (a `set` is the explicit way to step).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

__all__ = ["Setpoint", "SETPOINTS", "MEASUREMENTS", "ESTIMATES", "SIGNALS",
           "VEHICLE", "numeric_setpoints", "defaults"]

@dataclass(frozen=True)
class Setpoint:
    name: str
    unit: str                    # SI unit ('-' for none, '' for text)
    default: float | str         # value before the sequence (or its `initial:`) sets it
    bound: str                   # what limits a target (for messages, `rig check`, the docs)
    doc: str
    choices: tuple = ()          # text setpoints: the allowed values
    rampable: bool = True        # may be the target of a `ramp` step
    rate_limits: tuple = ()      # controllers.yaml (rising, falling) rates [unit/s]

    @property
    def numeric(self) -> bool:
        return not self.choices

    @property
    def rate_unit(self) -> str:
        if self.unit == "-":
            return "1/s"
        return f"{self.unit}^2" if self.unit.endswith("/s") else f"{self.unit}/s"


_ROWS = (
    Setpoint("r_g", "-", 0.5, "limits.r_g.min <= r_g <= limits.r_g.max",
             "CVT ratio reference r_g = omega_s/omega_p; changed with `shift` (or `set`), the "
             "ratio controller moves the sheaves at shift_rate", rampable=False),
    Setpoint("shift_rate", "m/s", 0.002, "0 < shift_rate <= ratio.shift_rate_max (controllers.yaml)",
             "primary sheave speed |dx_p/dt| of a ratio change (paper 5.2: 2 mm/s)",
             rampable=False),
    Setpoint("omega_p", "rad/s", 0.0,
             "0 <= omega_p <= limits.omega_p.soft; also omega_d = omega_p vs limits.omega_d, "
             "omega_s = r_g omega_p vs limits.omega_s, omega_l vs limits.omega_l",
             "primary shaft speed reference (driving motor speed loop)",
             rate_limits=("speed.omega_p_rate", "speed.omega_p_rate")),
    Setpoint("T_load", "N m", 0.0,
             "|T_l| = |T_load| / load_ratio vs limits.T_l.soft, |T_d| = r_g |T_load| vs "
             "limits.T_d.soft, |T_load omega_s| vs limits.power.soft",
             "load torque at the secondary shaft (paper: T_sec), set by the load motor",
             rate_limits=("load.T_load_rate", "load.T_load_rate")),
    Setpoint("T_ms", "N m", 0.0, "0 <= T_ms <= limits.T_ms.soft",
             "open-loop secondary servo torque (clamping force, about 50 kN/N m)",
             rate_limits=("clamping.rise", "clamping.fall")),
    Setpoint("clamp_mode", "", "open_loop", "one of open_loop, slip",
             "secondary clamping: open-loop T_ms, or slip control to the nu reference",
             choices=("open_loop", "slip"), rampable=False),
    Setpoint("nu", "-", 0.02, "0 <= nu <= limits.nu.soft and slip.nu_ref_max (controllers.yaml)",
             "slip reference of the slip controller (clamp_mode: slip)"),
    # the vehicle the rig emulates (controllers/road_load.py; docs/procedures.md)
    Setpoint("load_mode", "", "torque", "one of torque, road; road needs the vehicle "
             "(m_vehicle, r_wheel, i_final > 0)",
             "load motor: the torque setpoint T_load, or road-load emulation of the vehicle "
             "(road, grade and inertia from the measured secondary speed and torque)",
             choices=("torque", "road"), rampable=False),
    Setpoint("drive_mode", "", "speed", "one of speed, driver; driver needs the vehicle",
             "driving motor: the primary speed loop to omega_p, or the driver model (PI on "
             "vehicle speed to v_vehicle with feed-forward of a_vehicle)",
             choices=("speed", "driver"), rampable=False),
    Setpoint("v_vehicle", "m/s", 0.0, "0 <= v_vehicle; the shaft speeds it implies "
             "(omega_s = i_final v_vehicle / r_wheel, omega_p = omega_s / r_g) within the speed "
             "limits", "vehicle speed reference of the driver model (drive_mode: driver)"),
    Setpoint("a_vehicle", "m/s^2", 0.0, "the torque it implies (with the road load) within "
             "the torque and power limits", "reference acceleration d v_vehicle/dt: the "
             "driver's feed-forward"),
    Setpoint("grade", "rad", 0.0, "|grade| <= 0.35 rad (35 %, steeper than public roads)",
             "road grade alpha (uphill positive): m g sin(alpha) on the vehicle"),
    Setpoint("m_vehicle", "kg", 0.0, "0 <= m_vehicle <= 5000 kg (> 0 in road or driver mode)",
             "vehicle test mass, rotating parts' equivalent mass included (inertia m dv/dt)",
             rampable=False),
    Setpoint("f0", "N", 0.0, "f0 >= 0", "coast-down road-load coefficient (constant part)",
             rampable=False),
    Setpoint("f1", "N s/m", 0.0, "f1 >= 0", "coast-down road-load coefficient (linear in v)",
             rampable=False),
    Setpoint("f2", "N s^2/m^2", 0.0, "f2 >= 0", "coast-down road-load coefficient (square "
             "of v)", rampable=False),
    Setpoint("r_wheel", "m", 0.0, "0 <= r_wheel <= 1 m (> 0 in road or driver mode)",
             "dynamic rolling radius of the driven wheels", rampable=False),
    Setpoint("i_final", "-", 0.0, "0 <= i_final <= 20 (> 0 in road or driver mode)",
             "the emulated vehicle's final drive: omega_s = i_final x wheel speed",
             rampable=False),
)
SETPOINTS: dict[str, Setpoint] = {row.name: row for row in _ROWS}
# the setpoints a vehicle file (rig/procedures/vehicle.py) gives
VEHICLE = ("m_vehicle", "f0", "f1", "f2", "r_wheel", "i_final")

# Names a condition may read from the signals the rig passes (COMMON vocabulary).
MEASUREMENTS = (
    "theta_mp", "omega_mp", "T_mp_act", "mp_status",
    "theta_ms", "omega_ms", "T_ms_act", "ms_status",
    "omega_p", "omega_s",
    "theta_d", "omega_d", "T_d_act", "d_status",
    "theta_l", "omega_l", "T_l_act", "l_status",
    "T_in", "T_ds", "T_lm", "estop",
)
ESTIMATES = ("r_g", "nu", "F_s_est")
SIGNALS = frozenset(MEASUREMENTS + ESTIMATES)


@lru_cache(maxsize=None)
def numeric_setpoints() -> tuple[str, ...]:
    return tuple(name for name, row in SETPOINTS.items() if row.numeric)


def defaults() -> dict:
    """Every setpoint at its default value (a fresh dict)."""
    return {name: row.default for name, row in SETPOINTS.items()}
