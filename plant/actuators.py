"""Actuators of the Empact test rig: two servo amplifiers and two motor inverters.

Why: the rig commands torque *references*; what reaches the shafts is limited and
delayed by the drives. The plant applies the torque the drives actually deliver, and
reports it (T_mp_act, T_ms_act, T_d_act, T_l_act) as the amplifiers and inverters do.

Models (paper section 2; numbers in configs/plant/empact.yaml, section ``actuators``):

* Servo amplifier (M_p: brushed DC, 3.5 N m continuous; M_s: brushless DC, 0.6 N m
  continuous, paper section 2): torque-controlled. The reference is clamped to the peak
  torque; an I^2 t monitor folds the limit back to the continuous torque once the peak
  allowance ``(T_peak^2 - T_cont^2) t_peak`` is used up, and releases it once torque below
  the continuous rating has given back 10 % of it (usual amplifier behaviour). The current
  loop is a first-order lag with time constant ``tau`` (bandwidth 1/(2 pi tau), some
  hundred Hz: it matters below the paper's 200 Hz range of interest).
* Inverter (driving and load motor: 267 N m, 525 rad/s, 81 kW, paper section 2): the
  reference is clamped to T_max, above the base speed P_max/T_max to P_max/|omega|
  (both quadrants), and above omega_max the torque that would accelerate the motor
  further is tapered to zero over ``overspeed_band``; the torque loop is a first-order
  lag ``tau`` of a few ms.

Both lags are discretised exactly for a reference held over the step (zero-order hold):
``T+ = T + (1 - e^{-h/tau}) (T_ref - T)``. ``step`` returns the mean torque over the step,
``T_ref + (T - T_ref) tau/h (1 - e^{-h/tau})``, which is the exact impulse the drive
delivers to the mechanics in that step; ``T_act`` is the torque at the end of the step.

A non-finite reference (NaN, inf) is treated as 0 N m and counted in ``bad_refs``: the
loop must not crash on a bad command, and a drive given garbage does not produce torque.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.config import Section
from plant.jit import njit
from plant.params import param

__all__ = ["ServoParams", "InverterParams", "ActuatorParams", "ServoAmp", "Inverter",
           "actuator_params", "drives_step", "as_reference"]


@dataclass(frozen=True)
class ServoParams:
    """Torque-controlled servo amplifier + motor [N m, s]."""
    T_cont: float      # continuous torque rating [N m] (paper)
    T_peak: float      # peak torque [N m] (estimate, 2-3x continuous)
    t_peak: float      # time the peak torque may be held from cold [s] (I^2 t allowance)
    tau: float         # current-loop time constant [s]

    SPECS = {"T_cont": ("N m", {"positive": True, "max": 100.0}),
             "T_peak": ("N m", {"positive": True, "max": 300.0}),
             "t_peak": ("s", {"positive": True, "max": 600.0}),
             "tau": ("s", {"min": 1e-6, "max": 0.1})}

    @classmethod
    def from_section(cls, sec: Section) -> "ServoParams":
        v = {k: param(sec, k, u, **b) for k, (u, b) in cls.SPECS.items()}
        if v["T_peak"] < v["T_cont"]:
            raise sec.error("T_peak", "T_peak must be >= T_cont")
        sec.done()
        return cls(**v)


@dataclass(frozen=True)
class InverterParams:
    """Motor inverter in torque mode [N m, rad/s, W, s]."""
    T_max: float           # maximum torque [N m] (paper: 267)
    omega_max: float       # maximum speed [rad/s] (paper: 525)
    P_max: float           # maximum power [W] (paper: 81 kW)
    overspeed_band: float  # accelerating torque tapers to 0 over omega_max + band [rad/s]
    tau: float             # torque-loop time constant [s]

    SPECS = {"T_max": ("N m", {"positive": True, "max": 5000.0}),
             "omega_max": ("rad/s", {"positive": True, "max": 5000.0}),
             "P_max": ("W", {"positive": True, "max": 1e7}),
             "overspeed_band": ("rad/s", {"positive": True, "max": 500.0}),
             "tau": ("s", {"min": 1e-6, "max": 0.1})}

    @property
    def omega_base(self) -> float:
        """Base speed P_max / T_max [rad/s]: constant torque below, constant power above."""
        return self.P_max / self.T_max

    @classmethod
    def from_section(cls, sec: Section) -> "InverterParams":
        v = {k: param(sec, k, u, **b) for k, (u, b) in cls.SPECS.items()}
        sec.done()
        return cls(**v)


@dataclass(frozen=True)
class ActuatorParams:
    """The four drives of the rig (YAML section ``actuators``)."""
    mp: ServoParams      # primary servo M_p
    ms: ServoParams      # secondary servo M_s
    d: InverterParams    # driving motor
    l: InverterParams    # load motor

    KEYS = {"servo_mp": ("mp", ServoParams), "servo_ms": ("ms", ServoParams),
            "inverter_d": ("d", InverterParams), "inverter_l": ("l", InverterParams)}

    @classmethod
    def from_section(cls, sec: Section) -> "ActuatorParams":
        v = {field: kind.from_section(sec.section(key)) for key, (field, kind) in cls.KEYS.items()}
        sec.done()
        return cls(**v)


# The drives' state and constants live in rows of small arrays, so that Plant.step steps
# all four in one compiled call (drives_step) and a drive object is a view of its rows.
S_TACT, S_I2T, S_FOLD, S_LIMITED, S_BAD = range(5)      # state row [N m, N^2 m^2 s, flags, count]
N_S = 5
# constants: servo  T_cont, T_peak, i2t_max, E, avg, h
#            inverter T_max, omega_base, P_max, omega_max, overspeed_band, E, avg
C_TCONT, C_TPEAK, C_I2TMAX, C_E, C_AVG, C_H = range(6)
C_TMAX, C_WB, C_PMAX, C_WMAX, C_BAND, C_IE, C_IAVG = range(7)
N_C = 7


def _lag(tau: float, h: float) -> tuple[float, float]:
    """(E, avg) of the exact ZOH first-order lag: T+ = T_ref + (T - T_ref) E and the step
    mean T_ref + (T - T_ref) avg."""
    E = math.exp(-h / tau)
    return E, tau / h * (1.0 - E)


@njit
def _usable(T_ref, s):
    """T_ref, or 0 N m for a reference that is not finite (counted in the state row s)."""
    if -1e300 < T_ref < 1e300:                         # False for NaN and inf
        return T_ref
    s[S_BAD] += 1.0
    return 0.0


@njit
def servo_step(T_ref, s, c):
    """One step of a servo amplifier (state row s, constants c) with reference T_ref
    [N m]; returns the mean delivered torque [N m]. Peak clamp, I^2 t fold-back with 10 %
    hysteresis, current-loop lag (paper section 2; the module docstring)."""
    T_ref = _usable(T_ref, s)
    lim = c[C_TCONT] if s[S_FOLD] != 0.0 else c[C_TPEAK]
    if T_ref > lim:
        T_ref, s[S_LIMITED] = lim, 1.0
    elif T_ref < -lim:
        T_ref, s[S_LIMITED] = -lim, 1.0
    else:
        s[S_LIMITED] = 0.0
    T = s[S_TACT]
    mean = T_ref + (T - T_ref) * c[C_AVG]
    s[S_TACT] = T_ref + (T - T_ref) * c[C_E]
    e = s[S_I2T] + (mean * mean - c[C_TCONT] * c[C_TCONT]) * c[C_H]
    if e > 0.0:
        s[S_I2T] = e
        if e >= c[C_I2TMAX]:
            s[S_FOLD] = 1.0
        elif s[S_FOLD] != 0.0 and e <= 0.9 * c[C_I2TMAX]:
            s[S_FOLD] = 0.0
    else:
        s[S_I2T] = 0.0
        s[S_FOLD] = 0.0
    return mean


@njit
def inverter_limit(T_ref, omega, c):
    """The torque an inverter (constants c) aims for at speed omega [rad/s]: T_max, above
    the base speed P_max/|omega|, above omega_max the accelerating torque tapered."""
    w = abs(omega)
    lim = c[C_TMAX] if w <= c[C_WB] else c[C_PMAX] / w
    T = lim if T_ref > lim else (-lim if T_ref < -lim else T_ref)
    if w > c[C_WMAX] and T * omega > 0.0:              # would accelerate past omega_max
        k = 1.0 - (w - c[C_WMAX]) / c[C_BAND]
        T = T * k if k > 0.0 else 0.0
    return T


@njit
def inverter_step(T_ref, omega, s, c):
    """One step of an inverter (state row s, constants c) at motor speed omega; returns
    the mean torque over the step [N m] (paper section 2; the module docstring)."""
    T_ref = _usable(T_ref, s)
    T = inverter_limit(T_ref, omega, c)
    s[S_LIMITED] = 1.0 if T != T_ref else 0.0
    T0 = s[S_TACT]
    s[S_TACT] = T + (T0 - T) * c[C_IE]
    return T + (T0 - T) * c[C_IAVG]


@njit("UniTuple(float64, 4)(float64, float64, float64, float64, float64, float64, "
      "float64[:, ::1], float64[:, ::1])")
def drives_step(T_mp, T_ms, T_d, T_l, omega_d, omega_l, S, C):
    """The four drives of the rig one step (rows 0-3: M_p, M_s amplifiers, driving and
    load inverters); returns their mean torques [N m] (Plant.step)."""
    return (servo_step(T_mp, S[0], C[0]), servo_step(T_ms, S[1], C[1]),
            inverter_step(T_d, omega_d, S[2], C[2]), inverter_step(T_l, omega_l, S[3], C[3]))


def as_reference(x) -> float:
    """A torque reference as a float; anything that is not a number becomes NaN (which
    the drive counts as a bad reference and answers with no torque)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


class _Drive:
    __slots__ = ("p", "h", "s", "c")

    def __init__(self, p, h: float, s, c, consts: tuple):
        """``consts``: the drive's constants before the lag's (E, avg) (layout above)."""
        self.p, self.h = p, h
        self.s = np.zeros(N_S) if s is None else s     # a row of Plant's drive arrays
        self.c = np.zeros(N_C) if c is None else c
        row = consts + _lag(p.tau, h)
        self.c[:len(row)] = row

    @property
    def T_act(self) -> float:
        """Delivered torque at the end of the last step [N m]."""
        return float(self.s[S_TACT])

    @property
    def limited(self) -> bool:
        """The reference was clamped in the last step."""
        return bool(self.s[S_LIMITED])

    @property
    def bad_refs(self) -> int:
        """References that were not finite numbers so far."""
        return int(self.s[S_BAD])


class ServoAmp(_Drive):
    """Servo amplifier: peak clamp, I^2 t fold-back to T_cont, current-loop lag
    (servo_step). ``s``, ``c``: the rows it lives in (Plant's arrays), else its own."""
    __slots__ = ()

    def __init__(self, p: ServoParams, h: float, s=None, c=None):
        super().__init__(p, h, s, c, (p.T_cont, p.T_peak, (p.T_peak ** 2 - p.T_cont ** 2) * p.t_peak))
        self.c[C_H] = h

    @property
    def i2t(self) -> float:
        """Used peak allowance [N^2 m^2 s]."""
        return float(self.s[S_I2T])

    @property
    def foldback(self) -> bool:
        return bool(self.s[S_FOLD])

    @property
    def T_limit(self) -> float:
        """Torque limit in force now [N m]."""
        return self.p.T_cont if self.foldback else self.p.T_peak

    def step(self, T_ref) -> float:
        """One step with reference T_ref [N m]; returns the mean delivered torque [N m]."""
        return servo_step(as_reference(T_ref), self.s, self.c)


class Inverter(_Drive):
    """Motor inverter in torque mode: torque, power and speed limits, torque lag
    (inverter_step)."""
    __slots__ = ()

    def __init__(self, p: InverterParams, h: float, s=None, c=None):
        super().__init__(p, h, s, c, (p.T_max, p.omega_base, p.P_max, p.omega_max,
                                      p.overspeed_band))

    def limit(self, T_ref: float, omega: float) -> float:
        """The torque the inverter will aim for at speed omega [rad/s] (clamped T_ref)."""
        return inverter_limit(float(T_ref), float(omega), self.c)

    def step(self, T_ref, omega: float) -> float:
        """One step with reference T_ref [N m] at motor speed omega [rad/s]; mean torque."""
        return inverter_step(as_reference(T_ref), float(omega), self.s, self.c)


def actuator_params(params) -> ActuatorParams:
    """The drives of a PlantParams (its ``actuators:`` section, configs/plant/empact.yaml)."""
    act = getattr(params, "actuators", None)
    if act is None:
        raise ValueError("the plant parameters have no 'actuators' section "
                         "(configs/plant/empact.yaml: servo amplifiers and inverters)")
    return act
