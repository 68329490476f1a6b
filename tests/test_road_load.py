"""Drive cycles with road-load emulation: the NEDC as defined, cycles from CSV, the vehicle
and strategy files, the road-load and driver controllers (pure, against a rigid load side
with the rig's delays), and closed-loop runs on the simulated rig: a shortened cycle in
CI (ECE-15 with short idles and the EUDC's climb to 70 km/h, about 210 s of rig time,
25-40 s here), the full NEDC with RIG_FULL_CYCLES=1 (about 1180 s of rig time)."""
import math
import os
from pathlib import Path

import pytest

from controllers.gains import load_gains
from controllers.road_load import Driver, RoadLoad, road_force
from plant.config import ConfigError, Section
from plant.params import load_params
from rig.cli import main
from rig.procedures.cycles import BUILT_IN, ECE15, EUDC, KMH, built_in
from rig.procedures.strategy import load_strategy
from rig.procedures.vehicle import load_vehicle
from rig.safety.limits import Limits
from rig.sequence import load_sequence, parse_sequence

ROOT = Path(__file__).resolve().parents[1]
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()
_, COMPACT = load_vehicle(ROOT / "configs" / "vehicles" / "compact.yaml")
VEH = dict(COMPACT, grade=0.0, v_vehicle=0.0, a_vehicle=0.0)
J_L = PARAMS.inertia.J_l * PARAMS.driveline.load_ratio ** 2


def _distance(series) -> float:
    t, v = series.times, series.columns["v_vehicle"]
    return sum(0.5 * (v[i] + v[i + 1]) * (t[i + 1] - t[i]) for i in range(len(t) - 1))


# -- cycles ---------------------------------------------------------------------------------
def test_nedc_is_four_ece15_and_the_eudc_as_defined():
    nedc = built_in("NEDC")
    v = nedc.columns["v_vehicle"]
    assert nedc.duration == 1180.0
    assert _distance(nedc) / 1000 == pytest.approx(11.0, abs=0.05)          # 11.013 km
    assert max(v) / KMH == pytest.approx(120.0)
    assert _distance(nedc) / nedc.duration / KMH == pytest.approx(33.6, abs=0.1)
    ece, eudc = built_in("ECE15"), built_in("EUDC")
    assert ece.duration == 195 and eudc.duration == 400
    assert _distance(ece) == pytest.approx(1014.6, abs=1)      # R83: 1.013 km
    assert _distance(eudc) == pytest.approx(6954.6, abs=1)     # R83: 6.955 km
    assert max(eudc.columns["v_vehicle"]) / KMH == 120 and max(v[:4 * 25]) / KMH == 50
    # the regulation's accelerations (m/s^2) appear in the tables
    acc = {round((b[1] - a_end) * KMH / b[0], 2)
           for ops in (ECE15, EUDC) for a_end, b in zip([0] + [o[1] for o in ops], ops)}
    assert {1.04, 0.83, 0.94, 0.62, 0.52, 0.43, 0.24, 0.28, -0.69, -1.04, -1.39} <= acc
    assert set(BUILT_IN) == {"NEDC", "ECE15", "EUDC"}


def test_a_cycle_from_a_csv_file(tmp_path):
    (tmp_path / "c.csv").write_text("time_s,speed_kmh\n0,0\n10,36\n20,36\n30,0\n")
    (tmp_path / "s.yaml").write_text(
        "name: c\ninitial: {r_g: 0.45, T_ms: 0.3}\nsteps:\n  - name: cyc\n    drive_cycle:\n"
        "      cycle: {file: c.csv, columns: {t: time_s, v_vehicle: speed_kmh}, "
        "scale: {v_vehicle: 0.27777777777777778}}\n"
        "      vehicle: compact\n      strategy: economy\n")
    seq = load_sequence(tmp_path / "s.yaml", LIMITS, PARAMS, gains=GAINS)
    setv, prof = seq.steps
    assert setv.kind == "set" and setv.targets["load_mode"] == "road"
    assert setv.targets["drive_mode"] == "driver" and setv.targets["m_vehicle"] == 1290.0
    s = prof.series
    assert prof.kind == "profile" and prof.duration == 30.0 and len(s.times) == 301
    assert s.at(5.0)["v_vehicle"] == pytest.approx(5.0)
    assert s.at(5.0)["a_vehicle"] == pytest.approx(1.0) and s.at(25)["a_vehicle"] == -1.0
    assert s.lines[0] == 2 and s.lines[150] == 3          # samples keep their CSV line
    r = s.columns["r_g"]
    assert r[0] == 0.45 and min(r) >= 0.45 and max(r) <= 2.3 and max(r) > 1.0


@pytest.mark.parametrize("csv, message", [
    ("time_s,speed_kmh\n0,0\n10,-5\n", "c.csv:3: v_vehicle = -1.38889 m/s is negative"),
    ("time_s,speed_kmh\n0,0\n60,150\n80,150\n", "c.csv:2: primary speed omega_p = i_final "
     "v_vehicle / (r_wheel r_g) = 439.739 / 0.977 = 450.092 rad/s exceeds limits.omega_p.soft"),
    ("time_s,speed_kmh\n0,0\n5,0\n5,10\n", "c.csv:4: time 5 s does not increase"),
    ("time_s,speed\n0,0\n", "c.csv:1: columns.v_vehicle: column 'speed_kmh' is not in the "
                            "header (time_s, speed) (did you mean 'speed'?)"),
])
def test_a_bad_cycle_file_is_one_line_naming_the_csv_line(tmp_path, csv, message):
    (tmp_path / "c.csv").write_text(csv)
    (tmp_path / "s.yaml").write_text(
        "name: c\ninitial: {r_g: 0.45, T_ms: 0.3}\nsteps:\n  - name: cyc\n    drive_cycle:\n"
        "      cycle: {file: c.csv, columns: {t: time_s, v_vehicle: speed_kmh}, "
        "scale: {v_vehicle: 0.27777777777777778}}\n"
        "      vehicle: compact\n      strategy: economy\n")
    with pytest.raises(ConfigError) as e:
        load_sequence(tmp_path / "s.yaml", LIMITS, PARAMS, gains=GAINS)
    msg = str(e.value).replace(str(tmp_path) + "/", "")
    assert msg.startswith(message) and "\n" not in msg, msg


@pytest.mark.parametrize("body, message", [
    ("{cycle: NEDX, vehicle: compact, strategy: economy}",
     "x.yaml:4: steps[0] 'c': unknown cycle 'NEDX' (did you mean 'NEDC'?)"),
    ("{cycle: NEDC, vehicle: compakt, strategy: economy}",
     "x.yaml:4: steps[0] 'c': vehicle 'compakt': "),
    ("{cycle: NEDC, vehicle: compact, strategi: economy}",
     "x.yaml:4: steps[0] 'c': unknown key 'strategi' in drive_cycle (did you mean "
     "'strategy'?)"),
    ("{cycle: NEDC, vehicle: compact, strategy: economy, grade: 0.5}",
     "x.yaml:4: steps[0] 'c': grade = 0.5 rad exceeds 0.35 rad"),
])
def test_bad_drive_cycle_step(body, message):
    with pytest.raises(ConfigError) as e:
        parse_sequence("name: t\ninitial: {r_g: 0.45, T_ms: 0.3}\nsteps:\n"
                       f"  - {{name: c, drive_cycle: {body}}}\n", "x.yaml", LIMITS, PARAMS,
                       gains=GAINS)
    assert str(e.value).startswith(message), str(e.value)


def test_vehicle_and_strategy_files_are_checked(tmp_path):
    bad = tmp_path / "v.yaml"
    bad.write_text("name: v\nvehicle:\n  m_vehicle: {value: 1000, unit: kg, source: estimate}\n"
                   "  f0: {value: 100, unit: N, source: estimate}\n"
                   "  f1: {value: 0, unit: N s/m, source: estimate}\n"
                   "  f2: {value: 0.3, unit: N s^2/m^2, source: estimate}\n"
                   "  r_wheel: {value: 300, unit: mm, source: estimate}\n"
                   "  i_final: {value: 3, unit: '1', source: estimate}\n")
    with pytest.raises(ConfigError, match=r"v.yaml:7: vehicle.r_wheel.unit: expected unit 'm', "
                                          r"got 'mm'"):
        load_vehicle(bad)
    s = tmp_path / "s.yaml"
    s.write_text("name: s\nspeeds: [0, 10]\npowers: [0, 1000]\nr_g: [[0.5, 0.5], [0.5, 3.0]]\n")
    with pytest.raises(ConfigError, match=r"s.yaml:4: r_g\[1\]\[1\] = 3 outside the rig's ratio "
                                          r"range limits.r_g 0.45 .. 2.3"):
        load_strategy(s, LIMITS.r_g_min, LIMITS.r_g_max)
    eco = load_strategy(ROOT / "configs" / "strategies" / "economy.yaml", 0.45, 2.3)
    assert eco.ratio(0.0, 1e4) == 0.45 and eco.ratio(35.0, 0.0) == 2.3
    assert eco.ratio(11.25, 1250.0) == pytest.approx(
        0.25 * (1.117 + 0.902 + 1.396 + 1.128), rel=1e-12)          # bilinear in the cell


# -- the controllers, pure ------------------------------------------------------------------
def test_road_force_is_the_coast_down_form():
    v = 20.0
    F = road_force(v, 133.0, 2.0, 0.37, 1290.0, 0.03, 0.1)
    assert F == pytest.approx(133 + 2 * 20 + 0.37 * 400 + 1290 * 9.80665 * math.sin(0.03))
    assert road_force(0.0, 133.0, 0, 0.37, 1290, 0, 0.1) == 0.0          # no push at rest
    assert road_force(-1.0, 133.0, 0, 0.37, 1290, 0, 0.1) == pytest.approx(-133 - 0.37)


class LoadSide:
    """The rig's load side as a rigid body J_L at the secondary shaft, the load torque
    applied with the inverter's 5 ms frame and 3 ms lag, the torque seen by a 100 Hz
    sensor: what RoadLoad runs against on the rig, without the plant."""

    def __init__(self, dt=1e-3):
        self.dt, self.w, self.T_applied, self.T_seen = dt, 0.0, 0.0, 0.0
        self.queue = [0.0] * 5

    def step(self, k, T_s, T_load_cmd):
        if k % 10 == 0:
            self.T_seen = T_s                              # TORQUE frame, 100 Hz
        if k % 5 == 0:
            self.queue = self.queue[1:] + [T_load_cmd]     # INV_CMD, 200 Hz
        self.T_applied += (self.queue[0] - self.T_applied) * (1 - math.exp(-self.dt / 0.003))
        self.w += (T_s - self.T_applied) / J_L * self.dt


def test_the_emulated_inertia_is_the_vehicles_without_differentiating_speed():
    """A torque step from the transmission accelerates the load side as the 1290 kg car:
    J_V = m (r_wheel / i_final)^2 = 9.4 kg m^2 at the secondary shaft, 38 times J_L."""
    dt = 1e-3
    road = RoadLoad(J_L, GAINS.road_load, 250.0, dt)
    sp = dict(VEH, f0=0.0, f2=0.0)                     # inertia alone
    side = LoadSide(dt)
    road.reset(0.0, 0.0, 0.0, 0.0, dict(VEH))
    T_s = 100.0
    for k in range(3000):
        T = road.update(side.w, side.w, side.T_seen, sp)
        side.step(k, T_s, T)
    J_V = sp["m_vehicle"] * (sp["r_wheel"] / sp["i_final"]) ** 2
    assert J_V / J_L > 30
    w_vehicle = T_s / J_V * 3.0
    assert side.w == pytest.approx(w_vehicle, rel=0.02)        # 31.9 rad/s after 3 s
    assert road.v * sp["i_final"] / sp["r_wheel"] == pytest.approx(w_vehicle, rel=1e-3)
    # without the load motor the same torque would spin J_L up 38 times faster
    assert T_s / J_L * 3.0 > 30 * w_vehicle


def test_the_virtual_vehicle_coasts_down_and_sticks_at_standstill():
    dt = 1e-3
    road = RoadLoad(J_L, GAINS.road_load, 250.0, dt)
    sp = dict(VEH)
    w0 = 20.0 * sp["i_final"] / sp["r_wheel"]             # 20 m/s
    road.reset(w0, w0, 0.0, 0.0, sp)
    v, t = 20.0, 0.0
    for _ in range(200000):                                # coast-down, no drive torque
        road.update(road.v * sp["i_final"] / sp["r_wheel"], road.v * sp["i_final"] /
                    sp["r_wheel"], 0.0, sp)
        if v > 0:                                          # the analytic coast-down, Euler
            v = max(0.0, v - (sp["f0"] + sp["f2"] * v * v) / sp["m_vehicle"] * dt)
        t += dt
        if road.stopped:
            break
    m, f0, f2 = sp["m_vehicle"], sp["f0"], sp["f2"]
    t_stop = m / math.sqrt(f0 * f2) * math.atan(20.0 * math.sqrt(f2 / f0))
    assert t == pytest.approx(t_stop, rel=2e-3) and road.v == 0.0     # 149 s from 72 km/h
    # a drive force under the rolling resistance does not move a standing vehicle ...
    for _ in range(1000):
        road.update(0.0, 0.0, 0.9 * f0 * sp["r_wheel"] / sp["i_final"], sp)
    assert road.v == 0.0 and road.stopped
    # ... nor one that the brake holds; over the resistance it moves off
    for _ in range(1000):
        road.update(0.0, 0.0, 3 * f0 * sp["r_wheel"] / sp["i_final"], sp, F_brake=5 * f0)
    assert road.v == 0.0
    road.update(0.0, 0.0, 3 * f0 * sp["r_wheel"] / sp["i_final"], sp)
    assert road.v == pytest.approx(2 * f0 / m * dt) and not road.stopped


def test_the_driver_feeds_forward_the_cycle_and_brakes_at_the_wheels():
    dt = 1e-3
    drv = Driver(GAINS.driver, 267.0, GAINS.road_load.v_eps, dt)
    sp = dict(VEH, v_vehicle=10.0, a_vehicle=0.0)
    w_s = 10.0 * sp["i_final"] / sp["r_wheel"]
    F_road = road_force(10.0, sp["f0"], 0, sp["f2"], 1290.0, 0.0, 0.1)
    T_cruise = 0.8 * F_road * sp["r_wheel"] / (sp["i_final"] * 0.95)
    drv.reset(T_cruise, w_s, 0.8, sp)          # bumpless: it continues from T_d applied
    assert drv.update(w_s, 0.8, sp) == (pytest.approx(T_cruise), 0.0)
    sp.update(a_vehicle=1.0)                   # the cycle accelerates: m a fed forward
    for _ in range(200):
        T_d, F_b = drv.update(w_s, 0.8, sp)
    assert drv.F == pytest.approx(F_road + 1290.0) and F_b == 0.0
    assert T_d == pytest.approx(0.8 * drv.F * sp["r_wheel"] / (sp["i_final"] * 0.95))
    sp.update(a_vehicle=-1.0)                               # decelerating: the brake
    for _ in range(200):
        T_d, F_b = drv.update(w_s, 0.8, sp)
    assert T_d == 0.0 and F_b == pytest.approx(1290.0 - road_force(10.0, sp["f0"], 0,
                                                                   sp["f2"], 1290, 0, 0.1))
    sp.update(v_vehicle=0.0, a_vehicle=0.0)                 # standing: the foot on the brake
    T_d, F_b = drv.update(0.0, 0.45, sp)
    assert T_d == 0.0 and F_b == GAINS.driver.F_hold and drv.pid.i == 0.0


# -- closed loop on the simulated rig -------------------------------------------------------
SHORT_OPS = ((2, 0),) + ECE15[1:5] + ((3, 0),) + ECE15[6:12] + ((3, 0),) + ECE15[13:24] \
    + ((2, 0),) + EUDC[1:8] + ((10, 70), (8, 50), (10, 0), (2, 0))


def _cycle_csv(path: Path, ops) -> None:
    t, v, lines = 0.0, 0.0, ["time_s,speed_kmh", "0,0"]
    for duration, speed in ops:
        t += duration
        lines.append(f"{t:g},{speed:g}")
    path.write_text("\n".join(lines) + "\n")


def _run_cycle(tmp_path: Path, cycle: str) -> tuple[dict, Path]:
    seq = tmp_path / "cycle.yaml"
    seq.write_text(f"""name: cycle
initial: {{r_g: 0.45, shift_rate: 0.005, T_ms: 0}}
abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
steps:
  - name: at LOW ratio
    wait: {{until: "r_g > 0.43 and r_g < 0.47", timeout: 0.5}}
  - {{name: clamp, ramp: {{T_ms: 0.3, duration: 0.3}}}}
  - {{name: settle, hold: 0.5}}
  - name: cycle
    drive_cycle: {{cycle: {cycle}, vehicle: compact, strategy: economy}}
""")
    log = tmp_path / "cycle.mcap"
    assert main(["run", str(seq), "--fast", "--quiet", "--log", str(log)]) == 0
    from rig.procedures.analysis import analyze
    res = analyze(log, tmp_path / "an")
    return {r["quantity"]: r["value"] for r in res["cycle"]}, tmp_path / "an"


@pytest.mark.slow
def test_a_shortened_cycle_with_road_load_on_the_simulated_rig(tmp_path):
    """ECE-15 (idles cut to 2-3 s) then the EUDC's climb to 70 km/h and back to rest, as
    a CSV cycle: it completes without a fault, the speed is tracked to RMS < 1 km/h, and
    `rig analyze` writes the cycle table and its plots."""
    _cycle_csv(tmp_path / "short.csv", SHORT_OPS)
    cyc, out = _run_cycle(tmp_path, "{file: short.csv, columns: {t: time_s, v_vehicle: "
                                    "speed_kmh}, scale: {v_vehicle: 0.27777777777777778}}")
    assert cyc["duration"] == pytest.approx(sum(d for d, _ in SHORT_OPS), abs=0.01)
    assert cyc["tracking_rms"] < 1.0 and cyc["tracking_max"] < 5.0
    assert cyc["distance"] == pytest.approx(cyc["distance_ref"], rel=0.01)
    assert cyc["v_max"] == pytest.approx(70, abs=2)
    assert 0.8 < cyc["efficiency_mean"] < 1.0
    assert cyc["E_out_traction"] < cyc["E_in_traction"]
    assert cyc["slip_max_abs"] < 0.04
    assert cyc["time_standstill"] > 10 and cyc["time_accelerate"] > 40
    for f in ("cycle.csv", "cycle.parquet", "cycle_clamping.csv", "cycle_tracking.png",
              "cycle_clamping.png"):
        assert (out / f).stat().st_size > 0


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("RIG_FULL_CYCLES"),
                    reason="the full NEDC is 1180 s of rig time (2.5-5 min): RIG_FULL_CYCLES=1")
def test_the_full_nedc_with_road_load_on_the_simulated_rig(tmp_path):
    cyc, _ = _run_cycle(tmp_path, "NEDC")
    assert cyc["duration"] == pytest.approx(1180.0, abs=0.01)
    assert cyc["tracking_rms"] < 1.0
    assert cyc["distance"] == pytest.approx(11.0, abs=0.1)


def test_the_shipped_nedc_sequence_loads_within_the_limits():
    seq = load_sequence(ROOT / "configs" / "sequences" / "nedc_compact.yaml", LIMITS, PARAMS,
                        gains=GAINS)
    prof = seq.steps[-1]
    assert prof.kind == "profile" and prof.duration == 1180.0
    assert seq.steps[-2].targets["i_final"] == 3.6 and seq.steps[-2].targets["f2"] == 0.37
    w_s = max(prof.series.columns["v_vehicle"]) * 3.6 / 0.307
    assert w_s == pytest.approx(390.9, abs=0.1) and w_s < LIMITS.bands["omega_s"].soft


def test_mode_changes_are_bumpless_in_the_composite():
    """speed -> driver and torque -> road and back: each loop taking over starts from the
    torque the one before it commanded (controllers/rig_controllers.py)."""
    from controllers.rig_controllers import RigControllers
    from support.controllers import setpoints, still_meas
    rc = RigControllers(GAINS, PARAMS, 1e-3)
    m = still_meas(r_g=0.5, omega_p=100.0, T_ms=0.3, T_d_act=30.0, T_l_act=-40.0,
                   omega_l=47.0, T_ds=4 * 38.0)   # the load motor 3 rad/s behind the shaft
    rc.reset(m)
    sp = setpoints(r_g=rc.est.r_g, omega_p=100.0, T_load=40.0, T_ms=0.3, **VEH)
    sp.update(load_mode="torque", drive_mode="speed",
              v_vehicle=m["omega_s"] * VEH["r_wheel"] / VEH["i_final"])
    last = rc.step(m, sp)
    for modes in ({"drive_mode": "driver"}, {"load_mode": "road"},
                  {"drive_mode": "speed"}, {"load_mode": "torque"}):
        sp.update(modes)
        cmd = rc.step(m, sp)
        assert cmd["T_d"] == pytest.approx(last["T_d"], abs=GAINS.speed.T_d_rate * 1e-3 + 1e-6)
        # (entering road mode the virtual vehicle starts to accelerate under the 38 N m:
        # J_L domega_v/dt = 0.7 N m of it in the first cycle)
        assert cmd["T_l"] == pytest.approx(last["T_l"], abs=1.0), modes
        last = cmd


def test_the_ratio_of_best_efficiency_from_a_map_table(tmp_path):
    """A map's windows.csv as the strategy: the ratio whose measured efficiency at the
    demand (omega_p = omega_s / r_g, T_in = P / omega_p) is highest; flagged rows unused."""
    from rig.procedures.strategy import load_best_efficiency
    rows = ["name,r_g_set,omega_p_set,T_in,efficiency,valid"]
    for r, base in ((0.6, 0.90), (1.2, 0.93)):
        for w in (100, 200):
            for T in (10, 50):
                eta = base + (0.05 if (r == 0.6 and T == 50) else 0.0)
                rows.append(f"p,{r},{w},{T},{eta},True")
    rows.append("q,1.2,150,30,0.99,False")                 # flagged: not used
    f = tmp_path / "windows.csv"
    f.write_text("\n".join(rows) + "\n")
    best = load_best_efficiency(f, 0.45, 2.3)
    assert best.ratios == (0.6, 1.2)
    # omega_s 90: at 0.6 -> omega_p 150, at 1.2 -> 75 (outside the 1.2 points: 0.6 wins)
    assert best.ratio(10.0, 150 * 45.0, 90.0) == 0.6
    # omega_s 180: 0.6 -> 300 rad/s (outside), 1.2 -> 150 rad/s inside: 1.2
    assert best.ratio(10.0, 150 * 20.0, 180.0) == 1.2
    # both inside (omega_s 120: 200 and 100 rad/s): 0.6 at high torque is the better one
    assert best.ratio(10.0, 200 * 48.0, 120.0) == 0.6
    assert best.ratio(10.0, 100 * 12.0, 120.0) == 1.2
    assert best.ratio(0.0, 0.0, 0.0) in (0.6, 1.2)          # standstill: the nearest point
    f.write_text("name,r_g_set,omega_p_set,T_in,efficiency,valid\np,0.6,100,10,0.9,False\n")
    with pytest.raises(ConfigError, match="windows.csv: no valid map point"):
        load_best_efficiency(f, 0.45, 2.3)
    f.write_text("name,r_g,omega_p\n")
    with pytest.raises(ConfigError, match="windows.csv:1: not a map table: no column 'r_g_set'"):
        load_best_efficiency(f, 0.45, 2.3)
