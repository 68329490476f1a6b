"""Efficiency maps: the grid -> sequence generator (order, belt capacity, limits, refusals)
and the 3 x 3 x 3 map on the simulated rig in lockstep, reduced by `rig analyze --map`:
every point steady and recorded; the efficiency of each point equals one computed here
from the raw CAN frames of the log (cantools on the attached DBC); the plant's truth
conserves energy to 1 % with the losses the model accounts for. Also the flags of windows
that were not steady, cut short or faulted. About 80 s of rig time (15-25 s here)."""
import csv
import math
from pathlib import Path

import cantools
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from controllers.gains import load_gains
from plant import traction
from plant.config import ConfigError, Section
from plant.friction import steady_force
from plant.kinematics import Q_NAMES, Kinematics
from plant.linear import assemble
from plant.params import load_params
from rig.cli import main
from rig.log import read_attachments, read_log
from rig.procedures.analysis import read_columns, windows
from rig.procedures.map import capacity, generate, load_map
from rig.safety.limits import Limits
from rig.sequence import parse_sequence

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "configs" / "maps" / "efficiency_3x3x3.yaml"
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()
KIN = Kinematics(PARAMS)


# -- the generator ----------------------------------------------------------------------------
def test_the_3x3x3_grid_becomes_27_points_in_serpentine_order():
    spec = load_map(MAP, GAINS)
    text, points = generate(spec, LIMITS, PARAMS, GAINS)
    assert len(points) == 27 and not spec.notes
    assert {(p.r_g, p.omega_p, p.T_load) for p in points} == {
        (r, w, T) for r in (0.6, 1.0, 1.6) for w in (100, 150, 200) for T in (20, 40, 60)}
    # each ratio once (two shifts, at the speed the ratio before ended on, each block from
    # the lowest load); within a ratio consecutive points differ in one coordinate
    assert [p.r_g for p in points] == [0.6] * 9 + [1.0] * 9 + [1.6] * 9
    for a, b in zip(points, points[1:]):
        if a.r_g == b.r_g:
            assert (a.omega_p != b.omega_p) + (a.T_load != b.T_load) == 1
        else:
            assert a.omega_p == b.omega_p and b.T_load == 20.0
    seq = parse_sequence(text, "map.yaml", LIMITS, PARAMS, gains=GAINS)
    kinds = [s.kind for s in seq.steps]
    assert kinds.count("record") == kinds.count("steady") == 27 and kinds.count("shift") == 2
    for i, s in enumerate(seq.steps):
        if s.kind == "shift":            # shifting at the lowest load of the map
            assert s.start["T_load"] == 20.0
        if s.kind == "steady":
            assert s.on_timeout == "continue" and seq.steps[i + 1].kind == "record"
            assert s.steady == (("omega_p", 1.0), ("T_in", 2.0)) and s.duration == 1.0
    assert [s.record for s in seq.steps if s.kind == "record"] == [p.name for p in points]


def test_belt_capacity_is_eq_16_at_the_clamping_force_and_points_over_it_are_skipped(tmp_path):
    for r in (0.6, 1.0, 1.6):
        R_s = KIN.radii_for_ratio(r)[1]
        F_s = KIN.clamp_gain * 0.3
        eq16 = 2 * traction.mu_peak(r, PARAMS.traction) * F_s * R_s / math.cos(
            PARAMS.geometry.beta)
        assert capacity(r, 0.3, KIN, PARAMS) == pytest.approx(eq16, rel=1e-12)
    assert 120 < capacity(1.6, 0.3, KIN, PARAMS) < 140 < capacity(0.6, 0.3, KIN, PARAMS)
    f = tmp_path / "m.yaml"
    f.write_text("name: m\nratios: [0.6, 1.6]\nspeeds: [100, 300]\nT_load: [20, 120]\n"
                 "T_ms: 0.3\n")
    spec = load_map(f, GAINS)
    _, points = generate(spec, LIMITS, PARAMS, GAINS)
    kept = {(p.r_g, p.omega_p, p.T_load) for p in points}
    assert (0.6, 100.0, 120.0) in kept and (1.6, 100.0, 120.0) not in kept
    assert (1.6, 300.0, 20.0) not in kept           # omega_s = 480 rad/s over the limit
    notes = "\n".join(spec.notes)
    assert "skipped r_g 1.6, omega_p 100 rad/s, T_load 120 N m: T_load 120 N m over the " \
           "belt's capacity" in notes and "(eq 16)" in notes
    assert "skipped r_g 1.6, omega_p 300 rad/s, T_load 20 N m: omega_s = r_g omega_p = " \
           "1.6 x 300 = 480 rad/s exceeds limits.omega_s.soft = 450 rad/s" in notes


def test_a_shift_happens_at_a_speed_both_ratios_allow(tmp_path):
    """The block before ends at 226 rad/s, which r_g 2 does not allow (omega_s 452 rad/s):
    the speed goes to the next point's before the shift (found by the fuzz test below)."""
    f = tmp_path / "m.yaml"
    f.write_text("name: m\nratios: [1.0, 2.0]\nspeeds: [1, 226]\nT_load: [1]\n")
    text, points = generate(load_map(f, GAINS), LIMITS, PARAMS, GAINS)
    assert [(p.r_g, p.omega_p) for p in points] == [(1.0, 1.0), (1.0, 226.0), (2.0, 1.0)]
    seq = parse_sequence(text, "g.yaml", LIMITS, PARAMS, gains=GAINS)
    shift = next(i for i, s in enumerate(seq.steps) if s.kind == "shift")
    assert seq.steps[shift - 1].targets == {"omega_p": 1.0}
    assert seq.steps[shift].start["omega_p"] == 1.0


def test_clamping_by_safety_factor_sets_T_ms_per_point(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text("name: m\nratios: [1.0]\nspeeds: [100]\nT_in: [20, 60]\n"
                 "T_ms: {safety_factor: 1.5, min: 0.05}\n")
    _, points = generate(load_map(f, GAINS), LIMITS, PARAMS, GAINS)
    for p in points:
        assert capacity(1.0, p.T_ms, KIN, PARAMS) == pytest.approx(1.5 * p.T_load, rel=1e-3)
    assert [p.T_load for p in points] == [20.0, 60.0]   # T_in at r_g 1


@pytest.mark.parametrize("text, message", [
    ("name: m\nratios: [0.6]\nspeeds: [100]\nT_load: [500]\n",
     "m.yaml: T_load: every point of the grid (1 ratios x 1 speeds x 1 loads) is outside "
     "the limits; first: skipped r_g 0.6, omega_p 100 rad/s, T_load 500 N m: T_load 500 N m "
     "over the belt's capacity"),
    ("name: m\nratios: [0.6]\nspeedz: [100]\nT_load: [20]\n",
     "m.yaml:3: speedz: unknown key 'speedz' (did you mean 'speeds'?)"),
    ("name: m\nratios: [0.6]\nspeeds: [100]\n",
     "m.yaml:1: a map needs its torques as 'T_load' (at the secondary shaft) or 'T_in'"),
    ("name: m\nratios: [0.6, x]\nspeeds: [100]\nT_load: [20]\n",
     "m.yaml:2: ratios[1]: expected a number, got 'x'"),
    ("name: m\nratios: [0.6]\nspeeds: [100]\nT_load: [20]\nsettle: 5\ntimeout: 2\n",
     "m.yaml:6: timeout: must be at least settle (5 s)"),
])
def test_a_bad_map_is_one_line_and_exit_2_before_any_frame(tmp_path, capsys, text, message):
    f = tmp_path / "m.yaml"
    f.write_text(text)
    log = tmp_path / "run.mcap"
    assert main(["map", str(f), "--fast", "--quiet", "--log", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.replace(str(tmp_path) + "/", "").startswith("rig map: " + message), err
    assert "\n" not in err and not log.exists()
    assert not (tmp_path / "run.sequence.yaml").exists()


KEYS = ["name", "ratios", "speeds", "T_load", "T_in", "T_ms", "margin", "settle", "record",
        "steady", "timeout", "shift_rate", "speed_rate", "load_rate", "safety_factor", "min",
        "omega_p", "T_in", "x"]
LEAF = st.one_of(st.none(), st.booleans(), st.integers(-5, 400), st.floats(-10, 400),
                 st.sampled_from(["m", "", "0.3", "nan"]))
DOC = st.recursive(LEAF, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS), inner, max_size=6)),
    max_leaves=30)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(st.one_of(DOC, st.fixed_dictionaries(
    {"name": st.just("m"), "ratios": st.lists(st.floats(0.3, 2.5), min_size=1, max_size=3),
     "speeds": st.lists(st.floats(1, 600), min_size=1, max_size=3),
     "T_load": st.lists(st.floats(1, 300), min_size=1, max_size=3)},
    optional={"T_ms": st.one_of(st.floats(0.01, 1.0), st.fixed_dictionaries(
        {"safety_factor": st.floats(1, 3)})), "margin": st.floats(0.5, 3)})))
def test_random_map_documents_give_a_loadable_sequence_or_one_line(tmp_path, doc):
    f = tmp_path / "r.yaml"
    f.write_text(yaml.safe_dump(doc, sort_keys=False))
    try:
        text, points = generate(load_map(f, GAINS), LIMITS, PARAMS, GAINS)
    except ConfigError as e:
        assert str(e).startswith(str(f)) and "\n" not in str(e)
    else:
        seq = parse_sequence(text, "g.yaml", LIMITS, PARAMS, gains=GAINS)
        assert sum(s.kind == "record" for s in seq.steps) == len(points) > 0


def test_rig_map_print_writes_the_sequence_only(tmp_path, capsys):
    assert main(["map", str(MAP), "--print"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# generated by rig map from") and out.count("record:") == 27
    assert not list(tmp_path.iterdir())


# -- the map on the simulated rig -------------------------------------------------------------
@pytest.fixture(scope="module")
def mapped(tmp_path_factory):
    d = tmp_path_factory.mktemp("map")
    log = d / "map.mcap"
    assert main(["map", str(MAP), "--fast", "--quiet", "--log", str(log)]) == 0
    assert (d / "map.sequence.yaml").is_file()
    assert main(["analyze", str(log), "--map", "-o", str(d / "an")]) == 0
    with open(d / "an" / "windows.csv") as f:
        rows = list(csv.DictReader(f))
    return log, d / "an", rows


@pytest.mark.slow
def test_every_point_is_steady_and_recorded(mapped):
    log, out, rows = mapped
    assert len(rows) == 27
    for r in rows:
        assert r["valid"] == "True" and r["steady"] == "True" and not r["flags"], r
        assert float(r["duration"]) == 1.0 and int(r["samples"]) == 1000
        assert float(r["r_g"]) == pytest.approx(float(r["r_g_set"]), abs=0.005)
        assert float(r["omega_p"]) == pytest.approx(float(r["omega_p_set"]), abs=0.1)
        assert 0.8 < float(r["efficiency"]) < 1.0
        assert r["P_el_mp"] == r["P_el_ms"] == ""     # the amplifiers report no current
    import pyarrow.parquet as pq
    table = pq.read_table(out / "windows.parquet")
    assert table.num_rows == 27 and "efficiency" in table.column_names
    assert table.column("efficiency").to_pylist() == pytest.approx(
        [float(r["efficiency"]) for r in rows], rel=1e-15)
    for name in ("map_efficiency.png", "map_actuation.png"):
        assert (out / name).stat().st_size > 10000


@pytest.mark.slow
def test_efficiency_equals_a_computation_from_the_raw_frames(mapped):
    """From /can/rx alone: TORQUE (T_in, T_ds after the 4:1 final drive) and SHAFT_SPEED
    decoded with cantools, each held to the rig's cycle, windows from /rig/events."""
    log, _, rows = mapped
    db = cantools.database.load_string(read_attachments(log)["empact.dbc"].text,
                                       database_format="dbc")
    tq, spd = db.get_message_by_name("TORQUE"), db.get_message_by_name("SHAFT_SPEED")
    t, kind, a, b = [], [], [], []
    for _, t_ns, m in read_log(log, topics=["/can/rx"]):
        if m["arbitration_id"] in (tq.frame_id, spd.frame_id):
            frame = tq if m["arbitration_id"] == tq.frame_id else spd
            d = frame.decode(bytes.fromhex(m["data"]))
            t.append(t_ns)
            kind.append(frame is tq)
            a.append(d["T_in"] if frame is tq else d["omega_p"])
            b.append(d["T_ds"] if frame is tq else d["omega_s"])
    t, kind, a, b = map(np.asarray, (t, kind, a, b))
    tq_i, sp_i = np.flatnonzero(kind), np.flatnonzero(~kind)
    ev = read_columns(log, ("/rig/events",))["/rig/events"]
    i_fd = 4.0
    for w, r in zip(windows(ev), rows):
        assert w.name == r["name"]
        cycles = np.unique(t[sp_i][(t[sp_i] >= w.t0_ns) & (t[sp_i] < w.t1_ns)])
        last_tq = tq_i[np.searchsorted(t[tq_i], cycles, side="right") - 1]
        last_sp = sp_i[np.searchsorted(t[sp_i], cycles, side="right") - 1]
        T_in, T_ds, w_p, w_s = a[last_tq], b[last_tq], a[last_sp], b[last_sp]
        eta = np.mean(T_ds * w_s / i_fd) / np.mean(T_in * w_p)
        # one step of each sensor's resolution (DBC: 0.01, 0.05 N m; 0.02 rad/s)
        tol = eta * (0.01 / T_in.mean() + 0.05 / T_ds.mean() + 0.02 / w_p.mean()
                     + 0.02 / w_s.mean())
        assert abs(eta - float(r["efficiency"])) <= tol, (w.name, eta, r["efficiency"])


def _truth_balance(log):
    """Per window from /plant/truth: P_in = converter torque x omega_p, P_out = driveshaft
    torque x omega_s / i_fd (springs and dampers of plant/linear.py on the logged q, qd),
    and the losses the model accounts for: belt slip (W_slip), viscous (D_a on the
    transmission's own coordinates), LuGre bearing friction (steady sliding)."""
    cols = read_columns(log, ("/plant/truth", "/rig/events"))
    tr = cols["/plant/truth"]
    lin = assemble(PARAMS, 1.0, KIN)
    q = np.stack([tr["q_" + n] for n in Q_NAMES], axis=1)
    qd = np.stack([tr["qd_" + n] for n in Q_NAMES], axis=1)

    def spring(name):
        k, g = lin.springs[name]
        c, _ = lin.dampers[name]
        return k * (q @ g) + c * (qd @ g)
    i_fd = PARAMS.driveline.final_drive_ratio
    P_in = spring("converter") * tr["qd_theta_p"]
    P_out = spring("driveshaft") * tr["qd_theta_s"] / i_fd
    outside = {"converter", "driveshaft", "visc_d", "visc_l", "belt"}
    P_visc = sum(c * (qd @ g) ** 2 for n, (c, g) in lin.dampers.items() if n not in outside)
    rows = {"bearings_p": "shaft_p", "bearings_s": "shaft_s"}
    P_fric = sum(np.array([steady_force(v, e) * v for v in qd @ KIN.rows[rows[e.name]]])
                 for e in PARAMS.friction.elements if e.name in rows)
    out = []
    for w in windows(cols["/rig/events"]):
        m = (tr["t_ns"] >= w.t0_ns) & (tr["t_ns"] < w.t1_ns)
        i = np.flatnonzero(m)
        span = (tr["t_ns"][i[-1]] - tr["t_ns"][i[0]]) * 1e-9
        P_slip = (tr["W_slip"][i[-1]] - tr["W_slip"][i[0]]) / span
        out.append((w.name, P_in[m].mean(), P_out[m].mean(), P_slip, P_visc[m].mean(),
                    P_fric[m].mean()))
    return out


@pytest.mark.slow
def test_energy_is_conserved_in_the_plant_truth(mapped):
    log, _, _ = mapped
    worst_fric = 0.0
    for name, P_in, P_out, P_slip, P_visc, P_fric in _truth_balance(log):
        residual = P_in - P_out - P_slip - P_visc - P_fric
        assert abs(residual) < 0.01 * P_in, (name, residual / P_in)
        # the losses matter: leaving the viscous ones out breaks the 1 % at every point,
        # the bearing friction alone at some (the check can fail)
        assert abs(residual + P_visc) > 0.01 * P_in, name
        worst_fric = max(worst_fric, P_fric / P_in)
    assert worst_fric > 0.01


@pytest.mark.slow
def test_windows_not_steady_cut_short_or_faulted_are_flagged(tmp_path, capsys):
    seq = tmp_path / "w.yaml"
    seq.write_text("""name: w
initial: {r_g: 0.5, T_ms: 0}
steps:
  - {name: at ratio, wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}}
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.3}}
  - {name: spin, ramp: {omega_p: 50, rate: 50}}
  - {name: s1, steady: {until: {T_in: 0.001}, for: 0.2, timeout: 0.4, on_timeout: continue}}
  - {name: W1, record: {name: W1, duration: 0.4}}
  - {name: s2, steady: {until: {omega_p: 2.0}, for: 0.2, timeout: 2, on_timeout: continue}}
  - {name: W2, record: {name: W2, duration: 3.0}}
""")
    log = tmp_path / "w.mcap"
    assert main(["run", str(seq), "--fast", "--quiet", "--log", str(log),
                 "--inject", "estop_button@3.0"]) == 1
    capsys.readouterr()
    assert main(["analyze", str(log), "-o", str(tmp_path / "an")]) == 1
    out = capsys.readouterr().out
    with open(tmp_path / "an" / "windows.csv") as f:
        w1, w2 = list(csv.DictReader(f))
    assert w1["valid"] == "False" and w1["steady"] == "False"
    assert w1["flags"] == "not steady (its steady step timed out)"
    assert w2["valid"] == "False" and w2["steady"] == "True"
    assert w2["flags"].startswith("cut short (no end: the run ended inside the window); "
                                  "fault: ") and "e-stop" in w2["flags"]
    assert "2 windows (2 flagged)" in out
