"""Sequence files: the shipped ones load, bad ones are refused with FILE:LINE: STEP: message.

Also the load-time limit check against configs/rig.yaml and `rig check`.
"""
from dataclasses import replace
from pathlib import Path

import pytest
from scipy.integrate import quad

from controllers.gains import load_gains
from plant.config import ConfigError, Section
from plant.kinematics import Kinematics
from plant.params import load_params
from rig.cli import main
from rig.safety.limits import Limits
from rig.sequence import parse_sequence, load_sequence

ROOT = Path(__file__).resolve().parents[1]
SEQ_DIR = ROOT / "configs" / "sequences"
SHIPPED = ("paper_validation", "smoke", "ratio_sweep", "load_steps")
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()


def parse(text: str, limits=LIMITS):
    return parse_sequence(text, "x.yaml", limits, PARAMS, gains=GAINS)


def refused(text: str, limits=LIMITS) -> str:
    with pytest.raises(ConfigError) as e:
        parse(text, limits)
    return str(e.value)


HEAD = "name: t\ndescription: a test\n"


# -- the shipped sequences ------------------------------------------------------------------
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_sequences_load(name):
    seq = load_sequence(SEQ_DIR / f"{name}.yaml", LIMITS, PARAMS, gains=GAINS)
    assert seq.name == name and seq.description and seq.aborts
    assert seq.steps and seq.total > 0
    check, first, last = seq.steps[0], seq.steps[1], seq.steps[-1]
    # the rig must stand at the starting ratio (no shifting at standstill) ...
    assert check.kind == "wait" and check.until.names == ("r_g",)
    assert check.until({"r_g": seq.initial["r_g"]}, {}) and not check.until({"r_g": 1.0}, {})
    # ... then from standstill: clamping before any torque or speed, released at standstill
    assert first.start["omega_p"] == 0 and first.start["T_load"] == 0
    assert list(first.targets) == ["T_ms"] and first.targets["T_ms"] > 0
    assert last.end["omega_p"] == 0 and last.end["T_load"] == 0
    for s in seq.steps:
        if s.end["T_load"] != 0 or s.end["omega_p"] != 0:
            assert s.start["T_ms"] >= 0.2 and s.end["T_ms"] >= 0.2, s.name


def test_paper_validation_follows_section_5_2():
    seq = load_sequence(SEQ_DIR / "paper_validation.yaml", LIMITS, PARAMS, gains=GAINS)
    shifts = [s for s in seq.steps if s.kind == "shift"]
    assert [(s.start["r_g"], s.targets["r_g"]) for s in shifts] == [(0.5, 2.0), (2.0, 0.5)]
    up = shifts[0]
    # the paper's operating point when the shift starts
    assert (up.start["omega_p"], up.start["T_load"], up.start["T_ms"]) == (150, 20, 0.2)
    assert up.targets["shift_rate"] == 0.002
    # shift time = stroke of the primary sheave / 2 mm/s, the stroke as dx_p/dr_g integrated
    stroke, _ = quad(Kinematics(PARAMS).dx_p_dr, 0.5, 2.0)
    assert up.duration == pytest.approx(stroke / 0.002, rel=1e-6)
    assert 6.5 < up.duration < 7.5            # 14.1 mm at 2 mm/s
    assert up.timeout > up.duration
    # then T_ms 0.4 before the load goes to 90 N m; back to 0.5 before 200 N m
    order = [(s.kind, dict(s.targets)) for s in seq.steps]
    i_ms = next(i for i, (_, t) in enumerate(order) if t.get("T_ms") == 0.4)
    i_90 = next(i for i, (_, t) in enumerate(order) if t.get("T_load") == 90)
    i_down = seq.steps.index(shifts[1])
    i_200 = next(i for i, (_, t) in enumerate(order) if t.get("T_load") == 200)
    assert up.index < i_ms < i_90 < i_down < i_200
    assert seq.steps[i_200].start["r_g"] == 0.5
    assert 45 < seq.total < 50 and seq.longest < 75     # nominal 48.1 s, at most 72.5 s


def test_smoke_is_at_most_15_s():
    seq = load_sequence(SEQ_DIR / "smoke.yaml", LIMITS, PARAMS, gains=GAINS)
    assert seq.longest <= 15.0 and seq.total <= 15.0
    assert any(s.kind == "shift" for s in seq.steps)
    assert any(s.kind == "set" and "T_load" in s.targets for s in seq.steps)


def test_repeat_is_unrolled_with_names():
    seq = load_sequence(SEQ_DIR / "ratio_sweep.yaml", LIMITS, PARAMS, gains=GAINS)
    names = [s.name for s in seq.steps]
    assert "sweep 1/2: to 2.2" in names and "sweep 2/2: to 2.2" in names
    assert len([s for s in seq.steps if s.kind == "shift"]) == 8
    assert [s.index for s in seq.steps] == list(range(len(seq.steps)))


# -- the format -----------------------------------------------------------------------------
def test_step_kinds_and_durations():
    seq = parse(HEAD + """initial: {T_ms: 0.2}
abort:
  - {when: "abs(nu) > 0.05 and omega_p > 20", reason: slip}
steps:
  - {name: a, set: {clamp_mode: open_loop, T_load: 0}}
  - {name: b, ramp: {omega_p: 100, rate: 50}}
  - {name: c, ramp: {T_load: 10, T_ms: 0.3, duration: 2}}
  - {name: d, hold: 1.5}
  - {name: e, hold: {duration: 0.5}}
  - {name: f, wait: {until: "omega_p > 99", timeout: 3, on_timeout: continue}}
  - {shift: {r_g: 1.0}}
  - {name: h, repeat: {count: 3, steps: [{hold: 1}, {name: i, set: {T_load: 5}}]}}
""")
    kinds = [s.kind for s in seq.steps]
    assert kinds == ["set", "ramp", "ramp", "hold", "hold", "wait", "shift"] + ["hold", "set"] * 3
    assert [s.duration for s in seq.steps[1:5]] == [2.0, 2.0, 1.5, 0.5]
    assert seq.steps[5].on_timeout == "continue" and seq.steps[5].nominal == 0
    g = seq.steps[6]
    assert g.targets == {"r_g": 1.0, "shift_rate": 0.002}     # the current shift_rate
    assert g.name == "shift to 1"
    assert seq.steps[7].name == "h 1/3: hold" and seq.steps[8].name == "h 1/3: i"
    assert seq.initial["T_ms"] == 0.2 and seq.initial["r_g"] == 0.5
    assert seq.total == pytest.approx(2 + 2 + 1.5 + 0.5 + 0 + g.duration + 3)
    assert seq.longest == pytest.approx(seq.total + 3 - g.duration + g.timeout)


def test_shift_as_set_r_g_and_shift_rate():
    seq = parse(HEAD + "steps:\n  - set: {r_g: 2.0, shift_rate: 0.004}\n  - hold: 4\n")
    assert seq.steps[0].targets == {"r_g": 2.0, "shift_rate": 0.004}
    assert seq.steps[0].name == "set r_g, shift_rate"


# -- refusals: exact messages ---------------------------------------------------------------
def test_ramp_without_rate_or_duration():
    text = HEAD + """initial:
  T_ms: 0.2
abort:
  - when: "nu > 0.05"
    reason: slip
steps:
  - name: spin
    ramp: {omega_p: 100, rate: 20}
  - name: load
    ramp: {T_load: 20, rate: 10}
  - name: clamp
    set: {T_ms: 0.3}
  - name: shift up
    ramp: {T_load: 30}
"""
    assert refused(text) == "x.yaml:16: steps[3] 'shift up': ramp needs 'rate' or 'duration'"


@pytest.mark.parametrize("text, message", [
    ("name: t\ndescripton: x\nsteps: [{hold: 1}]\n",
     "x.yaml:2: unknown key 'descripton' (did you mean 'description'?); "
     "a sequence has name, description, initial, abort, steps"),
    (HEAD + "steps:\n  - name: s\n    rampp: {T_load: 1, rate: 1}\n",
     "x.yaml:5: steps[0] 's': unknown step kind 'rampp' (did you mean 'ramp'?); "
     "kinds: set, ramp, hold, wait, shift, steady, record, profile, drive_cycle, repeat"),
    (HEAD + "steps:\n  - name: s\n    ramp: {T_lod: 1, rate: 1}\n",
     "x.yaml:5: steps[0] 's': unknown setpoint 'T_lod' in ramp (did you mean 'T_load'?); "
     "setpoints: r_g, shift_rate, omega_p, T_load, T_ms, clamp_mode, nu, load_mode, "
     "drive_mode, v_vehicle, a_vehicle, grade, m_vehicle, f0, f1, f2, r_wheel, i_final; "
     "ramp also takes rate, duration, round"),
    (HEAD + "steps:\n  - name: s\n    ramp: {T_load: 1}\n    rate: 1\n",
     "x.yaml:6: steps[0] 's': unknown key 'rate' (a step has 'name' and one kind); "
     "'rate' belongs inside 'ramp: {...}'"),
    (HEAD + "steps:\n  - name: s\n    set: {T_ms: 0.1}\n    hold: 2\n",
     "x.yaml:6: steps[0] 's': a step has one kind, got both 'set' and 'hold'"),
    (HEAD + "steps:\n  - {name: w, wait: {until: 'omega_p > 1'}}\n",
     "x.yaml:4: steps[0] 'w': wait needs a 'timeout' [s]"),
    (HEAD + "steps:\n  - {hold: 1}\n  - {name: w, wait: {timeout: 2}}\n",
     "x.yaml:5: steps[1] 'w': wait needs 'until: CONDITION'"),
    (HEAD + "steps:\n  - {hold: -1}\n",
     "x.yaml:4: steps[0]: hold.duration: must be >= 0 s, got -1"),
    (HEAD + "steps:\n  - {name: s, set: {T_ms: fast}}\n",
     "x.yaml:4: steps[0] 's': set.T_ms: expected a number N m, got text 'fast'"),
    (HEAD + "steps:\n  - {name: s, shift: {r_g: 1.0, rate: 2e-3}}\n",
     "x.yaml:4: steps[0] 's': shift.rate: expected a number m/s, got text '2e-3' "
     "(YAML reads 2e-3 as text: write it with a dot, e.g. 0.002)"),
    (HEAD + "steps:\n  - {name: s, set: {clamp_mode: tight}}\n",
     "x.yaml:4: steps[0] 's': set.clamp_mode: must be one of open_loop, slip; got 'tight'"),
    (HEAD + "steps:\n  - {name: s, ramp: {r_g: 2, rate: 0.1}}\n",
     "x.yaml:4: steps[0] 's': r_g cannot be ramped; use 'shift: {r_g: ..., rate: ...}'"),
    (HEAD + "steps:\n  - {name: s, ramp: {T_load: 5, T_ms: 0.2, rate: 1}}\n",
     "x.yaml:4: steps[0] 's': a ramp by 'rate' takes one setpoint (units differ); "
     "use 'duration' to ramp several together"),
    (HEAD + "steps:\n  - {name: s, ramp: {T_load: 5, rate: 1, duration: 1}}\n",
     "x.yaml:4: steps[0] 's': ramp takes 'rate' or 'duration', not both"),
    (HEAD + "steps:\n  - {name: r, repeat: {count: 0, steps: [{hold: 1}]}}\n",
     "x.yaml:4: steps[0] 'r': repeat.count: must be >= 1, got 0"),
    (HEAD + "steps:\n  - name: r\n    repeat:\n      count: 2\n      steps:\n        - {hold: 1}\n"
            "        - {name: in, sett: {T_ms: 1}}\n",
     "x.yaml:9: steps[0].repeat.steps[1] 'in': unknown step kind 'sett' (did you mean 'set'?); "
     "kinds: set, ramp, hold, wait, shift, steady, record, profile, drive_cycle, repeat"),
    (HEAD + "steps: []\n", "x.yaml:3: steps: a sequence needs at least one step"),
    ("description: x\nsteps: [{hold: 1}]\n", "x.yaml:1: missing key 'name'"),
    (HEAD + "steps:\n  - 5\n", "x.yaml:4: steps[0]: a step is a mapping: a name and one of "
                               "set, ramp, hold, wait, shift, steady, record, profile, drive_cycle, repeat"),
    (HEAD + "abort:\n  - {when: 'nu > 0.05'}\nsteps: [{hold: 1}]\n",
     "x.yaml:4: abort[0]: missing key 'abort[0].reason'"),
])
def test_refused_with_message(text, message):
    assert refused(text) == message


@pytest.mark.parametrize("cond, message", [
    ("omega_p >", "expected a number at the end of 'omega_p >'"),
    ("omega_p > 1 and", "expected a signal name at the end of 'omega_p > 1 and'"),
    ("omega_p = 1", "unexpected character '=' at column 9 in 'omega_p = 1' (equality is '==')"),
    ("(nu > 1", "expected ')' at the end of '(nu > 1'"),
    ("omga_p > 148", "unknown signal 'omga_p' in 'omga_p > 148' (did you mean 'omega_p'?)"),
    ("set.omega_s > 1", "unknown setpoint 'omega_s' in 'set.omega_s > 1' (numeric setpoints: "
                        "r_g, shift_rate, omega_p, T_load, T_ms, nu, v_vehicle, a_vehicle, "
                        "grade, m_vehicle, f0, f1, f2, r_wheel, i_final)"),
    ("clamp_mode == 1", "setpoint 'clamp_mode' is text, not a number, and cannot be "
                        "compared in 'clamp_mode == 1'"),
])
def test_bad_conditions_named_with_line_and_step(cond, message):
    text = HEAD + f"steps:\n  - hold: 1\n  - name: w\n    wait:\n      until: \"{cond}\"\n      timeout: 1\n"
    assert refused(text) == f"x.yaml:7: steps[1] 'w': {message}"
    abort = HEAD + f"abort:\n  - reason: r\n    when: \"{cond}\"\nsteps: [{{hold: 1}}]\n"
    assert refused(abort) == f"x.yaml:5: abort[0]: {message}"


def test_yaml_syntax_error_has_line():
    msg = refused(HEAD + "steps:\n  - {hold: 1\n  - set: {T_ms: 0.2}\n")
    assert msg.startswith("x.yaml:5: ")


def test_unsafe_tag_refused():
    msg = refused(HEAD + "steps:\n  - hold: !!python/object/apply:os.system ['true']\n")
    assert msg.startswith("x.yaml:4: unsafe or unknown YAML tag refused")


def test_duplicate_key_refused():
    assert refused(HEAD + "steps:\n  - {hold: 1, hold: 2}\n").startswith("x.yaml:4: duplicate key 'hold'")


# -- limits at load time ---------------------------------------------------------------------
CLAMP = "initial: {T_ms: 0.4}\n"


@pytest.mark.parametrize("steps, message", [
    ("  - {name: up, shift: {r_g: 2.5}}",
     "x.yaml:5: steps[0] 'up': r_g = 2.5 exceeds limits.r_g.max = 2.3"),
    ("  - {name: down, set: {r_g: 0.4}}",
     "x.yaml:5: steps[0] 'down': r_g = 0.4 is below limits.r_g.min = 0.45"),
    ("  - {name: fast, shift: {r_g: 1.0, rate: 0.02}}",
     "x.yaml:5: steps[0] 'fast': shift_rate = 0.02 m/s outside 0 < shift_rate <= "
     "ratio.shift_rate_max = 0.01 m/s (controllers.yaml)"),
    ("  - {name: spin, ramp: {omega_p: 460, rate: 50}}",
     "x.yaml:5: steps[0] 'spin': omega_p = 460 rad/s exceeds limits.omega_p.soft = 450 rad/s"),
    ("  - {name: od, shift: {r_g: 2.0}}\n  - {name: spin, ramp: {omega_p: 300, rate: 50}}",
     "x.yaml:6: steps[1] 'spin': omega_s = r_g omega_p = 2 x 300 = 600 rad/s exceeds "
     "limits.omega_s.soft = 450 rad/s"),
    ("  - {name: load, set: {T_load: 300}}",
     "x.yaml:5: steps[0] 'load': load motor torque T_l = T_load / 1 = 300 N m exceeds "
     "limits.T_l.soft = 250 N m"),
    ("  - {name: od, shift: {r_g: 2.0}}\n  - {name: load, ramp: {T_load: 200, duration: 2}}",
     "x.yaml:6: steps[1] 'load': driving motor torque T_d = r_g T_load = 2 x 200 = 400 N m "
     "exceeds limits.T_d.soft = 250 N m"),
    ("  - {name: clamp, set: {T_ms: 0.7}}",
     "x.yaml:5: steps[0] 'clamp': T_ms = 0.7 N m exceeds limits.T_ms.soft = 0.6 N m"),
    ("  - {name: clamp, set: {T_ms: -0.1}}",
     "x.yaml:5: steps[0] 'clamp': T_ms = -0.1 N m is negative (it would open the secondary pulley)"),
    ("  - {name: slip, set: {clamp_mode: slip, nu: 0.045}}",
     "x.yaml:5: steps[0] 'slip': slip reference nu = 0.045 exceeds limits.nu.soft = 0.04"),
    ("  - {name: slip, set: {clamp_mode: slip, nu: 0.035}}",
     "x.yaml:5: steps[0] 'slip': slip reference nu = 0.035 exceeds slip.nu_ref_max = 0.03 "
     "(controllers.yaml)"),
    ("  - {name: clamp, ramp: {T_ms: 0.5, rate: 50}}",
     "x.yaml:5: steps[0] 'clamp': ramp of T_ms from 0.4 to 0.5 at 50 N m/s is faster than "
     "clamping.rise = 20 N m/s in controllers.yaml (the rig would lag); use 'set' for a step"),
    ("  - {name: release, ramp: {T_ms: 0.1, duration: 0.1}}",
     "x.yaml:5: steps[0] 'release': ramp of T_ms from 0.4 to 0.1 at 3 N m/s is faster than "
     "clamping.fall = 2 N m/s in controllers.yaml (the rig would lag); use 'set' for a step"),
    ("  - {name: spin, ramp: {omega_p: 100, duration: 1}}",
     "x.yaml:5: steps[0] 'spin': ramp of omega_p from 0 to 100 at 100 rad/s^2 is faster than "
     "speed.omega_p_rate = 50 rad/s^2 in controllers.yaml (the rig would lag); use 'set' for a step"),
    ("  - name: cyc\n    repeat:\n      count: 3\n      steps:\n        - {name: more, ramp: {T_load: 100, duration: 1}}\n"
     "        - {name: up, set: {T_load: 120}}\n        - {name: hi, shift: {r_g: 2.2}}",
     "x.yaml:11: steps[0].repeat.steps[2] 'hi': driving motor torque T_d = r_g T_load = "
     "2.2 x 120 = 264 N m exceeds limits.T_d.soft = 250 N m (in 'cyc 1/3: hi')"),
])
def test_limit_exceeded_names_file_line_step_and_limit(steps, message):
    assert refused(HEAD + CLAMP + "steps:\n" + steps + "\n") == message


def test_initial_setpoints_are_checked():
    assert refused(HEAD + "initial:\n  T_ms: 0.2\n  omega_p: 999\nsteps: [{hold: 1}]\n") == (
        "x.yaml:5: initial: omega_p = 999 rad/s exceeds limits.omega_p.soft = 450 rad/s")


def test_clamping_force_limit_through_the_clamp_gain():
    tight = Limits(dict(LIMITS.bands, F_s=replace(LIMITS.bands["F_s"], soft=20000.0)),
                   LIMITS.r_g_min, LIMITS.r_g_max)
    assert parse(HEAD + "steps: [{set: {T_ms: 0.39}}]\n", tight)
    msg = refused(HEAD + "steps:\n  - {name: c, set: {T_ms: 0.4}}\n", tight)
    assert msg == ("x.yaml:4: steps[0] 'c': clamping force F_s = 5.027e+04 N/(N m) x T_ms = "
                   "20106.2 N exceeds limits.F_s.soft = 20000 N")


def test_ramp_of_several_setpoints_checked_inside():
    """power = T_load omega_s peaks halfway when speed falls while load rises."""
    low_power = Limits(dict(LIMITS.bands, power=replace(LIMITS.bands["power"], soft=20000.0)),
                       LIMITS.r_g_min, LIMITS.r_g_max)
    text = HEAD + CLAMP + ("steps:\n  - {set: {r_g: 1.0}}\n  - {set: {omega_p: 440}}\n"
                           "  - {name: swap, ramp: {omega_p: 0, T_load: 240, duration: 10}}\n")
    assert parse(text)                     # fine with the real limits
    msg = refused(text, low_power)
    assert msg.startswith("x.yaml:7: steps[2] 'swap': power T_load omega_s = ")
    assert msg.endswith("exceeds limits.power.soft = 20000 W during the ramp")


# -- rig check ----------------------------------------------------------------------------------
def test_rig_check_prints_steps_total_and_ok(capsys):
    assert main(["check", str(SEQ_DIR / "smoke.yaml")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "OK"
    assert out[-2].startswith("total 12.36 s nominal") and "at most 14.80 s" in out[-2]
    assert any("shift r_g 0.5 -> 0.8 at 2 mm/s, about 2.56 s" in line for line in out)


def test_rig_check_refusal_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(HEAD + "steps:\n  - {name: load, set: {T_load: 300}}\n")
    assert main(["check", str(bad), "--config", str(ROOT / "configs" / "rig.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert err.startswith(f"rig check: {bad}:4: steps[0] 'load': load motor torque")
    assert main(["check", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: file not found" in capsys.readouterr().err


def test_documented_example_loads():
    doc = (ROOT / "docs" / "sequences.md").read_text(encoding="utf-8")
    section = doc[doc.index("## The format"):]
    example = section.split("```yaml\n", 1)[1].split("```", 1)[0]
    seq = parse(example)
    assert [s.kind for s in seq.steps][:6] == ["set", "ramp", "ramp", "hold", "wait", "shift"]
    assert len(seq.steps) == 6 + 3 * 4
