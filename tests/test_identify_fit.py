"""rig identify on logs of the simulated rig made with perturbed parameters (the overlays
written by tests/support/identify.py, /plant/truth removed as from a real rig):
the halved traction and the raised spindle friction are found again, a parameter the run
never exercised is reported and left alone, a log of the shipped plant moves nothing
beyond its standard error, and the overlay is what `rig replay` and `rig run` read."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plant.params import default_path, load_params
from rig.cli import main
from rig.identify.recording import read_recording, select
from rig.identify.residual import Problem, simulate
from rig.replay.plant import replay_plant
from support.identify import identify_log, spindles_load_scaled, traction_scaled


def _identify(capsys, *args) -> tuple[int, dict]:
    code = main(["identify", *map(str, args), "--json", "--quiet", "--jobs", "2"])
    return code, json.loads(capsys.readouterr().out)


def _rows(rep: dict) -> dict:
    return {r["name"]: r for r in rep["parameters"]}


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    return identify_log(tmp_path_factory, "nominal")


def test_the_residual_is_the_replays_own(nominal):
    # driven by the commands alone, the fit's model is rig replay --plant's: the same
    # samples and values, so the same nrms (one path, rig.replay.plant)
    rec = read_recording(str(nominal))
    p = load_params()
    sims = [simulate(rec, p, load_params(rec.est_label, text=rec.est_text))[0]]
    prob = Problem([rec], [select(rec, None, None, False)])
    mine = prob.stats(prob.residual(sims))
    theirs = replay_plant(str(nominal), params=p)["channels"]
    for c in ("r_g", "nu", "omega_p", "T_mp", "T_in"):
        assert mine[c]["samples"] == theirs[c]["samples"]
        assert mine[c]["nrms"] == pytest.approx(theirs[c]["nrms"], rel=1e-9)


def test_a_nominal_log_moves_no_parameter_beyond_twice_its_error(nominal, tmp_path, capsys):
    out = tmp_path / "fitted.yaml"
    code, rep = _identify(capsys, nominal, "--fit", "traction", "-o", out)
    moved = []
    for r in rep["parameters"]:
        if r["identifiable"]:
            assert r["se_relative"] is not None and r["se_relative"] > 0
            moved.append((r["name"], abs(math.log(r["factor"])) / r["se_relative"]))
            assert abs(math.log(r["factor"])) <= 2 * r["se_relative"], r
        else:
            assert r["value"] == r["prior"]           # left at its prior, exactly
    assert code == 0 and moved, rep["parameters"]
    # the run never reaches r_g 2.26: the OD curve is reported, not moved
    rows = _rows(rep)
    for name in ("OD.mu_max", "OD.nu_max"):
        assert "not identifiable" in rows[name]["status"]
        assert "does not depend on it" in rows[name]["status"]
    assert any("OD.mu_max is not identifiable" in w for w in rep["warnings"])


@pytest.mark.slow
def test_halved_traction_is_found_and_cuts_the_slip_error_fivefold(tmp_path_factory, tmp_path,
                                                                    capsys):
    log = identify_log(tmp_path_factory, "traction_half", traction_scaled(0.5))
    out = tmp_path / "fitted.yaml"
    code, rep = _identify(capsys, log, "--fit", "traction", "-o", out, "--plot",
                          tmp_path / "fit.png")
    assert code == 0
    rows = _rows(rep)
    for curve in ("LOW", "MED"):                       # the curves the run uses
        r = rows[f"{curve}.mu_max"]
        assert r["identifiable"] and abs(r["factor"] - 0.5) <= 0.025, r
        nu = rows[f"{curve}.nu_max"]                   # not scaled: found again or left
        assert abs(nu["factor"] - 1.0) <= 0.05 if nu["identifiable"] else nu["factor"] == 1.0
    od = rows["OD.mu_max"]
    assert not od["identifiable"] and od["value"] == od["prior"]
    # the overlay: only fitted values, each with its provenance; rig replay reads it
    fitted = load_params(out)
    prior = load_params()
    text = out.read_text()
    nu_fitted = sum(rows[f"{c}.nu_max"]["identifiable"] for c in ("LOW", "MED"))
    # per curve fitted: mu_max, mu_inf and nu_max (they follow mu_max); nothing of OD
    assert "base: default" in text and text.count("source: fitted") == 6
    keys = [ln.split(":")[0].strip() for ln in text.splitlines() if "source: fitted" in ln]
    assert sorted(keys) == ["mu_inf", "mu_inf", "mu_max", "mu_max", "nu_max", "nu_max"]
    assert "    OD:" not in text
    assert text.count("(its ratio to it kept)") == 2 + 2 - nu_fitted
    assert log.name in text and rep["date"] in text and "standard error" in text
    assert "strongest correlation" in text and "residual" in text
    assert fitted.traction.curves[2] == prior.traction.curves[2]
    assert fitted.traction.curves[0].mu_max == pytest.approx(0.5 * 0.09, rel=0.05)
    before = replay_plant(str(log), params=prior)["channels"]["nu"]["nrms"]
    after = replay_plant(str(log), params=fitted)["channels"]["nu"]["nrms"]
    assert before >= 5 * after, (before, after)
    assert rep["replay"][0]["channels"]["nu"]["after"] == pytest.approx(after)
    assert main(["replay", str(log), "--plant", "--params", str(out), "--quiet"]) == 0
    # the model-free traction points: mu of the halved curves, not of the shipped ones
    pts = rep["traction_points"]
    assert len(pts) >= 4
    for pt in pts:
        assert abs(pt["mu"] - pt["mu_fitted"]) < abs(pt["mu"] - pt["mu_prior"])
    for png in rep["plots"]:
        assert open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()


@pytest.mark.slow
def test_raised_spindle_friction_is_found(tmp_path_factory, tmp_path, capsys):
    log = identify_log(tmp_path_factory, "spindles_raised", spindles_load_scaled(1.4))
    out = tmp_path / "fitted.yaml"
    code, rep = _identify(capsys, log, "--fit", "friction", "-o", out)
    assert code == 0
    rows = _rows(rep)
    for e in ("spindle_p", "spindle_s"):
        r = rows[f"{e}.load_c"]
        assert r["identifiable"] and abs(r["factor"] / 1.4 - 1) <= 0.10, r
    fitted = load_params(out)
    for e in ("spindle_p", "spindle_s"):             # the static level moved along
        f = fitted.friction[e]
        assert f.load_s / f.load_c == pytest.approx(0.07 / 0.05)
    assert rep["cost"]["after"] < 0.1 * rep["cost"]["before"]


def test_the_prior_may_be_an_overlay(nominal, tmp_path, capsys):
    # --params OVERLAY: the fit starts there and the new overlay is based on it
    prior = tmp_path / "prior.yaml"
    prior.write_text("overlay: {base: default}\ntraction:\n  curves:\n    MED:\n"
                     "      mu_max: {value: 0.095, unit: '1', source: estimate}\n")
    out = tmp_path / "fitted.yaml"
    code, rep = _identify(capsys, nominal, "--fit", "MED.mu_max", "--params", prior, "-o", out,
                          "--max-steps", "3", "--to", "9")
    assert code == 0
    row = _rows(rep)["MED.mu_max"]
    assert row["prior"] == 0.095 and row["identifiable"]
    assert row["factor"] == pytest.approx(0.1 / 0.095, rel=0.02)   # back to the log's 0.1
    assert f"base: {prior.resolve()}" in out.read_text()
    p = load_params(out)
    assert p.traction.curves[1].mu_max == pytest.approx(row["value"])
    assert p.traction.curves[0] == load_params(default_path()).traction.curves[0]
    assert np.isfinite(rep["cost"]["after"]) and rep["cost"]["after"] <= rep["cost"]["before"]


@pytest.mark.slow
def test_one_scale_on_steady_windows(tmp_path_factory, tmp_path, capsys):
    # the paper's question put directly: one factor on every curve, fitted on the steady
    # segments between 2 s and 12 s only
    log = identify_log(tmp_path_factory, "traction_half", traction_scaled(0.5))
    out = tmp_path / "fitted.yaml"
    code, rep = _identify(capsys, log, "--fit", "traction-scale", "--steady", "--from", "2",
                          "--to", "12", "-o", out)
    assert code == 0 and rep["window"] == {"from": 2.0, "to": 12.0, "steady": True}
    row = _rows(rep)["traction.scale"]
    assert row["prior"] == 1.0 and row["value"] == pytest.approx(0.5, rel=0.02)
    every = load_params(out).traction.curves
    for c, c0 in zip(every, load_params().traction.curves):   # all six entries scaled
        assert c.mu_max / c0.mu_max == pytest.approx(row["value"])
        assert c.mu_inf / c0.mu_inf == pytest.approx(row["value"])
    full = rep["channels"]["nu"]["before"]["samples"]
    assert 0 < full < 0.5 * 13597              # the steady windows only
