"""The shared YAML reader: line numbers, unsafe tags, unknown keys, ranges."""
import math

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from plant.config import ConfigError, Section, loads_yaml


def test_values_and_ranges():
    sec = Section.from_text("dt: 0.001\nname: x\nlimits:\n  T_mp_max: 3.5\n", "r.yaml")
    assert sec.number("dt", unit="s", min=1e-5) == 0.001
    assert sec.string("name") == "x"
    lim = sec.section("limits")
    with pytest.raises(ConfigError) as e:
        lim.number("T_mp_max", unit="N m", max=3.0)
    assert str(e.value) == "r.yaml:4: limits.T_mp_max: must be <= 3 N m, got 3.5"


def test_unknown_key_named_with_line():
    sec = Section.from_text("dt: 0.001\ndtt: 2\n", "r.yaml")
    sec.number("dt")
    with pytest.raises(ConfigError) as e:
        sec.done()
    assert "r.yaml:2" in str(e.value) and "unknown key 'dtt'" in str(e.value)


def test_missing_key_and_wrong_type():
    sec = Section.from_text("a: yes\nb: text\n", "f.yaml")
    with pytest.raises(ConfigError, match="missing key 'c'"):
        sec.number("c")
    with pytest.raises(ConfigError, match="f.yaml:2: b: expected a number"):
        sec.number("b")
    assert sec.number("c", default=1.5) == 1.5


def test_unsafe_tag_refused_with_line():
    with pytest.raises(ConfigError) as e:
        loads_yaml("a: 1\nb: !!python/object/apply:os.system ['true']\n", "evil.yaml")
    assert e.value.line == 2 and "unsafe" in str(e.value)


def test_syntax_error_and_duplicates_have_lines():
    with pytest.raises(ConfigError) as e:
        loads_yaml("a: 1\nb: [1, 2\n", "bad.yaml")
    assert e.value.file == "bad.yaml" and e.value.line is not None
    with pytest.raises(ConfigError, match="duplicate key 'a'") as e:
        loads_yaml("a: 1\nb: 2\na: 3\n")
    assert e.value.line == 3


def test_nan_refused():
    with pytest.raises(ConfigError, match="finite"):
        Section.from_text("x: .nan\n").number("x")


def _same(a, b) -> bool:
    """Equal as YAML values (NaN equal to NaN)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


YAML_PIECES = ["a: 1", "b: [1, 2", "- x", "{k: v}", "!!python/object:os.system", "&r 1",
               "*r", "a: 1\na: 2", ".nan", "1" * 30, "  ", "\n", ": ", "? ", "#", "'", '"']


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=200),
                 st.lists(st.sampled_from(YAML_PIECES), max_size=12).map("\n".join)))
def test_any_text_parses_as_pyyaml_does_or_is_one_config_error_line(text):
    """What the loader returns is what PyYAML's safe loader returns; what it refuses is one
    line naming the file (and a line of the text where it gives one). It may refuse more
    than PyYAML (duplicate keys, huge integers, deep nesting), never return other values."""
    try:
        value = loads_yaml(text, "f.yaml")
    except ConfigError as e:
        msg = str(e)
        assert msg.startswith("f.yaml") and "\n" not in msg, msg
        if e.line is not None:
            breaks = sum(text.count(c) for c in "\n\r\x85\u2028\u2029")   # YAML's line breaks
            assert 1 <= e.line <= breaks + 1, (e.line, text)
        return
    assert _same(value, yaml.safe_load(text)), (value, text)
