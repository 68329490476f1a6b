"""Efficiency and actuation-power maps: a compact grid becomes a test sequence.

    name: efficiency_map
    description: ...                     # optional
    ratios: [0.6, 1.0, 1.6]              # r_g [-]
    speeds: [100, 150, 200]              # omega_p [rad/s]
    T_load: [20, 40, 60]                 # load torque at the secondary shaft [N m]
                                         # (or T_in: [...], input torque, T_load = T_in / r_g)
    T_ms: 0.3                            # N m, clamping (or {safety_factor: 1.5, min: 0.1}:
                                         # per point, eq 16 at the load, times the factor)
    margin: 1.3                          # the load stays under capacity / margin
    settle: 5.0                          # s, the steady window (EU 2017/2400 Annex VI: >= 5 s)
    record: 5.0                          # s, the recorded window (Annex VI: 5-15 s)
    steady: {omega_p: 1.0, T_in: 2.0}    # spreads over the window (default this)
    timeout: 30.0                        # s, longest wait for steady; then the point is
                                         # recorded anyway and flagged 'not steady'
    shift_rate: 0.002                    # m/s, primary sheave speed of the shifts
    speed_rate: 50.0                     # rad/s^2, speed changes
    load_rate: 100.0                     # N m/s, load changes

Ordering: the ratio is the slow axis (a shift takes seconds), so the ratios are visited
once each, in order from the first; within a ratio the speeds go up or down (the last
speed of one ratio is the first of the next) and the loads up or down in turn
(serpentine), so consecutive points differ in one coordinate. Before every shift the
load goes to the map's lowest load that the belt carries at both ratios. Each point:
the speed and load ramps, `steady` (on_timeout: continue), `record`.

Belt capacity (eq 16 at mu_max, the clamping force used F_s = clamp_gain T_ms, friction
free: plant.kinematics): T_s,max = 2 mu_max(r_g) F_s R_s(r_g) / cos(beta). A point whose
load exceeds T_s,max / margin, or whose state any limit refuses (rig/sequence/bounds.py:
speeds, torques, power, clamping force), is skipped with a note; a grid of which no
point remains is refused (one line naming the file).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from controllers.estimate import clamp_for_torque
from plant import traction
from plant.config import ConfigError, Section, did_you_mean, load_yaml
from plant.kinematics import Kinematics
from rig.sequence.bounds import Bounds
from rig.sequence.setpoints import SIGNALS, defaults

__all__ = ["MapSpec", "Point", "load_map", "generate", "capacity"]

KEYS = ("name", "description", "ratios", "speeds", "T_load", "T_in", "T_ms", "margin",
        "settle", "record", "steady", "timeout", "shift_rate", "speed_rate", "load_rate")
DEFAULT_STEADY = (("omega_p", 1.0), ("T_in", 2.0))


@dataclass(frozen=True)
class Point:
    r_g: float
    omega_p: float
    T_load: float
    T_ms: float
    name: str = ""


@dataclass
class MapSpec:
    name: str
    description: str
    file: str
    ratios: tuple
    speeds: tuple
    loads: tuple            # the grid's torque values as written
    torque: str             # "T_load" or "T_in"
    T_ms: float | None      # fixed clamping, or None with safety_factor
    safety_factor: float
    T_ms_min: float
    margin: float
    settle: float
    record: float
    steady: tuple
    timeout: float
    shift_rate: float
    speed_rate: float
    load_rate: float
    notes: list = field(default_factory=list)


_hint = did_you_mean


def _numbers(sec: Section, key: str, unit: str, positive: bool = True) -> tuple:
    items = sec.items(key)
    u = f" {unit}" if unit else ""
    if not items:
        raise sec.error(key, f"needs at least one value{u}")
    out = []
    for i, v, line in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{key}[{i}]: expected a number{u}, got {v!r}", sec.file, line)
        if positive and not v > 0:
            raise ConfigError(f"{key}[{i}]: must be > 0{u}, got {v:g}", sec.file, line)
        if float(v) in out:
            raise ConfigError(f"{key}[{i}] = {v:g} is listed twice", sec.file, line)
        out.append(float(v))
    return tuple(out)


def load_map(path: str | Path, gains) -> MapSpec:
    """Read a map grid file; ConfigError naming file, line and key."""
    path = str(path)
    root = Section(load_yaml(path), path)
    for key in root.keys():
        if key not in KEYS:
            raise root.error(key, f"unknown key '{key}'{_hint(key, KEYS)}; a map has "
                                  f"{', '.join(KEYS)}")
    name = root.string("name")
    if not name.strip():
        raise root.error("name", "must not be empty")
    description = root.string("description", default="")
    ratios = _numbers(root, "ratios", "")
    speeds = _numbers(root, "speeds", "rad/s")
    has_load, has_in = root.has("T_load"), root.has("T_in")
    if has_load == has_in:
        raise root.error(None, "a map needs its torques as 'T_load' (at the secondary shaft) "
                               "or 'T_in' (input torque), one of the two")
    torque = "T_load" if has_load else "T_in"
    loads = _numbers(root, torque, "N m")
    T_ms, sf, T_ms_min = None, 1.0, 0.0
    raw = root.raw("T_ms", default=0.3)
    if isinstance(raw, dict):
        c = root.section("T_ms")
        sf = c.number("safety_factor", unit="-", min=1.0, max=5.0)
        T_ms_min = c.number("min", unit="N m", min=0.0, default=0.05)
        c.done()
    else:
        T_ms = root.number("T_ms", unit="N m", positive=True, default=0.3)
    margin = root.number("margin", unit="-", min=1.0, max=5.0, default=1.3)
    settle = root.number("settle", unit="s", positive=True, max=600.0, default=5.0)
    record = root.number("record", unit="s", positive=True, max=600.0, default=5.0)
    steady = DEFAULT_STEADY
    if root.has("steady"):
        st = root.section("steady")
        out = []
        for key in st.keys():
            if key not in SIGNALS:
                raise st.error(key, f"unknown signal '{key}'{_hint(key, SIGNALS)}")
            out.append((key, st.number(key, positive=True)))
        st.done()
        if not out:
            raise root.error("steady", "needs at least one {SIGNAL: SPREAD}")
        steady = tuple(out)
    timeout = root.number("timeout", unit="s", positive=True, max=3600.0,
                          default=max(30.0, 3 * settle))
    if timeout < settle:
        raise root.error("timeout", f"must be at least settle ({settle:g} s)")
    shift_rate = root.number("shift_rate", unit="m/s", positive=True,
                             max=gains.ratio.shift_rate_max, default=0.002)
    speed_rate = root.number("speed_rate", unit="rad/s^2", positive=True,
                             max=gains.speed.omega_p_rate, default=gains.speed.omega_p_rate)
    load_rate = root.number("load_rate", unit="N m/s", positive=True,
                            max=gains.load.T_load_rate, default=min(100.0, gains.load.T_load_rate))
    root.done()
    return MapSpec(name, description, path, ratios, speeds, loads, torque, T_ms, sf,
                   T_ms_min, margin, settle, record, steady, timeout, shift_rate, speed_rate,
                   load_rate)


def capacity(r_g: float, T_ms: float, kin: Kinematics, params) -> float:
    """T_s,max [N m]: the torque the belt carries at ratio r_g with the clamping force of
    T_ms [N m] (eq 16 at mu_max; controllers.estimate.clamp_for_torque inverted)."""
    R_s = kin.radii_for_ratio(r_g)[1]
    mu = traction.mu_peak(r_g, params.traction)
    return kin.clamp_gain * T_ms / clamp_for_torque(1.0, mu, R_s, params.geometry.beta)


def _points(spec: MapSpec, bounds: Bounds, kin, params) -> list[Point]:
    """The points in visiting order (module docstring), skipped ones noted in spec.notes."""
    lim = bounds.limits
    out: list[Point] = []
    up_speed = True
    for i, r in enumerate(sorted(spec.ratios)):
        speeds = sorted(spec.speeds, reverse=not up_speed)
        up_speed = not up_speed
        up_load = True
        for w in speeds:
            row = []
            for T in sorted(spec.loads, reverse=not up_load):
                T_load = T if spec.torque == "T_load" else T / r
                tag = f"r_g {r:g}, omega_p {w:g} rad/s, {spec.torque} {T:g} N m"
                if not lim.r_g_min <= r <= lim.r_g_max:
                    spec.notes.append(f"skipped {tag}: r_g outside limits.r_g "
                                      f"{lim.r_g_min:g} .. {lim.r_g_max:g}")
                    continue
                if spec.T_ms is not None:
                    T_ms = spec.T_ms
                else:
                    R_s = kin.radii_for_ratio(r)[1]
                    mu = traction.mu_peak(r, params.traction)
                    F = clamp_for_torque(T_load, mu, R_s, params.geometry.beta)
                    T_ms = max(spec.T_ms_min, spec.safety_factor * F / kin.clamp_gain)
                    T_ms = round(T_ms, 4)
                cap = capacity(r, T_ms, kin, params)
                if abs(T_load) > cap / spec.margin:
                    spec.notes.append(f"skipped {tag}: T_load {T_load:.4g} N m over the belt's "
                                      f"capacity {cap:.4g} N m / margin {spec.margin:g} at "
                                      f"T_ms {T_ms:g} N m (eq 16)")
                    continue
                sp = defaults()
                sp.update(r_g=r, omega_p=w, T_load=T_load, T_ms=T_ms,
                          shift_rate=spec.shift_rate)
                problems = bounds.problems(sp)
                if problems:
                    spec.notes.append(f"skipped {tag}: {problems[0].text}")
                    continue
                row.append(Point(r, w, T_load, T_ms))
            if row:
                out.extend(row)
                up_load = not up_load
    for k, p in enumerate(out):
        out[k] = Point(p.r_g, p.omega_p, p.T_load, p.T_ms,
                       f"P{k + 1:02d} r_g {p.r_g:g} omega_p {p.omega_p:g} T_load {p.T_load:.4g}")
    return out


def _q(text: str) -> str:
    return json.dumps(text)         # a JSON string is a YAML double-quoted scalar


def generate(spec: MapSpec, limits, params, gains) -> tuple[str, list[Point]]:
    """(sequence YAML text, points) for the map; ConfigError if no point remains."""
    kin = Kinematics(params)
    bounds = Bounds.for_plant(limits, params, gains)
    points = _points(spec, bounds, kin, params)
    if not points:
        first = spec.notes[0] if spec.notes else "no point"
        raise ConfigError(f"every point of the grid ({len(spec.ratios)} ratios x "
                          f"{len(spec.speeds)} speeds x {len(spec.loads)} loads) is outside "
                          f"the limits; first: {first}", spec.file, None, spec.torque)
    lines = [f"# generated by rig map from {spec.file} (rig/procedures/map.py): "
             f"{len(points)} points"]
    for note in spec.notes:
        lines.append(f"# {note}")
    lines.append(f"name: {_q(spec.name)}")
    desc = spec.description or (f"map of {len(points)} points: ratios "
                                f"{', '.join(f'{r:g}' for r in spec.ratios)}; speeds "
                                f"{', '.join(f'{w:g}' for w in spec.speeds)} rad/s; "
                                f"{spec.torque} {', '.join(f'{t:g}' for t in spec.loads)} N m")
    lines.append(f"description: {_q(' '.join(desc.split()))}")
    first = points[0]
    lines.append(f"initial: {{r_g: {first.r_g!r}, shift_rate: {spec.shift_rate!r}, "
                 f"omega_p: 0.0, T_load: 0.0, T_ms: 0.0}}")
    lines += ["abort:", "  - when: \"abs(nu) > 0.05 and omega_p > 20\"",
              "    reason: \"variator slip over 5 %\"", "steps:"]
    r0 = first.r_g
    steps = [("at the first ratio", f"wait: {{until: \"r_g > {r0 - 0.02:.4g} and r_g < "
                                    f"{r0 + 0.02:.4g}\", timeout: 0.5}}"),
             ("clamp", f"ramp: {{T_ms: {first.T_ms!r}, duration: 0.3}}"),
             ("clamp settle", "hold: 0.5")]
    state = {"r_g": r0, "omega_p": 0.0, "T_load": 0.0, "T_ms": first.T_ms}
    low = min(p.T_load for p in points)
    until = ", ".join(f"{k}: {v!r}" for k, v in spec.steady)
    def ok(r: float, w: float, T: float, T_ms: float) -> bool:
        sp = defaults()
        sp.update(r_g=r, omega_p=w, T_load=T, T_ms=T_ms, shift_rate=spec.shift_rate)
        return (abs(T) <= capacity(r, T_ms, kin, params) / spec.margin
                and not bounds.problems(sp))

    for p in points:
        if p.r_g != state["r_g"]:
            # to a load both ratios carry, then shift (the load stays within capacity)
            carry = min(low, state["T_load"])
            if carry != state["T_load"]:
                steps.append(("before the shift", _ramp("T_load", carry, spec.load_rate)))
                state["T_load"] = carry
            # and at a speed both ratios allow (omega_s = r_g omega_p grows with r_g)
            T_ms = state["T_ms"]
            if not ok(p.r_g, state["omega_p"], carry, T_ms):
                w = next((w for w in (p.omega_p,) + tuple(sorted(spec.speeds))
                          if ok(state["r_g"], w, carry, T_ms) and ok(p.r_g, w, carry, T_ms)),
                         None)
                if w is None:
                    raise ConfigError(f"no speed of the grid at which both r_g "
                                      f"{state['r_g']:g} and {p.r_g:g} are within the limits "
                                      f"at T_load {carry:g} N m: the shift between them "
                                      "cannot be made", spec.file, None, "speeds")
                steps.append(("before the shift", _ramp("omega_p", w, spec.speed_rate)))
                state["omega_p"] = w
            steps.append((f"shift to {p.r_g:g}", f"shift: {{r_g: {p.r_g!r}, rate: "
                                                 f"{spec.shift_rate!r}}}"))
            state["r_g"] = p.r_g
        if p.T_ms > state["T_ms"]:          # more clamping before more load
            steps.append(("clamp", f"ramp: {{T_ms: {p.T_ms!r}, duration: 0.3}}"))
            state["T_ms"] = p.T_ms
        if p.omega_p != state["omega_p"]:
            steps.append(("speed", _ramp("omega_p", p.omega_p, spec.speed_rate)))
            state["omega_p"] = p.omega_p
        if p.T_load != state["T_load"]:
            steps.append(("load", _ramp("T_load", p.T_load, spec.load_rate)))
            state["T_load"] = p.T_load
        if p.T_ms < state["T_ms"]:          # less clamping after less load
            steps.append(("clamp", f"ramp: {{T_ms: {p.T_ms!r}, duration: 0.3}}"))
            state["T_ms"] = p.T_ms
        steps.append((f"{p.name} steady", f"steady: {{until: {{{until}}}, for: "
                                          f"{spec.settle!r}, timeout: {spec.timeout!r}, "
                                          "on_timeout: continue}"))
        steps.append((p.name, f"record: {{name: {_q(p.name)}, duration: {spec.record!r}}}"))
    steps += [("load off", _ramp("T_load", 0.0, spec.load_rate)),
              ("spin down", _ramp("omega_p", 0.0, spec.speed_rate)),
              ("standstill", "wait: {until: \"abs(omega_p) < 0.2\", timeout: 2.0}")]
    for name, body in steps:
        lines.append(f"  - name: {_q(name)}")
        lines.append(f"    {body}")
    return "\n".join(lines) + "\n", points


def _ramp(key: str, target: float, rate: float) -> str:
    return f"ramp: {{{key}: {target!r}, rate: {rate!r}}}"
