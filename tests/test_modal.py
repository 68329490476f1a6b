"""The paper's modal figures (sections 3.3-3.4) from the plant parameters, and `rig plant`.

The fitted parameters (plant/fit.py) put every frequency the paper gives within 0.6 % of
it (the undamped modes 0.03-0.5 %, the rigid-belt limits 0.07-0.2 %, the coupled tracks
0.02-0.6 %, the real pair's meeting point 0.01 %); the tests hold them to 1 % (REL): 5 %
more J_p, J_s, J_ms, J_ring_s or J_spindle moves a mode by 1.0-1.9 % and fails (the motors'
J_d, J_l and the servo's J_mp move none by more than the model's own 0.5 %).
The one figure the model reaches less closely is the 21 Hz mode at the end of its
coupling track, 21.27 Hz (1.3 %; the paper: "hardly moves"), held to 2 %."""
import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.linalg

import rig.cli
from plant.kinematics import IDX
from plant.linear import SPRINGS, assemble
from plant.modal import coupling_track, locus, real_pair_merge, rigid_belt_modes, undamped_modes
from plant.params import load_params

P = load_params()
LM = assemble(P, 1.0)
MODES = undamped_modes(lm=LM)
PAPER_HZ = (6.9, 21.0, 24.9, 48.9, 75.7)          # section 3.3
REL = 0.01                                         # module docstring


def _share(i, spring):
    return MODES.energy[MODES.rigid + i][SPRINGS.index(spring)]


def test_undamped_eigenfrequencies_at_r_g_1():
    assert MODES.rigid == 3                                         # two shafts + actuation
    low = MODES.elastic_hz[MODES.elastic_hz < 100]
    assert len(low) == 5 and int(np.sum(MODES.hz >= 100)) == 4      # four translating modes
    for f, target in zip(low, PAPER_HZ):
        assert f == pytest.approx(target, rel=REL)


def test_mode_shapes_of_section_3_3():
    largest = [SPRINGS[int(np.argmax(np.abs(MODES.energy[MODES.rigid + i])))] for i in range(5)]
    assert largest[1:] == ["worm", "converter", "driveshaft", "chain"]
    # 6.9 Hz: secondary chain with thrust bearings, belt and pulley bending
    actuation = sum(abs(_share(0, s)) for s in ("chain", "belt", "bearing_p", "bearing_s",
                                                  "bending_p", "bending_s"))
    assert actuation > 0.99 and abs(_share(0, "chain")) > 0.2
    assert min(abs(_share(0, s)) for s in ("belt", "bearing_p", "bearing_s", "bending_p")) > 0.02
    assert abs(_share(1, "converter")) > 0.02                       # 21 Hz: also the converter
    for i in range(len(MODES.hz)):                                  # shares are normalised
        if i >= MODES.rigid:
            assert np.abs(MODES.energy[i]).sum() == pytest.approx(1.0)



def test_rigid_actuation_mode_primary_servo_moves_both_pulleys():
    """Section 3.3: the third rigid-body mode is 'the primary servo moves both pulleys':
    the clamping ring (theta_ars, so M_s) stands still, the sheaves move oppositely."""
    N = MODES.shapes[:, :MODES.rigid]
    c = scipy.linalg.null_space(N[[IDX["theta_p"], IDX["theta_s"]], :])
    assert c.shape[1] == 1
    v = (N @ c)[:, 0]
    assert abs(v[IDX["theta_mp"]]) > 0
    assert abs(v[IDX["theta_ars"]]) < 1e-6 * abs(v[IDX["theta_arp"]])
    assert v[IDX["x_p"]] == pytest.approx(-v[IDX["x_s"]], rel=1e-6)


def test_belt_rigid_limit_frequencies():
    belt = rigid_belt_modes(LM)
    low = belt[(belt > 0.5) & (belt < 100)]
    assert low[3] == pytest.approx(32.7, rel=REL) and low[4] == pytest.approx(68.9, rel=REL)


@pytest.mark.parametrize("start,end,rel", [(24.9, 32.7, REL), (75.7, 68.9, REL),
                                           (6.9, 6.9, REL), (21.0, 21.0, 0.02)])
def test_belt_coupling_moves_the_modes(start, end, rel):
    """Section 3.4: 24.9 -> 32.7 Hz, 75.7 -> 68.9 Hz; 6.9 and 21.0 Hz hardly move."""
    path = coupling_track(LM, start)
    assert path[0][1].imag / (2 * math.pi) == pytest.approx(start, rel=REL)
    assert path[-1][0] == math.inf
    assert path[-1][1].imag / (2 * math.pi) == pytest.approx(end, rel=rel)


def test_the_chain_mode_drops_through_the_epicyclic_mass_coupling():
    """Without the secondary epicyclic inertias that couple theta_s and theta_ars
    (eqs 5-8), tying theta_s to the primary leaves the chain mode where it was."""
    bare = dataclasses.replace(P, inertia=dataclasses.replace(
        P.inertia, J_sun=1e-8, J_spindle=1e-8, J_planet=1e-8, m_planet=0.0, J_carrier=1e-8))
    lm = assemble(bare, 1.0)
    f0 = undamped_modes(lm=lm).elastic_hz[4]
    f1 = rigid_belt_modes(lm)[6]
    assert abs(f1 / f0 - 1) < 0.01
    assert rigid_belt_modes(LM)[6] / MODES.elastic_hz[4] < 0.95


def test_real_pair_meets_near_11_hz():
    c, s = real_pair_merge(LM)
    assert c > 0 and s < 0
    assert abs(s) / (2 * math.pi) == pytest.approx(11.0, rel=REL)


def test_locus_over_slip_rhp_where_traction_falls():
    """nu 4 % -> 0 % at r_g0 = 1, omega_p0 = 100 rad/s, T_s0 = 200 N m (Figure 5)."""
    pts = locus(P)
    assert pts[0].nu == pytest.approx(0.04) and pts[-1].nu == 0.0
    assert pts[0].c_br < 0                                  # mu' < 0 beyond the maximum
    for p in pts:
        unstable = bool(np.any(p.poles.real > 1e-6))
        assert unstable == (p.c_br < 0), (p.nu, p.c_br)
    end = pts[-1].poles
    hz = end.imag[end.imag > 0] / (2 * math.pi)
    for target, rel in ((32.7, REL), (68.9, REL), (6.9, REL), (21.0, 0.02)):
        assert np.min(np.abs(hz / target - 1)) < rel, target
    assert len(end) == 22 and all(len(p.poles) == 24 for p in pts[:-1])


def test_modes_at_other_ratios():
    for r in (0.5, 2.26):
        m = undamped_modes(P, r)
        assert m.rigid == 3 and int(np.sum(m.elastic_hz < 100)) == 5


def _cli(capsys, *argv):
    code = rig.cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_modes_json(capsys):
    code, out, _ = _cli(capsys, "plant", "modes", "--json")
    assert code == 0
    d = json.loads(out)
    assert set(d) == {"ratio", "undamped_hz", "rigid_body_modes"}
    assert d["ratio"] == 1.0 and d["rigid_body_modes"] == 3
    assert len(d["undamped_hz"]) == 9 and d["undamped_hz"] == sorted(d["undamped_hz"])
    assert d["undamped_hz"][:5] == pytest.approx(list(PAPER_HZ), rel=REL)
    code, out, _ = _cli(capsys, "plant", "modes", "--ratio", "2.0", "--json")
    assert json.loads(out)["ratio"] == 2.0


def test_cli_locus_json(capsys):
    code, out, _ = _cli(capsys, "plant", "locus", "--json", "--omega-p", "150", "--torque", "100")
    assert code == 0
    d = json.loads(out)
    assert isinstance(d, list) and d[0]["nu"] == pytest.approx(0.04) and d[-1]["nu"] == 0.0
    assert all(set(p) == {"nu", "poles"} for p in d)
    assert all(a["nu"] > b["nu"] for a, b in zip(d, d[1:]))
    assert all(len(z) == 2 and all(isinstance(x, float) for x in z) for p in d for z in p["poles"])


def test_cli_table_and_refusals(capsys):
    code, out, _ = _cli(capsys, "plant", "modes")
    assert code == 0 and "converter" in out and "rigid-body" in out
    code, out, err = _cli(capsys, "plant", "modes", "--ratio", "7")
    assert code == 2 and err.count("\n") == 1 and "--ratio" in err
    code, _, err = _cli(capsys, "plant", "locus", "--torque", "-5")
    assert code == 2 and "--torque" in err


def test_cli_plots(capsys, tmp_path):
    for what in ("modes", "locus", "traction"):
        png = tmp_path / f"{what}.png"
        code, _, _ = _cli(capsys, "plant", what, "--plot", str(png))
        assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_fit_reproduces_the_yaml_values():
    """plant/fit.py is the provenance of the fitted values: rerunning it gives them."""
    from plant.fit import FREE, fit
    values, figures = fit()
    for name, value in values.items():
        section = getattr(P, FREE[name][0])
        assert getattr(section, name) == pytest.approx(value, rel=2e-3), name
    assert figures["rigid"] == 3 and figures["high"] == 4
