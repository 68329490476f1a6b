"""`rig report` (rig/report/) and `rig run --report`: one self-contained HTML file per run.

The page is opened in headless Chromium (Debian's chromium; the test skips, saying why,
where it is not installed): a screenshot that is not blank, the headings in the DOM, every
image decoded. Its figures are checked against the same figures computed here from the
log by an independent reading (the mcap package's reader, json, numpy; the run's own
rig.yaml read with yaml). A cut-short log gives a report of what could be read, with the
problem listed; an existing output file is refused without --force.
"""
from __future__ import annotations

import functools
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SMOKE = str(REPO / "configs/sequences/smoke.yaml")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
HEADINGS = ["Summary", "Steps", "Faults and warnings", "Key figures", "Figure 8", "Figure 9",
            "Configuration", "Problems reading the log"]


def rig(*argv, timeout=180):
    return subprocess.run([sys.executable, "-m", "rig.cli", *argv], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def report_data(html: str) -> dict:
    m = re.search(r"<script type=.application/json. id=.report-data.>(.*?)</script>", html, re.S)
    return json.loads(m.group(1))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The smoke sequence with one corrupted SHAFT_SPEED frame (a tolerated fault: one
    frame rejected, a warning), and --report."""
    d = tmp_path_factory.mktemp("report")
    log = d / "smoke.mcap"
    p = rig("run", SMOKE, "--fast", "--quiet", "--log", str(log), "--report",
            "--inject", "corrupt_single@5")
    assert p.returncode == 0, p.stderr
    html = (d / "smoke.html").read_text()
    assert f"report: {d / 'smoke.html'}" in p.stdout
    return {"dir": d, "log": log, "html": html, "data": report_data(html)}


@functools.lru_cache(maxsize=2)
def independent(log: Path) -> dict:
    """The report's key figures from the log, read with the mcap package and numpy, by
    their definitions in docs/report.md."""
    from mcap.reader import make_reader
    cols: dict = {}
    with open(log, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        rig_yaml = next(a for a in r.iter_attachments() if a.name == "rig.yaml").data
        for _, ch, m in r.iter_messages(topics=["/rig/sensors", "/rig/commands", "/rig/timing",
                                                "/rig/controllers", "/plant/truth", "/rig/events"]):
            cols.setdefault(ch.topic, []).append((m.log_time, json.loads(m.data)))
    cfg = yaml.safe_load(rig_yaml)
    omega_min = cfg["limits"]["nu"].get("omega_min", 10.0)
    torque_min = cfg["safe_stop"]["shaft_torque_zero_Nm"]
    state = {t: m["state"] for t, m in cols["/rig/commands"]}

    def num(x):
        return np.nan if x is None else x
    sen = cols["/rig/sensors"]
    run_t = {t for t, _ in sen if state.get(t) == "RUNNING"}
    loaded_t = {t for t, m in sen if t in run_t and abs(num(m["omega_p"])) >= omega_min
                and max(abs(num(m["T_in"])), abs(num(m["T_ds"]))) >= torque_min}
    nu = np.array([abs(m["nu"]) for t, m in sen if t in loaded_t and m["nu"] is not None])
    fs = np.array([m["F_s_est"] for t, m in sen if t in run_t and m["F_s_est"] is not None])
    tru = cols["/plant/truth"]
    nu_sim = np.array([abs(m["nu"]) for t, m in tru if t in loaded_t and m["nu"] is not None])
    fs_sim = np.array([m["F_s"] for t, m in tru if t in run_t and m["F_s"] is not None])
    w = [(t, m["W_slip"]) for t, m in tru if m["W_slip"] is not None]
    w_run = sum(b - a for (_, a), (t, b) in zip(w, w[1:]) if t in run_t)
    r_g = {t: m["r_g"] for t, m in sen}
    e = np.array([m["r_g_ref"] - r_g[t] for t, m in cols["/rig/controllers"]
                  if t in run_t and abs(m["r_g_dot_ref"]) > 1e-9])
    lat = np.array([m["lateness_us"] for _, m in cols["/rig/timing"]], dtype=float)
    rx = next(c.id for c in summary.channels.values() if c.topic == "/can/rx")
    return {
        "nu_loaded.max": nu.max(), "nu_loaded.mean": nu.mean(),
        "nu_loaded_sim.max": nu_sim.max(), "nu_loaded_sim.mean": nu_sim.mean(),
        "F_s_running.max": fs.max(), "F_s_running.mean": fs.mean(),
        "F_s_running_sim.max": fs_sim.max(), "F_s_running_sim.mean": fs_sim.mean(),
        "slip_work.run_J": w[-1][1] - w[0][1], "slip_work.running_J": w_run,
        "r_g_tracking.rms": float(np.sqrt(np.mean(e * e))), "r_g_tracking.max_abs": np.abs(e).max(),
        "loop.lateness_us.p50": np.percentile(lat, 50), "loop.lateness_us.p99": np.percentile(lat, 99),
        "loop.lateness_us.max": lat.max(),
        "loop.overruns": cols["/rig/timing"][-1][1]["overruns"],
        "loop.missed": cols["/rig/timing"][-1][1]["missed"],
        "frames.received": summary.statistics.channel_message_counts[rx],
        "events": [m for _, m in cols["/rig/events"]],
    }


def lookup(data: dict, key: str):
    x = data["figures"]
    for k in key.split("."):
        x = x[k]
    return x


def test_the_reports_figures_are_the_logs(run):
    """Each key figure (in the page's data and in its table cell) equals the independent
    reading of the log."""
    ref = independent(run["log"])
    data = run["data"]
    cells = dict(re.findall(r'data-key="([^"]+)">([^<]+)<', run["html"]))
    for key, want in ref.items():
        if key == "events":
            continue
        got = lookup(data, key)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), key
        shown = float(cells[key].replace("&ndash;", "nan"))
        scale = 100 if key.startswith("nu_") else 1                 # |nu| is shown in %
        assert shown == pytest.approx(want * scale, rel=5e-3, abs=0.06), key
    assert ref["nu_loaded.max"] > 0 and ref["slip_work.run_J"] > 0 and ref["r_g_tracking.rms"] > 0


def test_the_report_says_what_ran_and_how_it_ended(run):
    data, ref = run["data"], independent(run["log"])
    assert data["outcome"]["ok"] and data["outcome"]["reason"] == "sequence completed, rig SAFE"
    assert data["run"]["sequence"] == "smoke" and data["run"]["version"]
    steps = [e["text"] for e in ref["events"] if e["level"] == "sequence"]
    started = [s for s in steps if s.endswith("started") and s.startswith("step ")]
    assert len(data["steps"]) == len(started) == 13
    durations = [float(m.group(1)) for s in steps for m in [re.search(r"completed after ([0-9.]+) s", s)] if m]
    assert [s["duration_s"] for s in data["steps"]] == durations
    assert all(s["status"] == "completed" for s in data["steps"])
    warned = [e["text"] for e in ref["events"] if e["level"] in ("warning", "fault", "inject")]
    assert [e["text"] for e in data["events"]] == warned and warned     # the injected fault
    frames = data["figures"]["frames"]
    assert frames["rejected"]["checksum"] == 1 and frames["rejected_total"] == 1
    for name in ("rig.yaml", "controllers.yaml", "plant.yaml", "sequence.yaml"):
        assert f"<summary>{name} " in run["html"]
    assert data["problems"] == []


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian package "
                    "chromium; .ci/run installs it): the report is not rendered")
def test_the_report_renders_in_a_browser_without_network(run, tmp_path):
    page = run["dir"] / "smoke.html"
    assert "http://" not in run["html"] and "https://" not in run["html"]   # nothing to fetch
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "shot.png"
    subprocess.run(flags + [f"--screenshot={shot}", "--window-size=1280,2600", page.as_uri()],
                   capture_output=True, timeout=120, check=True)
    dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    for h in HEADINGS:
        assert re.search(rf"<h2[^>]*>{re.escape(h)}</h2>", dom), h
    rendered = re.findall(r'data-rendered="(\d+)x(\d+)"', dom)
    assert len(rendered) == 2 and all(int(w) > 500 and int(h) > 300 for w, h in rendered)
    assert 'data-loaded="1"' in dom
    import matplotlib.image as mpimg
    img = mpimg.imread(str(shot))[..., :3]
    assert img.shape[0] >= 2000 and img.shape[1] >= 1200
    colours = np.unique((img.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    inked = np.mean(np.any(img < 0.9, axis=2))
    assert len(colours) > 100 and inked > 0.05                          # plots and text drawn


def test_a_cut_short_log_gives_the_report_of_what_was_read(run, tmp_path, capsys):
    from rig.cli import main
    data = run["log"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 6 // 10])
    assert main(["report", str(cut)]) == 0
    err = capsys.readouterr().err
    html = (tmp_path / "cut.html").read_text()
    rep = report_data(html)
    assert any("truncated" in x for x in rep["problems"]) and "truncated" in err
    assert "<h2 id='problems'>Problems reading the log</h2>\n<ul><li>" in html
    assert not rep["outcome"]["ok"] and "is not in the log" in rep["outcome"]["reason"]
    assert rep["steps"] and "Figure 8" in html and "data:image/png;base64," in html
    assert rep["complete"] is False


def test_an_existing_report_is_not_overwritten_without_force(run, tmp_path, capsys):
    from rig.cli import main
    out = tmp_path / "r.html"
    out.write_text("an earlier report")
    assert main(["report", str(run["log"]), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and len(err.splitlines()) == 1
    assert out.read_text() == "an earlier report"
    assert main(["report", str(run["log"]), "-o", str(out), "--force"]) == 0
    assert "<h1>Run report: smoke</h1>" in out.read_text()
    capsys.readouterr()
    assert main(["report", str(tmp_path / "none.mcap")]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1
