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

from plant.config import Section
from plant.params import param

__all__ = ["ServoParams", "InverterParams", "ActuatorParams", "ServoAmp", "Inverter",
           "actuator_params"]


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


class _Lag:
    """First-order lag, exact ZOH discretisation for step h [s]."""
    __slots__ = ("h", "tau", "E", "avg", "T_act")

    def __init__(self, tau: float, h: float):
        self.h, self.tau = h, tau
        self.E = math.exp(-h / tau)
        self.avg = tau / h * (1.0 - self.E)   # weight of (T - T_ref) in the step mean
        self.T_act = 0.0

    def advance(self, T_ref: float) -> float:
        """Move the output over one step towards T_ref; return the mean over the step."""
        T = self.T_act
        mean = T_ref + (T - T_ref) * self.avg
        self.T_act = T_ref + (T - T_ref) * self.E
        return mean


class ServoAmp:
    """Servo amplifier: peak clamp, I^2 t fold-back to T_cont, current-loop lag."""
    __slots__ = ("p", "lag", "h", "i2t", "i2t_max", "foldback", "limited", "bad_refs")

    def __init__(self, p: ServoParams, h: float):
        self.p, self.h = p, h
        self.lag = _Lag(p.tau, h)
        self.i2t = 0.0                                   # used allowance [N^2 m^2 s]
        self.i2t_max = (p.T_peak ** 2 - p.T_cont ** 2) * p.t_peak
        self.foldback = False
        self.limited = False                             # reference clamped this step
        self.bad_refs = 0

    @property
    def T_act(self) -> float:
        """Delivered torque at the end of the last step [N m]."""
        return self.lag.T_act

    @property
    def T_limit(self) -> float:
        """Torque limit in force now [N m]."""
        return self.p.T_cont if self.foldback else self.p.T_peak

    def step(self, T_ref: float) -> float:
        """One step with reference T_ref [N m]; returns the mean delivered torque [N m]."""
        try:
            ok = -1e300 < T_ref < 1e300                  # False for NaN and inf
        except TypeError:
            ok = False
        if not ok:
            self.bad_refs += 1
            T_ref = 0.0
        p = self.p
        lim = p.T_cont if self.foldback else p.T_peak
        if T_ref > lim:
            T_ref, self.limited = lim, True
        elif T_ref < -lim:
            T_ref, self.limited = -lim, True
        else:
            self.limited = False
        lag = self.lag
        T = lag.T_act
        mean = T_ref + (T - T_ref) * lag.avg
        lag.T_act = T_ref + (T - T_ref) * lag.E
        e = self.i2t + (mean * mean - p.T_cont * p.T_cont) * self.h
        if e > 0.0:
            self.i2t = e
            if e >= self.i2t_max:
                self.foldback = True
            elif self.foldback and e <= 0.9 * self.i2t_max:    # 10 % hysteresis
                self.foldback = False
        else:
            self.i2t = 0.0
            self.foldback = False
        return mean


class Inverter:
    """Motor inverter in torque mode: torque, power and speed limits, torque lag."""
    __slots__ = ("p", "lag", "limited", "bad_refs", "_wb")

    def __init__(self, p: InverterParams, h: float):
        self.p = p
        self.lag = _Lag(p.tau, h)
        self.limited = False
        self.bad_refs = 0
        self._wb = p.omega_base

    @property
    def T_act(self) -> float:
        return self.lag.T_act

    def limit(self, T_ref: float, omega: float) -> float:
        """The torque the inverter will aim for at speed omega [rad/s] (clamped T_ref)."""
        p = self.p
        w = abs(omega)
        lim = p.T_max if w <= self._wb else p.P_max / w
        T = lim if T_ref > lim else (-lim if T_ref < -lim else T_ref)
        if w > p.omega_max and T * omega > 0.0:          # would accelerate past omega_max
            k = 1.0 - (w - p.omega_max) / p.overspeed_band
            T = T * k if k > 0.0 else 0.0
        return T

    def step(self, T_ref: float, omega: float) -> float:
        """One step with reference T_ref [N m] at motor speed omega [rad/s]; mean torque."""
        try:
            ok = -1e300 < T_ref < 1e300
        except TypeError:
            ok = False
        if not ok:
            self.bad_refs += 1
            T_ref = 0.0
        T = self.limit(T_ref, omega)
        self.limited = T != T_ref
        lag = self.lag
        T0 = lag.T_act
        lag.T_act = T + (T0 - T) * lag.E
        return T + (T0 - T) * lag.avg


def actuator_params(params) -> ActuatorParams:
    """The drives of a PlantParams (its ``actuators:`` section, configs/plant/empact.yaml)."""
    act = getattr(params, "actuators", None)
    if act is None:
        raise ValueError("the plant parameters have no 'actuators' section "
                         "(configs/plant/empact.yaml: servo amplifiers and inverters)")
    return act
