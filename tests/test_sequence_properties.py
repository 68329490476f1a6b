"""Property tests: the condition parser and the sequence reader only ever refuse with a
ConfigError; compiled conditions agree with the grammar; ramps never overshoot."""
import math
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from controllers.gains import load_gains
from plant.config import ConfigError, Section
from plant.params import load_params
from rig.safety.limits import Limits
from rig.sequence import SequenceRunner, compile_condition, parse_sequence
from rig.sequence.model import KINDS
from rig.sequence.setpoints import SETPOINTS

ROOT = Path(__file__).resolve().parents[1]
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()
OMEGA_P_RATE = GAINS.speed.omega_p_rate
FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

WORDS = ["omega_p", "nu", "r_g", "T_load", "set.r_g", "abs", "and", "or", "(", ")", "<", "<=",
         ">", ">=", "==", "=", "1", "-2.5", "1e3", ".5", "nan", "inf", "x", "set.", "..", " "]


@FAST
@given(st.text(max_size=80))
def test_random_text_only_config_errors(text):
    try:
        cond = compile_condition(text, "f.yaml", 3, "k")
    except ConfigError as e:
        assert str(e).startswith("f.yaml:3: k: ") and "\n" not in str(e)
    else:
        assert cond({}, {name: 0.0 for name in SETPOINTS}) in (True, False)


def _python(words) -> str:
    """The token soup as a Python expression over s (signals) and p (setpoints): the
    grammar's meaning, written independently of its parser (a missing signal is NaN)."""
    out = []
    for w in words:
        if w.startswith("set.") and w != "set.":
            out.append(f"p[{w[4:]!r}]")
        elif w in ("omega_p", "nu", "r_g"):
            out.append(f"s.get({w!r}, nan)")
        elif w == "T_load":
            out.append("p['T_load']")
        else:
            out.append(w)
    return " ".join(out)


SOUP_SIGNALS = ({}, {"omega_p": 2.0, "nu": -2.5, "r_g": 1000.0}, {"omega_p": math.nan})
SOUP_SETPOINTS = {"T_load": 1.0, "r_g": -2.5}


@FAST
@given(st.lists(st.sampled_from(WORDS), max_size=25))
def test_token_soup_is_refused_in_one_line_or_means_what_python_does(words):
    """Every soup the grammar takes evaluates as the same expression in Python; every
    other is one ConfigError line naming file, line and key."""
    text = " ".join(words)
    try:
        cond = compile_condition(text, "f.yaml", 3, "k")
    except ConfigError as e:
        assert str(e).startswith("f.yaml:3: k: ") and "\n" not in str(e), str(e)
        return
    py = _python(words)
    for signals in SOUP_SIGNALS:
        oracle = eval(py, {"abs": abs, "nan": math.nan},  # noqa: S307 - test oracle
                      {"s": signals, "p": SOUP_SETPOINTS})
        assert cond(signals, SOUP_SETPOINTS) is bool(oracle), (text, signals)


# conditions built from the grammar, with a Python oracle for their value
SIG = ("omega_p", "nu", "r_g", "omega_s")
SET = ("T_load", "set.r_g", "T_ms")
NUM = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False).map(lambda x: round(x, 3))


def _cmp():
    return st.tuples(st.sampled_from(SIG + SET), st.booleans(), st.sampled_from(["<", "<=", ">", ">=", "=="]),
                     NUM).map(_cmp_text)


def _cmp_text(t):
    name, use_abs, op, v = t
    term = f"abs({name})" if use_abs else name
    key = name[4:] if name.startswith("set.") else name
    src = "p" if name in SET else "s"
    get = f"{src}.get('{key}', nan)" if src == "s" else f"p['{key}']"
    py = f"abs({get})" if use_abs else get
    return f"{term} {op} {v!r}", f"({py} {op} {v!r})"


CONDS = st.recursive(_cmp(), lambda inner: st.one_of(
    st.tuples(inner, st.sampled_from(["and", "or"]), inner).map(
        lambda t: (f"{t[0][0]} {t[1]} {t[2][0]}", f"{t[0][1]} {t[1]} {t[2][1]}")),
    inner.map(lambda t: (f"({t[0]})", f"({t[1]})"))), max_leaves=8)
VALUES = st.one_of(st.floats(allow_nan=True), st.integers(-5, 5).map(float))


@FAST
@given(CONDS, st.dictionaries(st.sampled_from(SIG), VALUES), st.lists(VALUES, min_size=3, max_size=3))
def test_compiled_condition_matches_the_grammar(cond, signals, sps):
    text, py = cond
    try:
        compiled = compile_condition(text)
    except ConfigError as e:      # only the documented size limits may refuse
        assert "nested parentheses" in str(e) or "comparisons" in str(e)
        return
    setpoints = dict(zip(("T_load", "r_g", "T_ms"), sps))
    oracle = eval(py, {"abs": abs, "nan": math.nan}, {"s": signals, "p": setpoints})  # noqa: S307 - test oracle
    assert compiled(signals, setpoints) == oracle


# random sequence documents: only ConfigError, never a traceback
KEYS = ["name", "description", "initial", "abort", "steps", "when", "reason", "count", "until",
        "timeout", "on_timeout", "rate", "duration", "tolerance"] + list(KINDS) + list(SETPOINTS)
LEAF = st.one_of(st.none(), st.booleans(), st.integers(-3, 40), NUM, st.sampled_from(
    ["x", "omega_p > 1", "abort", "continue", "slip", "open_loop", "nu > 0.05 and omega_p > 20"]))
DOC = st.recursive(LEAF, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS), inner, max_size=5)),
    max_leaves=25)


def _step():
    kind = st.sampled_from(list(KINDS) + ["rampp"])
    return st.fixed_dictionaries({"name": st.sampled_from(["a", "b", ""])}).flatmap(
        lambda base: st.tuples(kind, DOC).map(lambda kv: {**base, kv[0]: kv[1]}))


SEQ = st.fixed_dictionaries({"name": st.sampled_from(["t", ""]),
                             "steps": st.lists(st.one_of(_step(), DOC), max_size=4)},
                            optional={"initial": DOC, "abort": DOC, "description": LEAF})


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(SEQ, DOC))
def test_random_documents_only_config_errors(doc):
    text = yaml.safe_dump(doc, sort_keys=False)
    try:
        seq = parse_sequence(text, "r.yaml", LIMITS, PARAMS, gains=GAINS)
    except ConfigError as e:
        assert str(e).startswith("r.yaml")
        assert "\n" not in str(e)
    else:
        run = SequenceRunner(seq, 1e-3)
        for t in (0.0, 0.5, 1e3):
            run.update(t, {"omega_p": 1.0, "r_g": 1.0})


# ramps never overshoot and are monotonic, whatever the times
@settings(max_examples=200, deadline=None)
@given(st.floats(0, 400), st.floats(0, 400), st.one_of(
    st.tuples(st.just("rate"), st.floats(0.5, 200)),
    st.tuples(st.just("duration"), st.floats(0.01, 20))),
    st.lists(st.floats(0, 30), min_size=1, max_size=40))
def test_ramp_is_monotonic_and_never_overshoots(start, target, how, times):
    key, value = how
    if key == "rate":          # no faster than the controllers follow (that is refused)
        value = min(value, OMEGA_P_RATE)
    else:
        value = max(value, abs(target - start) / OMEGA_P_RATE + 0.01)
    start, target, value = (float(f"{x:.6f}") for x in (start, target, value))
    text = (f"name: r\ninitial: {{omega_p: {start:.6f}}}\nsteps:\n"
            f"  - ramp: {{omega_p: {target:.6f}, {key}: {value:.6f}}}\n  - hold: 1\n")
    run = SequenceRunner(parse_sequence(text, "r.yaml", LIMITS, PARAMS, gains=GAINS), 1e-3)
    lo, hi = min(start, target), max(start, target)
    prev = start
    for t in sorted(times):
        w = run.update(t, {})[0]["omega_p"]
        assert lo <= w <= hi
        assert (w >= prev) if target >= start else (w <= prev)
        prev = w
    assert run.update(1e3, {})[0]["omega_p"] == target


# plausible sequences: whatever loads, runs, and never leaves the limits it was checked for
PLAUSIBLE_STEP = st.one_of(
    st.fixed_dictionaries({"set": st.dictionaries(st.sampled_from(["T_load", "T_ms", "omega_p", "r_g"]),
                                                  st.floats(0, 300).map(lambda x: round(x, 2)),
                                                  min_size=1, max_size=2)}),
    st.tuples(st.sampled_from(["T_load", "T_ms", "omega_p"]), st.floats(0, 300),
              st.sampled_from(["rate", "duration"]), st.floats(0.1, 50)).map(
        lambda t: {"ramp": {t[0]: round(t[1], 2), t[2]: round(t[3], 2)}}),
    st.floats(0, 3).map(lambda x: {"hold": round(x, 2)}),
    st.tuples(st.sampled_from(["omega_p > 1", "r_g >= 1", "set.T_ms > 0.1"]), st.floats(0.1, 3),
              st.sampled_from(["abort", "continue"])).map(
        lambda t: {"wait": {"until": t[0], "timeout": round(t[1], 2), "on_timeout": t[2]}}),
    st.tuples(st.floats(0.45, 2.3), st.floats(0.001, 0.01)).map(
        lambda t: {"shift": {"r_g": round(t[0], 2), "rate": round(t[1], 4), "timeout": 2}}),
)


LOADED: list = []


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(PLAUSIBLE_STEP, PLAUSIBLE_STEP.map(
    lambda s: {"repeat": {"count": 2, "steps": [s, {"hold": 0.5}]}})), min_size=1, max_size=6))
def test_what_loads_runs_within_the_limits(steps):
    from rig.sequence.bounds import Bounds
    text = yaml.safe_dump({"name": "p", "initial": {"T_ms": 0.3}, "steps": steps})
    try:
        seq = parse_sequence(text, "p.yaml", LIMITS, PARAMS, gains=GAINS)
    except ConfigError as e:
        assert str(e).startswith("p.yaml:")
        LOADED.append(False)
        return
    LOADED.append(True)
    bounds = Bounds.for_plant(LIMITS, PARAMS, GAINS)
    run = SequenceRunner(seq, 0.01)
    k, st_ = 0, None
    while k * 0.01 <= seq.longest + 1.0:
        sp, _, st_ = run.update(k * 0.01, {"omega_p": run.setpoints["omega_p"]})  # shaft follows
        assert bounds.problems(sp) == []
        k += 1
    assert st_.done
    assert st_.completed or "timed out" in st_.abort_reason


def test_plausible_sequences_do_load_sometimes():
    """The property above must not pass by refusing everything."""
    if not LOADED:
        test_what_loads_runs_within_the_limits()
    assert sum(LOADED) >= 10, f"{sum(LOADED)} of {len(LOADED)} loaded"
