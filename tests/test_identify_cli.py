"""rig identify refuses bad input with one line and exit 2 before any fitting: an unknown
group, a log without the channels a group needs (or without its commands), logs of
different rig configurations, an empty window, missing arguments; --list shows the
groups."""
from __future__ import annotations

import json

import pytest

from rig.cli import main
from support.identify import log_copy
from support.replay import sim_log


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    """A short log of the shipped plant (the replay tests' own, 4 s): every refusal
    comes before any fitting."""
    return sim_log(tmp_path_factory)


def _refused(capsys, *args) -> str:
    assert main(["identify", *map(str, args), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("rig identify: ")
    return err[0]


def test_unknown_group_and_clashing_groups(nominal, tmp_path, capsys):
    out = tmp_path / "f.yaml"
    line = _refused(capsys, nominal, "--fit", "traction,grip", "-o", out)
    assert "unknown group or parameter 'grip'" in line and "traction-scale" in line
    line = _refused(capsys, nominal, "--fit", "traction-scale,MED.mu_max", "-o", out)
    assert "both set the level of mu" in line
    assert not out.exists()


def test_a_log_without_what_a_group_needs(nominal, tmp_path, capsys):
    out = tmp_path / "f.yaml"
    no_torque = log_copy(nominal, tmp_path / "no_torque.mcap",
                         drop_fields={"/rig/sensors": ("T_mp_act", "T_ms_act")})
    line = _refused(capsys, no_torque, "--fit", "drives", "-o", out)
    assert str(no_torque) in line and "no T_mp_act" in line and "'drives' needs" in line
    no_slip = log_copy(nominal, tmp_path / "no_slip.mcap", drop_fields={"/rig/sensors": ("nu",)})
    line = _refused(capsys, no_slip, "--fit", "traction", "-o", out)
    assert "no nu in its /rig/sensors" in line
    no_commands = log_copy(nominal, tmp_path / "no_tx.mcap", drop_topics=("/can/tx",))
    line = _refused(capsys, no_commands, "--fit", "traction", "-o", out)
    assert "no /can/tx in the log" in line
    no_motion = log_copy(nominal, tmp_path / "no_motion.mcap",
                         drop_fields={"/rig/sensors": ("omega_ms",)})
    line = _refused(capsys, no_motion, "--fit", "friction", "-o", out)
    assert "no omega_ms" in line and "--follow 0" in line
    assert not out.exists()


def test_logs_of_different_rig_configurations_are_not_mixed(nominal, tmp_path, capsys):
    from rig.replay import ReplayLog
    rig_yaml = ReplayLog(nominal).attachments["rig.yaml"].text
    assert "stall_ms: 50" in rig_yaml
    other = log_copy(nominal, tmp_path / "other.mcap",
                     attachments={"rig.yaml": rig_yaml.replace("stall_ms: 50", "stall_ms: 40")})
    line = _refused(capsys, nominal, other, "--fit", "traction", "-o", tmp_path / "f.yaml")
    assert str(other) in line and "another rig configuration" in line and "rig.yaml" in line
    # the same configuration laid out differently is the same rig
    same = log_copy(nominal, tmp_path / "same.mcap",
                    attachments={"rig.yaml": "# a comment\n" + rig_yaml})
    from rig.identify.recording import read_recording
    from rig.identify.run import _same_rig
    _same_rig([read_recording(str(nominal)), read_recording(str(same))])


def test_windows_and_arguments(nominal, tmp_path, capsys):
    out = tmp_path / "f.yaml"
    assert "the window (--from, --to, --steady) holds none" in _refused(capsys, nominal, "--fit", "traction", "-o", out,
                                           "--from", "100")
    assert "the window is empty" in _refused(capsys, nominal, "--fit", "traction", "-o", out,
                                             "--from", "5", "--to", "4")
    assert "--fit GROUPS is needed" in _refused(capsys, nominal, "-o", out)
    assert "-o FITTED.yaml is needed" in _refused(capsys, nominal, "--fit", "traction")
    assert "no LOG given" in _refused(capsys, "--fit", "traction", "-o", out)
    assert "unknown channel 'speed'" in _refused(capsys, nominal, "--fit", "traction", "-o",
                                                 out, "--channels", "nu,speed")
    assert "expected CHANNEL=NUMBER" in _refused(capsys, nominal, "--fit", "traction", "-o",
                                                 out, "--weight", "nu=much")
    not_a_log = tmp_path / "not_a_log.mcap"
    not_a_log.write_text("steps: []\n")
    assert "not an MCAP file" in _refused(capsys, not_a_log, "--fit", "traction", "-o", out)
    bad = tmp_path / "bad.yaml"
    bad.write_text("overlay: {base: default}\ntraction: {curvez: 1}\n")
    line = _refused(capsys, nominal, "--fit", "traction", "-o", out, "--params", bad)
    assert f"{bad}:2: traction.curvez: not in the base file" in line


def test_list_shows_every_group(capsys):
    assert main(["identify", "--list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    groups = {r["group"] for r in rows}
    assert groups == {"traction", "traction-scale", "traction-shape", "friction",
                      "friction-static", "drives"}
    names = {r["name"] for r in rows}
    assert {"LOW.mu_max", "OD.nu_max", "traction.scale", "spindle_s.load_c", "worm.Fc",
            "gears_s.Fs", "servo_mp.tau"} <= names
    for r in rows:
        lo, hi = r["bounds"]
        assert lo <= r["prior"] <= hi
