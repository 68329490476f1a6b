"""The shared YAML reader: line numbers, unsafe tags, unknown keys, ranges."""
import pytest
from hypothesis import given, strategies as st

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


@given(st.text(max_size=200))
def test_any_text_parses_or_raises_config_error(text):
    try:
        loads_yaml(text)
    except ConfigError:
        pass
