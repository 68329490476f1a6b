"""Parameter overlays (plant/params.py): a file with ``overlay.base`` replaces entries of
its base and adds none; the merged parameters read back from their own source text; a
bad value is refused naming the overlay's line; the simulator's commands take one."""
from __future__ import annotations

import dataclasses

import pytest

from plant.config import ConfigError
from plant.params import default_path, entries, load_params, overlay_text, with_values
from rig.cli import main

MED_MU = ("traction", "curves", "MED", "mu_max")


def _same(a, b) -> bool:
    return all(getattr(a, f.name) == getattr(b, f.name) for f in dataclasses.fields(a)
               if f.name not in ("path", "source_text"))


def test_an_overlay_replaces_only_its_entries(tmp_path):
    ov = tmp_path / "fitted.yaml"
    ov.write_text(overlay_text("default", {
        MED_MU: {"value": 0.085, "unit": "1", "source": "fitted", "note": "test"},
        ("actuators", "inverter_l", "tau"): {"value": 0.005, "unit": "s", "source": "fitted"},
    }, note="made by a test"))
    p, base = load_params(ov), load_params()
    assert p.traction.curves[1].mu_max == 0.085
    assert p.actuators.l.tau == 0.005
    assert p.actuators.d.tau == base.actuators.d.tau       # a YAML alias is not shared
    assert p.traction.curves[0] == base.traction.curves[0]
    assert p.friction == base.friction and p.inertia == base.inertia
    assert entries(p, [MED_MU])[MED_MU]["source"] == "fitted"
    # the merged text stands alone (a log attaches it), and says where it came from
    again = load_params("attached.yaml", text=p.source_text)
    assert _same(again, p)
    assert str(ov) in p.source_text.splitlines()[0] and "made by a test" in p.source_text


def test_overlays_nest_and_name_their_base_relative_to_themselves(tmp_path):
    (tmp_path / "a.yaml").write_text(overlay_text("default", {
        MED_MU: {"value": 0.085, "unit": "1", "source": "fitted"}}))
    (tmp_path / "sub").mkdir()
    b = tmp_path / "sub" / "b.yaml"
    b.write_text(overlay_text("../a.yaml", {
        ("friction", "elements", "spindle_s", "load_c"): {"value": 0.06, "unit": "1",
                                                          "source": "fitted"}}))
    p = load_params(b)
    assert p.traction.curves[1].mu_max == 0.085 and p.friction["spindle_s"].load_c == 0.06
    loop = tmp_path / "loop.yaml"
    loop.write_text("overlay: {base: loop.yaml}\n")
    with pytest.raises(ConfigError, match="nested more than"):
        load_params(loop)


@pytest.mark.parametrize("text, where, what", [
    ("overlay: {base: default}\ntraction:\n  curvez: 1\n", 3, "not in the base file"),
    ("overlay: {base: default}\ntraction:\n  curves:\n    MED:\n"
     "      mu_max: {value: 3, unit: '1', source: fitted}\n", 5, "must be <= 1"),
    ("overlay: {base: default}\ntraction:\n  curves:\n    MED:\n"
     "      mu_max: {value: 0.1, unit: mm, source: fitted}\n", 5, "expected unit '1'"),
    ("overlay: {base: missing.yaml}\n", 1, "no parameter file"),
    ("overlay: {base: default, tag: 1}\n", 1, "unknown key 'overlay.tag'"),
    ("overlay: {}\n", 1, "missing key 'overlay.base'"),
])
def test_a_bad_overlay_is_one_line_naming_its_line(tmp_path, text, where, what):
    ov = tmp_path / "bad.yaml"
    ov.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_params(ov)
    msg = str(err.value)
    assert msg.startswith(f"{ov}:{where}:") and what in msg and "\n" not in msg


def test_a_rule_across_entries_names_the_base_entry_it_breaks(tmp_path):
    # mu_inf (0.08, from the base) must stay <= mu_max (0.05, from the overlay)
    ov = tmp_path / "low.yaml"
    ov.write_text(overlay_text("default", {MED_MU: {"value": 0.05, "unit": "1",
                                                    "source": "fitted"}}))
    with pytest.raises(ConfigError, match=f"{default_path()}:[0-9]+: traction.curves.MED."
                                          "mu_inf: must be <= mu_max = 0.05"):
        load_params(ov)


def test_with_values_sets_entries_through_the_reader():
    p = load_params()
    q = with_values(p, {MED_MU: 0.09}, notes={MED_MU: "trial"})
    assert q.traction.curves[1].mu_max == 0.09 and p.traction.curves[1].mu_max == 0.1
    e = entries(q, [MED_MU])[MED_MU]
    assert e == {"value": 0.09, "unit": "1", "source": "fitted", "note": "trial"}
    with pytest.raises(ConfigError, match="mu_inf: must be <= mu_max"):
        with_values(p, {MED_MU: 0.05})
    with pytest.raises(ConfigError, match="no entry traction.curves.XL"):
        with_values(p, {("traction", "curves", "XL", "mu_max"): 0.1})


def test_the_simulator_and_replay_take_an_overlay(tmp_path, capsys):
    ov = tmp_path / "fitted.yaml"
    ov.write_text(overlay_text("default", {MED_MU: {"value": 0.095, "unit": "1",
                                                    "source": "fitted"}}))
    assert main(["check", "configs/sequences/smoke.yaml", "--params", str(ov)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("overlay: {base: default}\nstops: {k: 1}\n")
    assert main(["check", "configs/sequences/smoke.yaml", "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{bad}:2: stops.k" in err[0]
