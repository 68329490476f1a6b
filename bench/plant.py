"""`rig bench plant`: simulated seconds per wall-clock second of the plant alone at 1 ms.

Why a recorded command sequence: the figure is the plant's own cost, so the commands of
a closed-loop run like the paper's validation run (section 5.2: 150 rad/s, 20 N m load,
T_ms = 0.2 N m, shift from r_g = 0.5 at 2 mm/s of primary sheave speed) are recorded
once with a small loop, then replayed open loop into fresh plants; the replay gives the
same trajectory (the plant is deterministic) without the loop's cost. The plant's step
is compiled single-threaded code (plant/stepkernel.py, numba without parallel loops), so
it runs on one core; the process is not pinned, since on a shared machine pinning only
queues it behind the other work on that core. The figures are medians over repeats:
wall clock (the figure asked for) and process CPU time (less sensitive to a loaded
machine).
"""
from __future__ import annotations

import statistics
import time

__all__ = ["run", "record_commands"]

_DT = 1e-3


def record_commands(params, seconds: float = 6.0, dt: float = _DT) -> list:
    """Actuation of a closed loop like the paper's run: clamp to T_ms = 0.2 N m with
    20 N m load at 150 rad/s (1 s), then shift up at x_p rate 2 mm/s."""
    from plant.model import Actuation, Plant
    pl = Plant(params, dt=dt, r_g=0.5, omega_p=150.0)
    kin = pl.kin
    dl = params.driveline
    T_l = -20.0 * dl.final_drive_ratio / dl.fixed_gear_ratio
    s = pl.sensors
    theta_ref, i_w, acts = s["theta_mp"], 0.0, []
    rate = -kin.w / kin.c_p * 0.002                       # theta_mp rate at 2 mm/s
    n = int(round(seconds / dt))
    n_clamp = int(round(1.0 / dt))
    for k in range(n):
        s = pl.sensors
        shifting = k >= n_clamp
        if shifting:
            theta_ref += rate * dt
        w_ms_ref = kin.shift_rates(pl.truth["r_g"], 0.002)[2] if shifting and k % 10 == 0 else \
            (w_ms_ref if shifting else 0.0)
        T_ms = min(0.2, 0.2 * (k + 1) * dt / 0.2) - 0.005 * (s["omega_ms"] - w_ms_ref)
        T_mp = 5.0 * (theta_ref - s["theta_mp"]) + 0.02 * ((rate if shifting else 0.0) - s["omega_mp"])
        e = 150.0 - s["omega_d"]
        i_w += 50.0 * e * dt
        a = Actuation(T_mp=T_mp, T_ms=T_ms, T_d=5.0 * e + i_w, T_l=T_l)
        acts.append(a)
        pl.step(a)
    return acts


def run(repeats: int = 5) -> dict:
    """{"plant_rt_factor": median simulated s per wall s, "plant_rt_factor_cpu": the same
    per CPU second of this process, "plant_step_us": median wall us per
    step, "plant_newton_per_1000": Newton corrections per 1000 steps, "plant_lu_per_1000":
    LU factorisations per 1000 steps, "plant_substepped_per_1000": steps done again as
    sub-steps (Plant.step)}."""
    from plant.model import Plant
    from plant.params import load_params
    params = load_params()
    acts = record_commands(params)
    times, cpu, pl = [], [], None
    for _ in range(repeats):
        pl = Plant(params, dt=_DT, r_g=0.5, omega_p=150.0)
        step = pl.step
        t0, c0 = time.perf_counter(), time.process_time()
        for a in acts:
            step(a)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    wall = statistics.median(times)
    n = len(acts)
    return {"plant_rt_factor": round(n * _DT / wall, 1),
            "plant_rt_factor_cpu": round(n * _DT / statistics.median(cpu), 1),
            "plant_step_us": round(wall / n * 1e6, 2),
            "plant_newton_per_1000": round(1000.0 * pl.n_newton / n, 2),
            "plant_lu_per_1000": round(1000.0 * pl.n_factor / n, 1),
            "plant_substepped_per_1000": round(1000.0 * pl.n_substepped / n, 2)}


def variator() -> dict:
    """`rig bench variator`: per-call times [us] of the belt coupling of one plant step
    (clamping forces, slip, belt torque), medians of 7 repeats, CPU time."""
    import time
    import timeit

    from plant.kinematics import Kinematics
    from plant.variator import VariatorModel, clamping_forces
    from plant.params import load_params
    from plant.traction import belt_torque, slip_partials

    P = load_params()
    vm, tp, beta = VariatorModel(P), P.traction, P.geometry.beta
    kin = Kinematics(P)
    cases = {"UD": (0.7, 60.0), "UR": (0.7, 0.0), "OD": (1.6, 60.0)}
    calls = {}
    for name, (r_g, T_p) in cases.items():
        R_p, R_s = kin.radii_for_ratio(r_g)
        calls[f"clamping_forces_{name}_us"] = (
            lambda R_p=R_p, R_s=R_s, T_p=T_p: clamping_forces(R_p, R_s, 2.2e-4, T_p, 150.0, vm))
    R_p, R_s = kin.radii_for_ratio(0.7)
    calls["slip_partials_us"] = lambda: slip_partials(150.0, 104.0, 0.7, tp)
    calls["belt_torque_us"] = lambda: belt_torque(0.012, 0.7, 1e4, R_s, beta, tp)
    n, out = 20000, {}
    for key, fn in calls.items():
        ts = sorted(timeit.repeat(fn, number=n, repeat=7, timer=time.process_time))
        out["variator_" + key] = round(ts[3] / n * 1e6, 3)
    return out


def friction() -> dict:
    """`rig bench friction`: time [us] of one LuGre step (lugre_update), sliding and
    sticking, medians of 7 repeats, CPU time."""
    import time
    import timeit

    from plant.friction import LuGreParams, lugre_update

    p = LuGreParams(name="b", kind="translational", sigma0=1e8, sigma1=2e4, sigma2=200.0,
                    Fc=20.0, Fs=30.0, vs=1e-4, load_c=0.05, load_s=0.07)
    n, out = 50000, {}
    for key, v in (("sliding", 1e-3), ("sticking", 0.0)):
        ts = sorted(timeit.repeat(lambda v=v: lugre_update(1e-6, v, 1e-3, 1e4, p), number=n,
                                  repeat=7, timer=time.process_time))
        out[f"friction_lugre_update_{key}_us"] = round(ts[3] / n * 1e6, 3)
    return out
