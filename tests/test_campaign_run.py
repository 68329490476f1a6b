"""Campaigns that run (rig campaign, rig replay --controllers LOG...): on the default
LocalCluster every row is the point run alone; a real scheduler with two worker
processes loses nothing when one is SIGKILLed; Ctrl-C and a rerun resume; a replay
campaign with a changed gain names exactly the logs whose commands change.

One 8-point campaign (traction scale x load x clamping mode, a 3 s sequence written
here) is run once on the LocalCluster (module fixture) and is the reference table of the
other tests. The numba cache is the source tree's (tests/conftest.py builds it first),
so the worker processes load the compiled plant instead of compiling it.
"""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.campaign import metrics as M
from rig.campaign.engine import Task, run_tasks
from rig.campaign.point import run_point
from rig.campaign.spec import load_campaign
from rig.cli import main
from support.campaign import SHORT_SEQ as SEQ

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = """name: short
sequence: short.yaml
parameters:
  plant.traction.scale: {values: [0.7, 1.0]}
  sequence.T_load: {values: [10, 30]}
  sequence.initial.clamp_mode: {values: [open_loop, slip]}
metrics: [completed, reason, max_nu_loaded, mean_F_s, slip_work, r_g_error_max, max_T_mp]
pass: ["completed == 1", "max_nu_loaded < 0.005"]
"""
# the 4 slip-control points of CAMPAIGN: the same files, so the same keys and rows
SUBSET = CAMPAIGN.replace("values: [open_loop, slip]", "values: [slip]")
VOLATILE = ("run_s", "cpu_s", "wall_s", "worker", "log")   # where and how fast, not what
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def rows(d: Path) -> list[dict]:
    with open(d / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def stable(table: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in table]


def same_rows(table: list[dict], reference: list[dict]) -> bool:
    """The rows of ``table`` are the reference's rows of the same keys (the point index
    is the position in its own campaign)."""
    ref = {r["key"]: r for r in stable(reference)}
    return len(table) > 0 and all(
        {k: v for k, v in r.items() if k != "point"} ==
        {k: v for k, v in ref.get(r["key"], {}).items() if k != "point"} for r in stable(table))


def wait_rows(d: Path, n: int, proc, timeout: float = 240.0) -> int:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if (d / "results.csv").exists():
            k = len(rows(d))
            if k >= n:
                return k
        if proc.poll() is not None:
            raise AssertionError(f"the campaign ended early: {proc.returncode} "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.2)
    raise AssertionError(f"no {n} rows within {timeout} s")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    (d / "short.yaml").write_text(SEQ)
    (d / "c.yaml").write_text(CAMPAIGN)
    (d / "c4.yaml").write_text(SUBSET)
    return d


@pytest.fixture(scope="module")
def local(files):
    """The campaign on the default LocalCluster (one single-threaded worker process per
    core), every log kept; the reference table."""
    out = files / "local"
    assert main(["campaign", str(files / "c.yaml"), "-o", str(out), "--logs", "all",
                 "--quiet"]) in (0, 1)
    return out


def test_every_row_is_the_point_run_alone(local, files):
    """Determinism: each row (metrics, pass) equals the same point run alone in this
    process with rig.session.Session, and one point run with `rig run` gives the same
    metrics from its own log."""
    table = rows(local)
    camp = load_campaign(files / "c.yaml")
    pts = camp.points()
    assert len(table) == len(pts) == 8 and [int(r["point"]) for r in table] == list(range(8))
    assert {r["worker"] for r in table} and all(r["error"] == "" for r in table)
    cols = camp.metrics
    for pt, row in zip(pts, table):
        # the log comes back as bytes where the worker does not see the results directory
        alone = run_point({"key": pt.key, "index": pt.index, "log_name": "alone.mcap",
                           "files": pt.files, "inject": pt.inject, "metrics": cols,
                           "criteria": [c for c, _ in camp.criteria],
                           "logs": "all" if pt.index == 0 else "none",
                           "out": {"dir": str(files), "token": "not this directory's"}})
        if pt.index == 0:
            sent = files / "sent.mcap"
            sent.write_bytes(alone["log_bytes"])
            assert alone["log"] == "alone.mcap" and not (files / "logs").exists()
            assert sum(1 for _ in M.read(str(sent), {"/rig/commands": {"T_ms"}})[0]
                       ["/rig/commands"]["t"]) > 1000
        assert row["key"] == pt.key
        for m in cols:
            want = alone["values"][m]
            got = row[m]
            assert (got == repr(want) if isinstance(want, float) else
                    got == ("true" if want else "false") if isinstance(want, bool) else
                    got == str(want)), (pt.index, m, got, want)
        assert row["pass"] == ("true" if alone["pass"] else "false")
    # a criterion that some points fail: their rows say which
    assert {r["pass"] for r in table} == {"true", "false"}
    assert all(r["failed"] == "max_nu_loaded < 0.005" for r in table if r["pass"] == "false")
    # one point through the command line, metrics from its log
    pt = pts[5]
    d = files / "alone"
    cmd = subprocess.run([sys.executable, "-m", "rig.cli", "campaign", str(files / "c.yaml"),
                          "--point", "5", "-o", str(d)], capture_output=True, text=True,
                         cwd=ROOT, env=ENV, check=True).stdout.split()
    assert cmd[:2] == ["rig", "run"]
    log = d / "run.mcap"
    res = subprocess.run([sys.executable, "-m", "rig.cli", *cmd[1:], "--quiet", "--json",
                          "--log", str(log)], capture_output=True, text=True, cwd=ROOT,
                         env=ENV)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    from rig.rigconfig import load_rig_config
    data, events = M.read(str(log), M.needs_of(cols))
    run = M.Run({"ok": summary["ok"], "reason": summary["reason"],
                 "sim_time": summary["rig_time_s"], "log_problem": summary["log_problem"]},
                data, events, [], load_rig_config(d / "point-5" / "rig.yaml"))
    values = M.compute(cols, run)
    assert repr(values["mean_F_s"]) == table[5]["mean_F_s"]
    assert repr(values["max_nu_loaded"]) == table[5]["max_nu_loaded"]
    assert table[5]["key"] == pt.key


def test_summary_and_plots_are_written(local):
    md = (local / "summary.md").read_text()
    assert "8 points:" in md and "## Worst points" in md and "max_nu_loaded < 0.005" in md
    html = (local / "summary.html").read_text()
    assert "<img" in html and "src='http" not in html and 'src="http' not in html
    assert html.count("src='data:image/png;base64,") == len(list((local / "plots").glob("*.png")))
    names = {p.name for p in (local / "plots").glob("*.png")}
    assert {"metrics_vs_plant.traction.scale.png", "metrics_vs_sequence.T_load.png",
            "passfail_plant.traction.scale_sequence.T_load.png"} <= names
    import pyarrow.parquet as pq
    t = pq.read_table(local / "results.parquet").to_pylist()
    assert [r["key"] for r in t] == [r["key"] for r in rows(local)]
    assert isinstance(t[0]["mean_F_s"], float) and isinstance(t[0]["pass"], bool)
    assert len(list((local / "logs").glob("*.mcap"))) == 8


def _free_port() -> int:
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def scheduler_address(sfile: Path, timeout: float = 60.0) -> str:
    """The address in the scheduler's file once it is written whole (the file appears
    before its text)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            return json.loads(sfile.read_text())["address"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.1)
    raise AssertionError(f"the scheduler wrote no address into {sfile} in {timeout} s")


def test_a_worker_killed_mid_campaign_loses_nothing(local, files, tmp_path):
    """A real scheduler and two workers, each its own process on 127.0.0.1; the campaign
    (the 4 slip points) through --scheduler; one worker SIGKILLed while it runs a point:
    the scheduler gives the point to the other worker and the table is complete and the
    reference's rows."""
    from distributed import Client
    sfile = tmp_path / "scheduler.json"
    client = None
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(_free_port()),
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        address = scheduler_address(sfile)
        workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                     "--scheduler-file", str(sfile), "--nthreads", "1",
                                     "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                                    cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for i in range(2)]
        procs += workers
        client = Client(address, timeout=30)
        client.wait_for_workers(2, timeout=60)
        pid = client.run(os.getpid)                 # worker address -> its process
        out = tmp_path / "cluster"
        eng = subprocess.Popen([sys.executable, "-m", "rig.cli", "campaign",
                                str(files / "c4.yaml"), "-o", str(out), "--scheduler", address,
                                "--logs", "none", "--quiet"], cwd=ROOT, env=ENV,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(eng)
        wait_rows(out, 1, eng)
        # the worker to kill is one that is running a point now
        busy = None
        t_end = time.monotonic() + 60
        while busy is None and time.monotonic() < t_end:
            proc = client.processing()
            busy = next((w for w, tasks in proc.items() if tasks), None)
            time.sleep(0.05)
        assert busy is not None
        victim = next(w for w in workers if w.pid == pid[busy])
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        before = len(rows(out))
        assert eng.wait(300) in (0, 1), eng.stderr.read()
        table = rows(out)
        assert before < 4 and len(table) == 4 and all(r["error"] == "" for r in table)
        assert same_rows(table, rows(local))
        survivor = next(w for w in workers if w is not victim)
        assert any(r["worker"].endswith(f":{survivor.pid}") for r in table)
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
                p.wait(10)


def test_ctrl_c_then_the_same_command_resumes(local, files, tmp_path, capsys):
    """SIGINT to `rig campaign` (the 4 slip points): exit 130 with the rows that arrived;
    the same command again runs only the missing points and ends with the reference's
    rows."""
    out = tmp_path / "resume"
    cmd = [sys.executable, "-m", "rig.cli", "campaign", str(files / "c4.yaml"), "-o", str(out),
           "--workers", "2", "--logs", "none"]
    eng = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    wait_rows(out, 2, eng)
    eng.send_signal(signal.SIGINT)
    assert eng.wait(120) == 130
    err = eng.stderr.read()
    assert "interrupted after" in err and "the same command again resumes" in err
    first = {r["key"]: r for r in rows(out)}
    assert 2 <= len(first) < 4
    assert main(cmd[3:] + ["--quiet"]) in (0, 1)          # the same command, in this process
    assert f"{len(first)} done before, {4 - len(first)} to run" in capsys.readouterr().err
    table = rows(out)
    assert len(table) == 4 and same_rows(table, rows(local))
    for r in table:                     # the rows of the first run were not run again
        if r["key"] in first:
            assert r["wall_s"] == first[r["key"]]["wall_s"] and r["worker"] == first[r["key"]]["worker"]


def test_a_replay_campaign_names_exactly_the_logs_whose_commands_change(local, tmp_path, capsys):
    """The 8 logs replayed with the slip controller's kp_rel doubled: the 4 runs in
    clamping mode slip differ in T_ms (and only there), the 4 in open loop are identical
    (the slip controller never ran); the same command again replays nothing."""
    table = rows(local)
    logs = [str(local / "logs" / r["log"]) for r in table]
    cand = tmp_path / "cand.yaml"
    text = (ROOT / "configs/controllers.yaml").read_text()
    assert "  kp_rel: 0.1 " in text
    cand.write_text(text.replace("  kp_rel: 0.1 ", "  kp_rel: 0.2 "))
    out = tmp_path / "replay"
    argv = ["replay", "--controllers", *logs, "--gains", str(cand), "-o", str(out),
            "--workers", "2", "--quiet", "--json"]
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    slip = {logs[i] for i, r in enumerate(table) if r["sequence.initial.clamp_mode"] == "slip"}
    assert len(slip) == 4
    assert {d["log"] for d in rep["different"]} == slip and rep["identical"] == 4
    assert all(d["changed"] == "T_ms" for d in rep["different"]) and not rep["errors"]
    rrows = rows(out)
    assert all(int(r["T_mp_mismatches"]) == 0 and int(r["T_d_mismatches"]) == 0 for r in rrows)
    assert (out / "summary.html").exists()
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "8 done before, 0 to run" in cap.err and json.loads(cap.out) == rep


def test_a_task_that_raises_is_its_result_not_the_end_of_the_batch():
    import math
    res = {r.key: r for r in run_tasks([Task("a", 4.0), Task("b", -1.0), Task("c", 9.0)],
                                       math.sqrt, workers=1)}
    assert res["a"].value == 2.0 and res["c"].value == 3.0
    assert res["b"].value is None and res["b"].error.startswith("ValueError: math domain error")
    assert not res["b"].lost and res["b"].worker
