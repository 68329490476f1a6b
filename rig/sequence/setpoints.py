"""The ONE table of what a sequence may set, and the names a condition may read.

Why a table: the parser (which keys are setpoints), the limit check (what bounds each),
the executor (defaults, which may be ramped), `rig check` and the README all read it, so a
new controller setpoint is one row here.

Units are SI. ``bound`` names the configs/rig.yaml limit (or the rule) that a target of
the setpoint is checked against when the sequence loads (rig/sequence/bounds.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

__all__ = ["Setpoint", "SETPOINTS", "MEASUREMENTS", "ESTIMATES", "SIGNALS",
           "SHIFT_RATE_MAX", "numeric_setpoints", "defaults"]

# Largest primary sheave speed a sequence may ask for [m/s]: 5x the paper's 2 mm/s. At
# 10 mm/s the 4 mm/rev spindle turns the ratio ring 2.5 rev/s, i.e. 50 rev/s (3000 rpm)
# at M_p through the 1:20 worm, the top speed of a 48 V brushed DC servo of this size.
# Not in configs/rig.yaml limits (no such entry yet): a property of the sequence language.
SHIFT_RATE_MAX = 0.01


@dataclass(frozen=True)
class Setpoint:
    name: str
    unit: str                    # SI unit ('-' for none, '' for text)
    default: float | str         # value before the sequence (or its `initial:`) sets it
    bound: str                   # what limits a target (for messages, `rig check`, README)
    doc: str
    choices: tuple = ()          # text setpoints: the allowed values
    rampable: bool = True        # may be the target of a `ramp` step
    max_rate: float | None = None  # largest ramp rate [unit/s]; None: any rate > 0

    @property
    def numeric(self) -> bool:
        return not self.choices

    @property
    def rate_unit(self) -> str:
        return f"{self.unit}/s" if self.unit != "-" else "1/s"


_ROWS = (
    Setpoint("r_g", "-", 0.5, "limits.r_g.min <= r_g <= limits.r_g.max",
             "CVT ratio reference r_g = omega_s/omega_p; changed with `shift` (or `set`), the "
             "ratio controller moves the sheaves at shift_rate", rampable=False),
    Setpoint("shift_rate", "m/s", 0.002, f"0 < shift_rate <= {SHIFT_RATE_MAX:g} m/s",
             "primary sheave speed |dx_p/dt| of a ratio change (paper 5.2: 2 mm/s)",
             rampable=False),
    Setpoint("omega_p", "rad/s", 0.0,
             "0 <= omega_p <= limits.omega_p.soft; also omega_d = omega_p vs limits.omega_d, "
             "omega_s = r_g omega_p vs limits.omega_s, omega_l vs limits.omega_l",
             "primary shaft speed reference (driving motor speed loop)", max_rate=200.0),
    Setpoint("T_load", "N m", 0.0,
             "|T_l| = |T_load| / load_ratio vs limits.T_l.soft, |T_d| = r_g |T_load| vs "
             "limits.T_d.soft, |T_load omega_s| vs limits.power.soft",
             "load torque at the secondary shaft (paper: T_sec), set by the load motor",
             max_rate=2000.0),
    Setpoint("T_ms", "N m", 0.0, "0 <= T_ms <= limits.T_ms.soft",
             "open-loop secondary servo torque (clamping force, about 50 kN/N m)",
             max_rate=5.0),
    Setpoint("clamp_mode", "", "open_loop", "one of open_loop, slip",
             "secondary clamping: open-loop T_ms, or slip control to the nu reference",
             choices=("open_loop", "slip"), rampable=False),
    Setpoint("nu", "-", 0.02, "0 <= nu <= limits.nu.soft",
             "slip reference of the slip controller (clamp_mode: slip)", max_rate=1.0),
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
