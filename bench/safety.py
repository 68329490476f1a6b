"""`rig bench safety`: cost of the supervisor per loop cycle (update + commands) [us].

Two cases, each the median of 5 repeats of 5000 cycles: RUNNING with every input
healthy (the common cycle) and a safe stop in progress.
"""
from __future__ import annotations

import dataclasses
import statistics
import time

from plant.config import Section
from rig.can.config import default_config_path
from rig.can.dbc import STATUS_ENABLED
from rig.safety.supervisor import Supervisor

_N, _REPEATS = 5000, 5


def _inputs(sup: Supervisor):
    meas = {k: 0.0 for s in sup.watchdogs.frame_signals.values() for k in s}
    meas.update(omega_p=100.0, omega_s=100.0, omega_d=100.0, omega_l=100.0, estop=False,
                T_d_act=120.0, T_l_act=-60.0, T_mp_act=0.5, T_ms_act=0.4, T_in=120.0, T_ds=100.0)
    for a in ("mp", "ms", "d", "l"):
        meas[f"{a}_status"] = STATUS_ENABLED
    ages = {f: (0.001, 0.005) for f in sup.watchdogs.frame_signals}
    health = {"rejected": {"checksum": 0, "length": 0, "counter": 0, "decode": 0},
              "unknown_ids": 0, "bus_errors": 0, "bus_off": False, "overruns": 0, "stall_s": 0.0}
    return meas, {"r_g": 1.0, "nu": 0.01, "F_s_est": 15000.0}, ages, health


def _time(sup, t, meas, est, ages, health, ctrl) -> tuple[float, float]:
    dt = sup.dt
    t0 = time.perf_counter()
    for _ in range(_N):
        t += dt
        d = sup.update(t, meas, est, ages, health, {})
        sup.commands(d, ctrl, meas)
    return (time.perf_counter() - t0) / _N * 1e6, t


def supervisor_cycle() -> dict:
    root = Section.load(default_config_path())
    ctrl = {"T_mp": 0.5, "T_ms": 0.4, "T_d": 120.0, "T_l": -60.0}
    running, stopping = [], []
    for _ in range(_REPEATS):
        sup = Supervisor.from_config(root, 1e-3)
        meas, est, ages, health = _inputs(sup)
        sup.update(0.0, meas, est, ages, health, {"start": True})
        t = 0.001
        sup.update(t, meas, est, ages, health, {})
        us, t = _time(sup, t, meas, est, ages, health, ctrl)
        running.append(us)
        sup.scfg = dataclasses.replace(sup.scfg, timeout_s=1e9)   # T_in stays high: holds
        sup.update(t, meas, est, ages, health, {"stop": True})
        us, t = _time(sup, t, meas, est, ages, health, ctrl)
        stopping.append(us)
    return {"safety_cycle_running_us_median": round(statistics.median(running), 2),
            "safety_cycle_stopping_us_median": round(statistics.median(stopping), 2)}
