"""Bad input to the sequence reader, the YAML loader and rig.yaml: every refusal
is a ConfigError of one line naming the file (and the line where there is one), never a
Python exception, a hang or an eval escape. Hypothesis fuzzes documents and conditions."""
import json
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from controllers.gains import load_gains
from plant.config import ConfigError, Section, loads_yaml
from plant.params import load_params
from rig.cli import main
from rig.rigconfig import load_rig_config
from rig.sequence import compile_condition, parse_sequence
from rig.sequence.setpoints import SETPOINTS

ROOT = Path(__file__).resolve().parents[1]
RC = load_rig_config()
PARAMS = load_params()
GAINS = load_gains()
SMOKE = (ROOT / "configs" / "sequences" / "smoke.yaml").read_text()
FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def parse(text: str):
    return parse_sequence(text, "s.yaml", RC.limits, PARAMS, GAINS)


def refused(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        parse(text)
    msg = str(info.value)
    assert msg.startswith("s.yaml") and "\n" not in msg
    return msg


# -- numbers YAML cannot make floats of ------------------------------------------------
@pytest.mark.parametrize("where", ["steps: [{hold: %s}]", "initial: {omega_p: %s}\nsteps: [{hold: 1}]",
                                   "steps: [{ramp: {T_ms: 0.1, rate: %s}}]"])
def test_integer_beyond_float_range_is_refused_with_line(where):
    msg = refused("name: t\n" + where % ("9" * 400))
    assert msg.startswith("s.yaml:2: ") and "finite" in msg and "digits" in msg


def test_integer_of_more_digits_than_python_converts_is_refused_with_line():
    msg = refused("name: t\nsteps: [{hold: %s}]\n" % ("9" * 5000))
    assert msg.startswith("s.yaml:2: ") and "5000 digits" in msg


def test_huge_hex_integer_message_stays_short():
    msg = refused("name: 0x%s\nsteps: [{hold: 1}]\n" % ("f" * 5000))
    assert msg.startswith("s.yaml:1: name: expected text") and len(msg) < 200


def test_repeat_count_huge_message_stays_short():
    msg = refused("name: t\nsteps: [{repeat: {count: %s, steps: [{hold: 1}]}}]\n" % ("9" * 400))
    assert "repeat.count: must be <= 100000" in msg and len(msg) < 200


# -- nesting, aliases ------------------------------------------------------------------
@pytest.mark.parametrize("text", [
    "name: t\nsteps: " + "[" * 5000 + "]" * 5000 + "\n",
    "name: t\nsteps: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n",
    "name: t\nsteps: " + "[{repeat: {count: 1, steps: " * 300 + "[{hold: 1}]" + "}}]" * 300 + "\n",
], ids=["lists", "mappings", "repeats"])
def test_deep_nesting_is_refused_not_a_recursion_error(text):
    assert "nested too deeply" in refused(text)


def test_aliased_repeat_tree_is_refused_quickly():
    """9^8 steps written in 1.4 kB through aliases: refused after MAX_STEPS, not read."""
    s = "name: t\nsteps:\n  - repeat: &r0 {count: 1, steps: [{hold: 1}]}\n"
    for d in range(1, 9):
        s += f"  - repeat: &r{d} {{count: 1, steps: [" + ", ".join(
            [f"{{repeat: *r{d - 1}}}"] * 9) + "]}\n"
    assert "more than 100000 steps" in refused(s)


# -- messages that named no line, or said the wrong thing ------------------------------
def test_empty_file_names_no_line_zero():
    msg = refused("")
    assert msg == "s.yaml: missing key 'name'"


@pytest.mark.parametrize("text, line", [("name: t\x00\nsteps: [{hold: 1}]\n", 1),
                                        ("name: t\nsteps:\n  - hold: 1\x07\n", 3)])
def test_control_character_is_one_line_with_its_line(text, line):
    msg = refused(text)
    assert msg.startswith(f"s.yaml:{line}: not valid YAML: character #x")


def test_condition_with_a_line_break_is_still_one_line():
    msg = refused('name: t\nsteps:\n  - wait: {until: "r_g\\n> x", timeout: 1}\n')
    assert "\n" not in msg and "r_g\\n> x" in msg


def test_hold_written_as_1e3_says_yaml_reads_text():
    msg = refused("name: t\nsteps: [{hold: 1e3}]\n")
    assert "hold.duration: expected a number s, got text '1e3'" in msg
    assert "write it with a dot, e.g. 1000.0" in msg


def test_initial_written_as_2e_3_gets_the_hint():
    assert "e.g. 0.002" in refused("name: t\ninitial: {shift_rate: 2e-3}\nsteps: [{hold: 1}]\n")


def test_quoted_number_gets_no_misleading_dot_hint():
    msg = refused("name: t\nsteps: [{set: {T_ms: '0.1'}}]\n")
    assert "got text '0.1'" in msg and "dot" not in msg


def test_unitless_number_message_has_no_dangling_dash():
    msg = refused("name: t\nsteps: [{shift: {r_g: 0.6, tolerance: 0}}]\n")
    assert msg.endswith("shift.tolerance: must be > 0, got 0")


@pytest.mark.parametrize("when, kind", [("[a]", "a list"), ("", "nothing"), ("{a: 1}", "a mapping")])
def test_condition_of_wrong_type_names_the_yaml_kind(when, kind):
    msg = refused(f"name: t\nabort: [{{when: {when}, reason: x}}]\nsteps: [{{hold: 1}}]\n")
    assert msg.endswith(f"got {kind}") and "LineList" not in msg and "NoneType" not in msg


# -- conditions are no eval --------------------------------------------------------------
@pytest.mark.parametrize("cond", [
    "__class__ > 1", "r_g.__class__ > 1", "set.__class__ > 1", "__import__('os') > 1",
    "r_g > 1/0", "abs(abs(r_g)) > 1", "r_g > 1e999", "r_g > nan", "(" * 9 + "r_g > 1" + ")" * 9,
    "r_g > ١", "r_g > ５", "r_g > 1e99999999999", "lambda: 1", "r_g > 0x10", "r_g if 1 else 2",
])
def test_hostile_conditions_refused(cond):
    with pytest.raises(ConfigError) as info:
        compile_condition(cond, "s.yaml", 3, "steps[0]")
    assert str(info.value).startswith("s.yaml:3: steps[0]: ")


NAMES = sorted(SETPOINTS) + ["omega_p", "nu", "set.r_g", "abs", "and", "or", "__class__",
                             "set.__dict__", "x.y"]
PIECES = NAMES + ["(", ")", "<", "<=", ">", ">=", "==", "!=", "=", "1", "-2.5", "1e3", "1e999",
                  ".5", "1.2.3", "nan", "/", "*", "**", "[", "]", "'", '"', "\n", "\t", "١"]


@FUZZ
@given(st.one_of(st.text(max_size=120), st.lists(st.sampled_from(PIECES), max_size=30).map(" ".join)))
def test_condition_fuzz_only_config_errors_and_evaluates(text):
    try:
        cond = compile_condition(text, "s.yaml", 3, "k")
    except ConfigError as e:
        assert str(e).startswith("s.yaml:3: k: ") and "\n" not in str(e)
        return
    result = cond({n: 1.0 for n in ("omega_p", "nu", "r_g")}, {n: 0.0 for n in SETPOINTS})
    assert isinstance(result, bool)


# -- documents ---------------------------------------------------------------------------
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 400, 10 ** 400),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                    st.sampled_from(["1e3", "2e-3", ".nan", ".inf", "-.inf", "0x10", "1:30",
                                     "~", "yes", "r_g > 1", "abs(nu) < 0.02", "9" * 5000]))
KEYS = st.sampled_from(["name", "description", "initial", "abort", "steps", "when", "reason",
                        "count", "until", "timeout", "on_timeout", "rate", "duration",
                        "tolerance", *SETPOINTS, "set", "ramp", "hold", "wait", "shift",
                        "repeat", "x"])
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(KEYS, inner, max_size=5)), max_leaves=25)


def _mutate(doc, path, value):
    d = doc
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    return doc


def _paths(d, path=()):
    yield path
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _paths(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _paths(v, path + (i,))


SMOKE_DOC = yaml.safe_load(SMOKE)
SMOKE_PATHS = [p for p in _paths(SMOKE_DOC) if p]


def _check(text: str) -> None:
    try:
        parse(text)
    except ConfigError as e:
        assert str(e).startswith("s.yaml") and "\n" not in str(e)


@FUZZ
@given(st.sampled_from(SMOKE_PATHS), VALUES)
def test_smoke_with_one_value_replaced_only_config_errors(path, value):
    """Every place of a shipped sequence, any YAML value (written as YAML would)."""
    doc = _mutate(json.loads(json.dumps(SMOKE_DOC)), path, value)
    try:
        text = yaml.safe_dump(doc)
    except (ValueError, yaml.YAMLError):      # yaml cannot write it: nothing to read
        return
    _check(text)


@FUZZ
@given(st.binary(max_size=300))
def test_bytes_only_config_errors(data):
    _check(data.decode("utf-8", errors="replace"))


@FUZZ
@given(st.lists(st.sampled_from(SMOKE.splitlines()), max_size=40),
       st.sampled_from(["", "\t", "  ", "- ", "[", "{", "&a ", "*a ", "!!python/object ", "? ", "<<: "]))
def test_shuffled_lines_of_a_real_sequence_only_config_errors(lines, junk):
    _check("\n".join(junk + ln for ln in lines))


# -- the other YAML files ----------------------------------------------------------------
CONFIGS = {name: yaml.safe_load((ROOT / rel).read_text()) for name, rel in (
    ("rig", "configs/rig.yaml"), ("gains", "configs/controllers.yaml"),
    ("params", "configs/plant/empact.yaml"))}
CONFIG_PATHS = [(name, p) for name, doc in CONFIGS.items() for p in _paths(doc) if p]


ODD = st.sampled_from([10 ** 400, -10 ** 400, float("nan"), float("-inf"), 0, -1, 1e-300,
                       None, True, [], {}, "x"])


@settings(FUZZ, max_examples=60)
@given(st.sampled_from(CONFIG_PATHS), st.one_of(ODD, VALUES))
def test_config_files_with_one_value_replaced_only_config_errors(tmp_path_factory, where, value):
    """rig.yaml, controllers.yaml, the plant parameters: any value anywhere."""
    name, path = where
    doc = _mutate(json.loads(json.dumps(CONFIGS[name])), path, value)
    if name == "rig" and isinstance(doc.get("bus"), dict) and doc["bus"].get("dbc") == "empact.dbc":
        doc["bus"]["dbc"] = str(ROOT / "configs" / "empact.dbc")
    try:
        text = yaml.safe_dump(doc)
    except (ValueError, yaml.YAMLError):
        return
    file = tmp_path_factory.mktemp("cfg") / f"{name}.yaml"
    file.write_text(text)
    try:
        if name == "rig":
            load_rig_config(file)
        elif name == "gains":
            load_gains(file)
        else:
            load_params(file)
    except ConfigError as e:
        assert str(e).startswith(str(file)) and "\n" not in str(e)


def test_yaml_loader_refuses_deep_nesting_and_long_integers():
    with pytest.raises(ConfigError, match="nested too deeply"):
        loads_yaml("a: " + "[" * 5000, "f.yaml")
    with pytest.raises(ConfigError, match=r"^f.yaml:1: number of 5000 digits"):
        loads_yaml("a: " + "1" * 5000, "f.yaml")
    with pytest.raises(ConfigError, match="must be finite"):
        Section.from_text("a: " + "9" * 400, "f.yaml").number("a")


def test_rig_yaml_not_utf8_is_a_config_error(tmp_path):
    bad = tmp_path / "rig.yaml"
    bad.write_bytes(b"bus:\n  bitrate: 1000000 \xff\n")
    with pytest.raises(ConfigError, match=r"rig.yaml: cannot read: not UTF-8"):
        load_rig_config(bad)


def _rig_yaml(tmp_path, old: str, new: str) -> Path:
    text = (ROOT / "configs" / "rig.yaml").read_text()
    assert old in text
    path = tmp_path / "rig.yaml"
    path.write_text(text.replace(old, new).replace("dbc: empact.dbc",
                                                   f"dbc: {ROOT / 'configs' / 'empact.dbc'}"))
    return path


def test_rig_yaml_huge_integer_is_a_config_error(tmp_path):
    path = _rig_yaml(tmp_path, "bitrate: 1000000", "bitrate: " + "9" * 400)
    with pytest.raises(ConfigError, match=r"rig.yaml:\d+: bus.bitrate: must be finite"):
        load_rig_config(path)


@pytest.mark.parametrize("frame", ["INV_D_FB", "SHAFT_SPEED", "SERVO_CMD"])
def test_cyclic_frame_without_staleness_check_is_refused(tmp_path, frame, capsys):
    """stale_ms: 0 (not checked) is for the IfActive e-stop only: a cyclic frame that is
    never aged would let a stale sensor go unnoticed."""
    text = (ROOT / "configs" / "rig.yaml").read_text()
    line = next(ln for ln in text.splitlines() if ln.strip().startswith(frame + ":"))
    path = _rig_yaml(tmp_path, line, line.split("stale_ms:")[0] + "stale_ms: 0}")
    with pytest.raises(ConfigError, match=rf"rig.yaml:\d+: frames.{frame}.stale_ms: 0"):
        load_rig_config(path)
    assert main(["check", str(ROOT / "configs" / "sequences" / "smoke.yaml"),
                 "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_rig_check_on_directory_and_binary_is_one_line(tmp_path, capsys):
    (tmp_path / "bin.yaml").write_bytes(bytes(range(256)) * 4)
    for arg in (str(tmp_path), str(tmp_path / "bin.yaml")):
        assert main(["check", arg]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"rig check: {arg}: cannot read") and err.count("\n") == 1


@pytest.mark.parametrize("text, message", [
    ("steps: [{ramp: {T_ms: 0.1, rate: 1.0e-300}}]",
     "s.yaml:2: steps[0]: ramp of T_ms at rate 1e-300 takes 1e+299 s, more than 604800 s"),
    ("steps: [{shift: {r_g: 0.6, rate: 1.0e-300}}]",
     "s.yaml:2: steps[0]: a shift at shift_rate 1e-300 m/s"),
    ("initial: {shift_rate: 1.0e-12}\nsteps:\n  - shift: {r_g: 0.6}",
     "s.yaml:4: steps[0]: a shift at shift_rate 1e-12 m/s"),
], ids=["ramp", "shift", "shift-initial-rate"])
def test_duration_from_a_tiny_rate_is_bounded_as_a_written_one(text, message):
    """hold and timeout are at most MAX_TIME; a ramp or shift by rate was not (1e299 s)."""
    assert refused("name: t\n" + text + "\n").startswith(message)
