"""`rig bench controllers`: cost of one RigControllers.step (what the rig's loop runs:
the commands, without the internals dict of ``update``) in its four regimes.

Tooling, not control: this module (and only this one in controllers/) reads a clock.
Figures are medians and 99th percentiles of single calls [us] over 5000 steps of each
regime with a moving encoder (so the ratio estimate is recomputed every step, as on the
rig): holding a ratio, shifting at 2 mm/s, slip control, slip control while shifting.
"""
from __future__ import annotations

import math
import time

__all__ = ["run"]


def _meas(kin, r_g: float) -> dict:
    th_mp, th_ms = kin.servo_angles_for_ratio(r_g)
    return {"theta_mp": th_mp, "omega_mp": 0.0, "T_mp_act": 0.0, "theta_ms": th_ms,
            "omega_ms": 0.0, "T_ms_act": 0.2, "omega_p": 150.0, "omega_s": 0.99 * r_g * 150.0,
            "omega_d": 150.0, "T_d_act": 10.0, "T_l_act": -20.0, "T_in": 10.0, "T_ds": 80.0,
            "T_lm": 20.0}


def run(n: int = 5000, params=None, gains=None) -> dict:
    from controllers.gains import load_gains
    from controllers.rig_controllers import RigControllers
    from plant.params import load_params

    params = params or load_params()
    gains = gains or load_gains()
    rc = RigControllers(gains, params, 1e-3)
    base = _meas(rc.kin, 0.5)
    regimes = {"hold": dict(r_g=0.5, clamp_mode="open_loop"),
               "shift": dict(r_g=2.0, clamp_mode="open_loop"),
               "slip": dict(r_g=0.5, clamp_mode="slip"),
               "slip_shift": dict(r_g=2.0, clamp_mode="slip")}
    out = {}
    clock = time.perf_counter_ns
    for name, sp_over in regimes.items():
        sp = {"r_g": 0.5, "shift_rate": 0.002, "omega_p": 150.0, "T_load": 20.0,
              "T_ms": 0.2, "clamp_mode": "open_loop", "nu": 0.02}
        sp.update(sp_over)
        meas = dict(base)
        rc.reset(meas)
        th0 = meas["theta_mp"]
        times = []
        for k in range(n):
            meas["theta_mp"] = th0 + 0.0314 * k          # 31 rad/s: M_p shifting at 2 mm/s
            meas["omega_p"] = meas["omega_d"] = 150.0 + 0.1 * math.sin(0.01 * k)
            t0 = clock()
            rc.step(meas, sp)
            times.append(clock() - t0)
        times.sort()
        out[f"controllers_{name}_us_p50"] = round(times[n // 2] / 1e3, 2)
        out[f"controllers_{name}_us_p99"] = round(times[int(0.99 * n)] / 1e3, 2)
    return out
