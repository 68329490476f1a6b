"""Campaign files (rig/campaign/spec.py, paths.py): parameter paths into the real trees,
the designs, and every bad input as one line with exit 2 before any run.

No run and no cluster here (a second or two in all): the refusals are checked with the
engine replaced by one that fails the test if it is ever started."""
import dataclasses
import socket
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

import rig.campaign.engine
from plant.config import loads_yaml
from rig.campaign import paths as P
from rig.campaign.spec import load_campaign
from rig.cli import main
from support.campaign import SHORT_SEQ as SEQ

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def camp_dir(tmp_path, monkeypatch):
    (tmp_path / "tiny.yaml").write_text(SEQ)

    def no_engine(self):
        raise AssertionError("the engine was started: a refusal must come before any run")
    monkeypatch.setattr(rig.campaign.engine.Engine, "start", no_engine)
    return tmp_path


def write(d: Path, body: str) -> Path:
    f = d / "c.yaml"
    f.write_text("name: c\nsequence: tiny.yaml\n" + body)
    return f


def refused(f: Path, capsys, *extra) -> str:
    assert main(["campaign", str(f), "-o", str(f.parent / "out"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert not (f.parent / "out" / "results.csv").exists()
    return err[0]


def test_an_unknown_parameter_path_is_one_line_with_the_nearest_path(camp_dir, capsys):
    f = write(camp_dir, "parameters:\n  gains.slip.kp: {values: [0.1, 0.2]}\n")
    err = refused(f, capsys)
    assert f"{f}:4: parameters.gains.slip.kp:" in err and "did you mean 'gains.slip.kp_rel'" in err
    f = write(camp_dir, "parameters:\n  sim.noise.seed: {values: [1, 2]}\n")
    err = refused(f, capsys)
    # the rig.yaml reader itself refuses the key (it takes no noise model 'seed')
    assert "parameters.sim.noise.seed: 1: the rig configuration: sim.noise.seed: no noise " \
           "model for 'seed'" in err and err.endswith("(did you mean 'sim.seed'?)")
    f = write(camp_dir, "parameters:\n  plant.traction.scal: {values: [1.0]}\n")
    assert "did you mean 'plant.traction.scale'" in refused(f, capsys)
    f = write(camp_dir, "parameters:\n  sequence.spin.omega_p: {values: [40]}\n")
    assert "no step named 'spin' (did you mean 'spin up'?)" in refused(f, capsys)


def test_a_value_outside_its_bounds_is_refused_by_its_own_reader(camp_dir, capsys):
    f = write(camp_dir, "parameters:\n  plant.traction.scale: {values: [0.8, 3.0]}\n")
    err = refused(f, capsys)
    assert f"{f}:4: parameters.plant.traction.scale: 3.0:" in err
    assert "traction.scale.value: must be <= 2, got 3" in err
    f = write(camp_dir, "design: lhs\npoints: 10\nparameters:\n"
                        "  sequence.initial.T_load: {min: 0, max: 300}\n")
    err = refused(f, capsys)            # the range's end, against the rig's limits
    assert "parameters.sequence.initial.T_load: 300.0" in err and "limits.T_l.soft" in err
    f = write(camp_dir, "parameters:\n  gains.slip.g_min: {values: [0.06]}\n")
    assert "must be below g_max" in refused(f, capsys)      # a cross-check of the reader


def test_a_design_with_no_point_or_too_many_is_refused(camp_dir, capsys):
    f = write(camp_dir, "parameters:\n  sim.seed: {values: []}\n")
    assert "the design yields no point (parameters.sim.seed has no value)" in refused(f, capsys)
    f = write(camp_dir, "design: random\npoints: 0\nparameters:\n  sim.seed: {min: 1, max: 9}\n")
    assert "the design yields no point" in refused(f, capsys)
    f = write(camp_dir, "max_points: 20\nparameters:\n  sim.seed: {min: 1, max: 5, count: 5}\n"
                        "  plant.traction.scale: {min: 0.6, max: 1.2, count: 5}\n")
    err = refused(f, capsys)
    assert "a grid of 5 x 5 = 25 points, more than max_points = 20" in err


def test_other_refusals_name_their_line(camp_dir, capsys):
    f = write(camp_dir, "desing: grid\n")
    assert f"{f}:3: desing: unknown key 'desing' (did you mean 'design'?)" in refused(f, capsys)
    f = write(camp_dir, "pass: ['max_nu_loded < 0.05']\n")
    assert "did you mean 'max_nu_loaded'" in refused(f, capsys)
    f = write(camp_dir, "pass: ['reason == 1']\n")
    assert "metric 'reason' is text" in refused(f, capsys)
    f = write(camp_dir, "inject: [gross_slp@1.0]\n")
    assert "inject[0]" in refused(f, capsys)
    f = write(camp_dir, "design: grid\npoints: 3\n")
    assert "'points' is for the random and lhs designs" in refused(f, capsys)


def test_an_unreachable_scheduler_is_one_line_before_any_run(camp_dir, capsys, monkeypatch):
    monkeypatch.undo()              # the real engine: it must refuse by itself
    (camp_dir / "tiny.yaml").write_text(SEQ)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                       # nothing listens there now
    f = write(camp_dir, "parameters:\n  sim.seed: {values: [1, 2]}\n")
    err = refused(f, capsys, "--scheduler", f"tcp://127.0.0.1:{port}")
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot reach the scheduler" in err


def test_sequence_paths_name_one_value(tmp_path):
    smoke = loads_yaml((ROOT / "configs/sequences/smoke.yaml").read_text())
    tiny = loads_yaml(SEQ)
    # the one step that sets T_load other than its default, the named step, the index
    assert P.sequence_keys("sequence.T_load", tiny) == ("steps", 2, "ramp", "T_load")
    assert P.sequence_keys("sequence.load step.T_load", smoke) == ("steps", 8, "set", "T_load")
    assert P.sequence_keys("sequence.steps[4].duration", smoke) == ("steps", 4, "ramp", "duration")
    assert P.sequence_keys("sequence.settle.duration", smoke) == ("steps", 5, "hold")
    assert P.sequence_keys("sequence.initial.T_ms", smoke) == ("initial", "T_ms")
    with pytest.raises(P.PathError, match=r"2 steps of sequence 'smoke' set T_load \('load "
                                          r"on', 'load step'\); name one"):
        P.sequence_keys("sequence.T_load", smoke)
    with pytest.raises(P.PathError, match="a ramp step has no 'rat' \\(did you mean 'rate'"):
        P.sequence_keys("sequence.spin up.rat", smoke)


def test_a_changed_file_reads_back_to_the_same_configuration():
    """What a point's changed file is written as (paths.dump) loads to the same objects
    as the file it came from, so a point differs from the base only by its values."""
    from controllers.gains import Gains, load_gains
    from plant.params import load_params
    g = load_gains()
    assert Gains.from_text(P.dump(loads_yaml(g.source_text)), g.path) == g
    p = load_params()
    assert load_params(p.path, text=P.dump(loads_yaml(p.source_text))) == p


def test_points_carry_their_values_and_keys(camp_dir):
    f = write(camp_dir, "parameters:\n  plant.traction.scale: {values: [0.7, 1.0]}\n"
                        "  sequence.T_load: {min: 10, max: 30, count: 3}\n"
                        "inject: [gross_slip@1.5]\npass: ['max_nu < 0.05']\n")
    camp = load_campaign(f)
    pts = camp.points()
    assert [(p.values["plant.traction.scale"], p.values["sequence.T_load"]) for p in pts] == [
        (0.7, 10.0), (0.7, 20.0), (0.7, 30.0), (1.0, 10.0), (1.0, 20.0), (1.0, 30.0)]
    assert len({p.key for p in pts}) == 6 and pts[0].seed == 1
    assert "detection_ms" in camp.metrics and "max_nu" in camp.metrics   # criterion's metric
    assert pts[0].inject == ["gross_slip@1.5"]
    plant = loads_yaml(pts[4].files["plant.yaml"])
    seq = loads_yaml(pts[4].files["sequence.yaml"])
    assert plant["traction"]["scale"]["value"] == 1.0 and seq["steps"][2]["ramp"]["T_load"] == 20.0
    assert pts[0].files["rig.yaml"] == (ROOT / "configs/rig.yaml").read_text()   # untouched
    assert load_campaign(f).points()[3].key == pts[3].key        # the key is the content


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """One campaign read once; the examples below change its design in memory."""
    d = tmp_path_factory.mktemp("c")
    (d / "tiny.yaml").write_text(SEQ)
    f = write(d, "design: lhs\npoints: 2\nparameters:\n"
                 "  plant.traction.scale: {min: 0.5, max: 1.0}\n  sim.seed: {min: 1, max: 4}\n")
    return load_campaign(f, check=False)


@settings(max_examples=60, deadline=None)
@given(design=st.sampled_from(["random", "lhs"]), n=st.integers(1, 40),
       seed=st.integers(0, 2 ** 31), lo=st.floats(0.1, 1.0), width=st.floats(0.0, 1.0),
       log=st.booleans())
def test_random_and_lhs_designs_stay_in_their_ranges(drawn, design, n, seed, lo, width, log):
    hi = min(lo + width, 2.0)
    scale, sim_seed = drawn.params
    camp = dataclasses.replace(drawn, design=design, n_points=n, seed=seed, params=[
        dataclasses.replace(scale, lo=lo, hi=hi, log=log), sim_seed])
    vals = camp.design_values()
    assert len(vals) == n and vals == camp.design_values()          # seeded: the same
    for v in vals:
        s = v["plant.traction.scale"]
        assert lo <= s <= hi and (s == float(f"{s:.6g}") or s in (lo, hi))
        assert isinstance(v["sim.seed"], int) and 1 <= v["sim.seed"] <= 4
    if design == "lhs" and not log and n >= 4 and width > 0.1:
        # a Latin hypercube has one draw in each of n equal strata of every range
        strata = {min(int((v["plant.traction.scale"] - lo) / (hi - lo) * n), n - 1)
                  for v in vals}
        assert len(strata) >= n - 1          # 6-digit rounding may cross a boundary
        if n % 4 == 0:                          # 4 whole numbers over n strata
            assert len({v["sim.seed"] for v in vals}) == 4


def test_the_result_table_survives_a_cut_row_and_reads_back_its_types(tmp_path):
    """results.csv is appended row by row; a row cut by a crash is dropped when the table
    is read again (the point runs again), and every cell reads back as written."""
    from rig.campaign.results import Table
    cols = [("point", "int"), ("key", "str"), ("x", "float"), ("ok", "bool"), ("why", "str")]
    t = Table(tmp_path, cols)
    rows = [{"point": 1, "key": "a", "x": 0.1 + 0.2, "ok": True, "why": "line one\nline two"},
            {"point": 0, "key": "b", "x": None, "ok": False, "why": None}]
    for r in rows:
        t.append(r)
    t.close()
    with open(tmp_path / "results.csv", "a") as f:
        f.write('2,c,1.5,tr')                     # the row being written when it died
    back = Table(tmp_path, cols).load({"a", "b", "c"})
    assert set(back) == {"a", "b"}
    assert back["a"] == {"point": 1, "key": "a", "x": 0.30000000000000004, "ok": True,
                         "why": "line one line two"}
    assert back["b"] == {"point": 0, "key": "b", "x": None, "ok": False, "why": ""}
    assert (tmp_path / "results.csv").read_text().endswith("\n")
    t2 = Table(tmp_path, cols)
    t2.load({"a"})                                # b is not a point of this campaign now
    t2.finish()
    assert [r["key"] for r in t2.sorted_rows()] == ["a"]
    assert "b" in (tmp_path / "results-other.csv").read_text()
    import pyarrow.parquet as pq
    assert pq.read_table(tmp_path / "results.parquet").to_pylist() == [back["a"]]
