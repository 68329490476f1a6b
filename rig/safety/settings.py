"""Readers of configs/rig.yaml ``watchdogs:`` and ``safe_stop:`` (the keys in the file are
required; the optional keys below have defaults, so the file stays short).

watchdogs (optional keys): window_s (1 s: the window of overrun_budget and bus errors),
bus_error_budget (20 per window), reject_burst (5 rejected frames within reject_window_ms
= 100 ms is a fault; fewer are tolerated and counted), arm_timeout_ms (500: devices must
answer and amplifiers report enabled within this after start), plausibility_tol_rad_s
(5) / plausibility_frac (0.1) / plausibility_ms (100: a shaft speed disagreeing with its
motor encoder longer than this is a stuck sensor), tracking_ms (200: an amplifier's torque
not following its command longer than this is a fault; 0 disables), tracking_frac (0.2).

safe_stop (optional keys): debounce_s (0.05 s the shaft torques must stay below
shaft_torque_zero_Nm before release), settle_s (0.5 s after the torque ramp when the
torque sensors are stale: release by time), release_Nm_per_s (2 N m/s, T_ms ramp down),
unclamped_ramp_Nm_per_s (4000 N m/s, the torque ramp once the clamping servo is down).

Every value has a range that keeps its watchdog or stop meaningful (a stall limit of
1e300 ms, or a 'zero' shaft torque of 1e300 N m, would switch the protection off while
looking configured): outside it the file is refused, naming the key.
"""
from __future__ import annotations

from dataclasses import dataclass

from plant.config import Section


@dataclass(frozen=True)
class WatchdogConfig:
    overrun_budget: int
    stall_ms: float
    window_s: float = 1.0
    bus_error_budget: int = 20
    reject_burst: int = 5
    reject_window_ms: float = 100.0
    arm_timeout_ms: float = 500.0
    plausibility_tol_rad_s: float = 5.0
    plausibility_frac: float = 0.1
    plausibility_ms: float = 100.0
    tracking_ms: float = 200.0
    tracking_frac: float = 0.2
    slip_floor: float = 0.03
    slip_rate_per_s: float = 0.3
    slip_window_ms: float = 5.0
    slip_hold_ms: float = 3.0
    slip_floor_ms: float = 20.0
    slip_omega_min: float = 30.0

    @classmethod
    def from_section(cls, sec: Section) -> "WatchdogConfig":
        d = cls.__dataclass_fields__
        cfg = cls(
            overrun_budget=sec.integer("overrun_budget", min=0, max=100_000),
            stall_ms=sec.number("stall_ms", unit="ms", positive=True, max=1000),
            window_s=sec.number("window_s", unit="s", positive=True, max=60,
                                default=d["window_s"].default),
            bus_error_budget=sec.integer("bus_error_budget", min=0, max=100_000,
                                         default=d["bus_error_budget"].default),
            reject_burst=sec.integer("reject_burst", min=2, max=1000, default=d["reject_burst"].default),
            reject_window_ms=sec.number("reject_window_ms", unit="ms", positive=True, max=10_000,
                                        default=d["reject_window_ms"].default),
            arm_timeout_ms=sec.number("arm_timeout_ms", unit="ms", positive=True, max=60_000,
                                      default=d["arm_timeout_ms"].default),
            plausibility_tol_rad_s=sec.number("plausibility_tol_rad_s", unit="rad/s", positive=True,
                                              max=100,
                                              default=d["plausibility_tol_rad_s"].default),
            plausibility_frac=sec.number("plausibility_frac", min=0, max=1,
                                         default=d["plausibility_frac"].default),
            plausibility_ms=sec.number("plausibility_ms", unit="ms", positive=True, max=10_000,
                                       default=d["plausibility_ms"].default),
            tracking_ms=sec.number("tracking_ms", unit="ms", min=0, max=10_000,
                                  default=d["tracking_ms"].default),
            tracking_frac=sec.number("tracking_frac", min=0, max=1, default=d["tracking_frac"].default),
            slip_floor=sec.number("slip_floor", min=0, max=1, default=d["slip_floor"].default),
            slip_rate_per_s=sec.number("slip_rate_per_s", unit="1/s", positive=True, max=1000,
                                       default=d["slip_rate_per_s"].default),
            slip_window_ms=sec.number("slip_window_ms", unit="ms", positive=True, max=1000,
                                      default=d["slip_window_ms"].default),
            slip_hold_ms=sec.number("slip_hold_ms", unit="ms", min=0, max=100,
                                    default=d["slip_hold_ms"].default),
            slip_floor_ms=sec.number("slip_floor_ms", unit="ms", positive=True, max=10_000,
                                     default=d["slip_floor_ms"].default),
            slip_omega_min=sec.number("slip_omega_min", unit="rad/s", min=0, max=1000,
                                      default=d["slip_omega_min"].default),
        )
        sec.done()
        return cfg


@dataclass(frozen=True)
class SafeStopConfig:
    torque_ramp_Nm_per_s: float
    shaft_torque_zero_Nm: float
    hold_T_ms: float
    timeout_s: float
    debounce_s: float = 0.05
    settle_s: float = 0.5
    release_Nm_per_s: float = 2.0
    unclamped_ramp_Nm_per_s: float = 4000.0
    slip_T_ms: float = 0.45
    slip_ramp_Nm_per_s: float = 4000.0
    sensor_T_ms: float = 0.45
    clamp_rise_Nm_per_s: float = 10.0

    @classmethod
    def from_section(cls, sec: Section) -> "SafeStopConfig":
        d = cls.__dataclass_fields__
        cfg = cls(
            torque_ramp_Nm_per_s=sec.number("torque_ramp_Nm_per_s", unit="N m/s", min=10, max=100_000),
            shaft_torque_zero_Nm=sec.number("shaft_torque_zero_Nm", unit="N m", positive=True, max=50),
            hold_T_ms=sec.number("hold_T_ms", unit="N m", min=0, max=10),
            timeout_s=sec.number("timeout_s", unit="s", positive=True, max=60),
            debounce_s=sec.number("debounce_s", unit="s", min=0, max=10, default=d["debounce_s"].default),
            settle_s=sec.number("settle_s", unit="s", min=0, max=60, default=d["settle_s"].default),
            release_Nm_per_s=sec.number("release_Nm_per_s", unit="N m/s", positive=True,
                                        default=d["release_Nm_per_s"].default),
            unclamped_ramp_Nm_per_s=sec.number(
                "unclamped_ramp_Nm_per_s", unit="N m/s", positive=True,
                default=d["unclamped_ramp_Nm_per_s"].default),
            slip_T_ms=sec.number("slip_T_ms", unit="N m", min=0, max=10,
                                 default=d["slip_T_ms"].default),
            slip_ramp_Nm_per_s=sec.number("slip_ramp_Nm_per_s", unit="N m/s", min=10,
                                          max=100_000, default=d["slip_ramp_Nm_per_s"].default),
            sensor_T_ms=sec.number("sensor_T_ms", unit="N m", min=0, max=10,
                                   default=d["sensor_T_ms"].default),
            clamp_rise_Nm_per_s=sec.number("clamp_rise_Nm_per_s", unit="N m/s", positive=True,
                                           max=10_000, default=d["clamp_rise_Nm_per_s"].default),
        )
        sec.done()
        return cfg
