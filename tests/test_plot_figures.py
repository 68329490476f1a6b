"""What the plots and the plant tables show an engineer: the same legend names in `rig
plot` and the plant replay's plot, the run's events and faults on the time axis, peaks
kept when a long log is thinned, progress while a log is read, a colour bar where colour
carries a value, the traction picture at the sequences' LOW, MED, OD, and tables with
their units (rig/commands/plot.py, rig/commands/plant.py, rig/commands/replay.py)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import rig.commands.plot as plot
from rig.cli import main
from support.replay import sim_log


@pytest.fixture(scope="module")
def estop_log(tmp_path_factory):
    """A short run ended by the e-stop button at 2.0 s."""
    return sim_log(tmp_path_factory, "estop", ("estop_button@2.0",), ok=False)


@pytest.fixture
def figures(monkeypatch):
    """The matplotlib figures the commands save, kept open for the test to read."""
    kept = []

    def keep(plt, fig, out, dpi=110):
        fig.savefig(out, dpi=40)
        kept.append(fig)
    monkeypatch.setattr(plot, "save_png", keep)
    import rig.commands.plant as plant
    monkeypatch.setattr(plant, "save_png", keep)
    yield kept
    import matplotlib.pyplot as plt
    for f in kept:
        plt.close(f)


def _legends(fig) -> list[set]:
    return [{t.get_text() for t in a.get_legend().get_texts()} if a.get_legend() else set()
            for a in fig.axes]


def test_rig_plot_and_the_replay_plot_name_their_lines_alike(estop_log, tmp_path, figures):
    assert main(["plot", str(estop_log), "-o", str(tmp_path / "p.png"), "--quiet"]) == 0
    assert main(["replay", str(estop_log), "--plant", "--plot", str(tmp_path / "r.png"),
                 "--quiet"]) == 0
    fig8, _, replay = figures
    own, rep = _legends(fig8), _legends(replay)
    assert {"T_in measured", "T_s measured (from T_ds)", "T_p simulated (belt)",
            "T_s simulated (belt)"} <= own[4]
    assert {"T_in measured", "T_in simulated", "T_s measured (from T_ds)",
            "T_s simulated (from T_ds)"} <= rep[4]
    for a, b in zip(own, rep):            # a measured line has one name in both plots
        assert {x for x in a if "measured" in x} == {x for x in b if "measured" in x}
    assert {"T_mp measured", "T_mp command"} <= own[2] and "T_mp simulated" in rep[2]


def test_the_runs_events_and_its_fault_are_on_the_time_axis(estop_log, tmp_path, figures):
    from rig.log import read_log
    assert main(["plot", str(estop_log), "-o", str(tmp_path / "p.png"), "--quiet"]) == 0
    ax = figures[0].axes
    events = [(t * 1e-9, m["level"], m["text"]) for _, t, m in
              read_log(estop_log, topics=("/rig/events",))]
    t0 = min(t for _, t, _ in read_log(estop_log, topics=plot.TOPICS))   # the plot's 0
    fault = next(t for t, level, _ in events if level == "fault") - t0 * 1e-9
    labels = {part: t.xy[0] for t in ax[0].texts for part in t.get_text().split(",")}
    assert labels["E-STOP"] == pytest.approx(fault)                  # (one label with
    assert labels["inject: estop_button"] == pytest.approx(fault)    # the injection's)
    assert "1" in labels and "4" in labels                            # the steps
    lines = [ln.get_xdata()[0] for ln in ax[5].lines if len(set(ln.get_xdata())) == 1]
    assert any(x == pytest.approx(fault) for x in lines)             # on every panel


def test_thinning_keeps_every_peak_and_the_progress_counts_the_log(estop_log):
    t = np.arange(100_000) * 1e-3
    y = np.sin(t)
    y[51_234] = 9.0                       # a one-sample spike
    y[77_000] = np.nan
    tt, yy = plot.thin(t, y, 4000)
    assert len(tt) <= 4100 and np.nanmax(yy) == 9.0 and tt[np.nanargmax(yy)] == t[51_234]
    assert np.all(np.diff(tt) > 0)

    class Seen:
        def __init__(self):
            self.done, self.closed = [], False

        def update(self, s):
            self.done.append(s)

        def close(self):
            self.closed = True
    seen = Seen()
    s = plot.load_series(str(estop_log), fields=plot.FIELDS, problems=[], progress=seen)
    assert seen.closed and seen.done == sorted(seen.done)
    assert seen.done[-1] == pytest.approx(s["/rig/sensors"]["log_t"][-1], abs=0.05)


def test_the_locus_picture_has_a_colour_bar_and_the_traction_picture_the_sequences_ratios(
        tmp_path, figures, capsys):
    assert main(["plant", "locus", "--plot", str(tmp_path / "l.png")]) == 0
    assert main(["plant", "traction", "--plot", str(tmp_path / "t.png")]) == 0
    out = capsys.readouterr().out
    assert f"rig plant locus: wrote {tmp_path / 'l.png'} (Figure 5)" in out
    assert f"rig plant traction: wrote {tmp_path / 't.png'} (Figure 4)" in out
    locus, traction = figures
    bar = [a for a in locus.axes if a.get_ylabel() == "slip nu [%]"]
    assert len(bar) == 1
    names = _legends(traction)[0]
    assert {"LOW (r_g = 0.5): the model", "MED (r_g = 1): the model",
            "OD (r_g = 2.2): the model", "r_g = 0.4: the paper's Figure 4 LOW"} <= names


def test_plant_tables_have_their_units_and_follow_each_mode_over_slip(capsys):
    from plant.modal import locus
    from plant.params import load_params
    from rig.commands.plant import BAND_HZ, RIGID, track_modes
    assert main(["plant", "modes"]) == 0
    head = capsys.readouterr().out.splitlines()[1].split()
    assert head[:2] == ["f", "[Hz]"] and head[-2:] == ["converter", "driveshaft"]
    assert main(["plant", "locus"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[2].split()[:3] == ["[%]", "[N", "m"] and "f [Hz] Re [1/s]" in rows[2]
    assert len(rows) == 3 + 41
    # each column is one mode: the actuation mode (6.9 Hz), the worm mode (21 Hz) and the
    # chain mode (69-75 Hz) each stay in one column at every slip, while poles come and go
    # around them (a column per rank of frequency would shift them whenever a pair splits)
    pts = locus(load_params(), 1.0, 100.0, 200.0)
    tracks = [[None if x is None or not RIGID < abs(x) < 2 * math.pi * BAND_HZ
               else x.imag / (2 * math.pi) for x in t] for t in track_modes(pts)]
    for lo, hi in ((6.8, 7.0), (20.9, 21.4), (68.0, 76.0)):
        held = [t for t in tracks if all(f is not None and lo <= f <= hi for f in t)]
        assert len(held) == 1, (lo, hi)
    rows_hz = [[c for c in ln.split("|")[1:]] for ln in rows[3:]]
    assert all(len(r) == len(tracks) for r in rows_hz)


def test_replay_plant_prints_nu_in_percent_with_units(estop_log, capsys):
    assert main(["replay", str(estop_log), "--plant", "--quiet", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert main(["replay", str(estop_log), "--plant", "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == ["channel", "unit", "rms"]
    nu = next(ln.split() for ln in lines if ln.split()[0] == "nu")
    assert nu[1] == "%" and float(nu[2]) == pytest.approx(100 * rep["channels"]["nu"]["rms"],
                                                          rel=1e-3)
    omega = next(ln.split() for ln in lines if ln.split()[0] == "omega_p")
    assert omega[1] == "rad/s"
