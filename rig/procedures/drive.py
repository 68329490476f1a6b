"""The `drive_cycle` step of a sequence: a cycle, a vehicle and a shift strategy become
the setpoints of a road-load test.

    - name: NEDC
      drive_cycle:
        cycle: NEDC                       # NEDC | ECE15 | EUDC, or a CSV file:
                                          # {file: wltc.csv, columns: {t: time_s,
                                          #  v_vehicle: speed_kmh}, scale: {v_vehicle: 0.27778}}
        vehicle: compact                  # configs/vehicles/compact.yaml (or a path)
        strategy: economy                 # configs/strategies/economy.yaml (or a path),
                                          # or {best_efficiency: MAP/windows.csv}
        grade: 0.0                        # rad, optional (else the vehicle file's, else 0)
        shift_rate: 0.005                 # m/s, optional (else the current setpoint)
        dt: 0.1                           # s, schedule step, optional

It runs as two steps: a `set` of the vehicle (m_vehicle, f0, f1, f2, r_wheel, i_final,
grade), load_mode road and drive_mode driver (and shift_rate), then a `profile` of the
schedule, sampled every dt from the cycle (linear between its points):

    v_vehicle(t)   the cycle's speed [m/s]
    a_vehicle(t)   (v(t + dt/2) - v(t - dt/2)) / dt, the driver's feed-forward [m/s^2]
    r_g(t)         the strategy at (v, P), P = (m a + F_road(v)) v the demanded power at
                   the wheels; held while v < V_HOLD (no shifting a belt at standstill)
                   and rate-limited so that the primary sheave moves at most shift_rate

Everything is computed when the sequence loads, so the whole schedule is checked
against the limits (the shaft speeds and torques it implies, rig/sequence/bounds.py)
before any frame is sent; the controllers' road load, driver and ratio loops follow it
(controllers/road_load.py). A sample out of limits is refused naming the cycle's time
(and the CSV line of a cycle from a file).
"""
from __future__ import annotations

import math
from pathlib import Path

from controllers.road_load import road_force
from plant.config import ConfigError, Section
from rig.procedures.cycles import BUILT_IN, built_in
from rig.procedures.strategy import load_best_efficiency, load_strategy, strategy_dir
from rig.procedures.vehicle import load_vehicle, resolve, vehicle_dir
from rig.sequence.profile import Series, read_csv

__all__ = ["read_drive_cycle", "schedule", "V_HOLD", "DT_DEFAULT"]

V_HOLD = 0.5          # m/s: below this vehicle speed the ratio is held
DT_DEFAULT = 0.1      # s, schedule step
SHIFT_MARGIN = 0.98   # the schedule's sheave speed stays 2 % under shift_rate


class DriveCycle:
    """What a drive_cycle step read: the cycle (Series of v_vehicle), the vehicle, the
    strategy and the options."""

    def __init__(self, name, cycle, vehicle_name, vehicle, strategy, dt, v_eps):
        self.name, self.cycle, self.vehicle_name = name, cycle, vehicle_name
        self.vehicle, self.strategy, self.dt, self.v_eps = vehicle, strategy, dt, v_eps


def read_drive_cycle(reader, spec, sec: Section) -> None:
    """Fill ``spec`` (parser._Spec) from the step's body ``sec``: ``spec.before`` the
    setpoints of its `set`, ``spec.drive`` the rest; the schedule is built when the start
    state is known (rig/sequence/parser.py calls ``schedule``)."""
    from rig.sequence.parser import _hint, _within     # (the parser imports this module)
    label, file = spec.label, reader.file
    base = Path(file).parent
    cyc = sec.raw("cycle")
    cline = sec.line_of("cycle")
    what = f" (cycle of {label} in {file})"
    if isinstance(cyc, str):
        if cyc not in BUILT_IN:
            raise reader.err(cline, label, f"unknown cycle '{cyc}'{_hint(cyc, BUILT_IN)}; "
                                           f"built in: {', '.join(BUILT_IN)}, or "
                                           "{file: CSV, columns: {t: ..., v_vehicle: ...}}")
        cycle, cname = built_in(cyc), cyc
    elif isinstance(cyc, dict):
        csec = Section(cyc, file, "drive_cycle.cycle", cline)
        reader.only(spec, csec, ("file", "columns", "scale"), ("file", "columns"))
        with _within(label):
            cfile = csec.string("file")
        columns, scale = reader.columns(spec, csec, "drive_cycle.cycle", ("v_vehicle",))
        cycle = read_csv(reader.path_of(cfile), columns, scale, what)
        cname = cfile
        for i, v in enumerate(cycle.columns["v_vehicle"]):
            if v < 0:
                raise ConfigError(f"v_vehicle = {v:g} m/s is negative (the rig drives "
                                  f"forward){what}", cycle.file, cycle.lines[i])
    else:
        raise reader.err(cline, label, "drive_cycle.cycle is a built-in name "
                                       f"({', '.join(BUILT_IN)}) or {{file: CSV, columns: "
                                       "{t: COLUMN, v_vehicle: COLUMN}, scale: {...}}")
    with _within(label):
        vname = sec.string("vehicle")
    sraw = sec.raw("strategy")
    sline = sec.line_of("strategy")
    best = None
    if isinstance(sraw, dict):
        ssec = Section(sraw, file, "drive_cycle.strategy", sline)
        reader.only(spec, ssec, ("best_efficiency",), ("best_efficiency",))
        with _within(label):
            best = ssec.string("best_efficiency")
        sname = best
    elif isinstance(sraw, str) and sraw:
        sname = sraw
    else:
        raise reader.err(sline, label, "drive_cycle.strategy is a strategy file's name (or "
                                       "path), or {best_efficiency: MAP/windows.csv}")
    vpath = resolve(vname, base, vehicle_dir())
    try:
        _, vehicle = load_vehicle(vpath)
    except ConfigError as exc:
        if exc.message == "file not found":
            raise reader.err(sec.line_of("vehicle"), label, f"vehicle '{vname}': {vpath} not "
                                                            "found") from None
        raise
    lim = reader.bounds.limits
    spath = resolve(sname, base, strategy_dir()) if best is None else reader.path_of(best)
    try:
        if best is None:
            strategy = load_strategy(spath, lim.r_g_min, lim.r_g_max)
        else:
            strategy = load_best_efficiency(spath, lim.r_g_min, lim.r_g_max)
    except ConfigError as exc:
        if exc.message == "file not found":
            raise reader.err(sec.line_of("strategy"), label, f"strategy '{sname}': {spath} "
                                                             "not found") from None
        raise
    before = {"load_mode": ("road", spec.line), "drive_mode": ("driver", spec.line),
              "v_vehicle": (cycle.columns["v_vehicle"][0], cline), "a_vehicle": (0.0, cline)}
    vline = sec.line_of("vehicle")
    for key, value in vehicle.items():
        before[key] = (value, vline)
    with _within(label):
        if sec.has("grade"):
            before["grade"] = (sec.number("grade", unit="rad"), sec.line_of("grade"))
        elif "grade" not in before:
            before["grade"] = (0.0, spec.line)
        if sec.has("shift_rate"):
            before["shift_rate"] = (sec.number("shift_rate", unit="m/s", positive=True),
                                    sec.line_of("shift_rate"))
        dt = sec.number("dt", unit="s", min=0.01, max=1.0, default=DT_DEFAULT)
        sec.done()
    spec.before = before
    v_eps = reader.bounds.v_eps
    spec.drive = DriveCycle(cname, cycle, vname, vehicle, strategy, dt, v_eps)


def _toward(kin, r: float, target: float, dx_max: float) -> float:
    """The ratio nearest ``target`` that the primary sheave reaches from ratio ``r`` moving
    at most ``dx_max`` [m] (eq 11 through plant.kinematics)."""
    if target == r:
        return r
    x0 = kin.sheaves_for_ratio(r)[0]
    new = target
    for _ in range(4):
        dx = abs(kin.sheaves_for_ratio(new)[0] - x0)
        if dx <= dx_max:
            return new
        new = r + (new - r) * dx_max / dx * 0.999
    return r + (new - r) * 0.5


def schedule(drive: DriveCycle, start: dict, kin) -> Series:
    """The profile of a drive cycle from the state ``start`` (the setpoints after its
    `set`): v_vehicle, a_vehicle and r_g every drive.dt (module docstring)."""
    cyc = drive.cycle
    T = cyc.duration
    dt = drive.dt
    n = int(math.floor(T / dt + 1e-9))
    times = [k * dt for k in range(n + 1)]
    if times[-1] < T - 1e-9:
        times.append(T)
    sp = start
    m, f0, f1, f2, grade = sp["m_vehicle"], sp["f0"], sp["f1"], sp["f2"], sp["grade"]
    rate = sp["shift_rate"]
    r = float(sp["r_g"])
    vs, acc, rs, lines = [], [], [], []
    src_t, src_lines = cyc.times, cyc.lines
    j = 0
    for t in times:
        v = cyc.at(t)["v_vehicle"]
        lo, hi = max(0.0, t - dt / 2), min(T, t + dt / 2)
        a = (cyc.at(hi)["v_vehicle"] - cyc.at(lo)["v_vehicle"]) / (hi - lo)
        if vs:
            h = t - times[len(vs) - 1]
            if v >= V_HOLD:
                P = (m * a + road_force(v, f0, f1, f2, m, grade, drive.v_eps)) * v
                target = drive.strategy.ratio(v, P, v * sp["i_final"] / sp["r_wheel"])
                r = _toward(kin, r, target, SHIFT_MARGIN * rate * h)
        vs.append(v)
        acc.append(a)
        rs.append(r)
        if src_lines:
            while j + 1 < len(src_t) and src_t[j + 1] <= t:
                j += 1
            lines.append(src_lines[j])
    return Series(tuple(times), {"v_vehicle": tuple(vs), "a_vehicle": tuple(acc),
                                 "r_g": tuple(rs)}, tuple(lines), cyc.file)
