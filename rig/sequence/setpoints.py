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
           "numeric_setpoints", "defaults"]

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
)
SETPOINTS: dict[str, Setpoint] = {row.name: row for row in _ROWS}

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
