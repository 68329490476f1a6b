"""Where `rig run` writes its log, and that a log it could not write whole fails the run."""
import datetime as real_dt
import json
import resource
import signal
import subprocess
import sys
import types
from pathlib import Path

import rig.session
from rig.cli import main
from rig.session import default_log_path

ROOT = Path(__file__).resolve().parents[1]
SMOKE = "configs/sequences/smoke.yaml"


def test_an_existing_log_file_is_not_overwritten(tmp_path, capsys):
    old = tmp_path / "run.mcap"
    old.write_bytes(b"yesterday's test")
    assert main(["run", SMOKE, "--fast", "--quiet", "--log", str(old)]) == 2
    assert old.read_bytes() == b"yesterday's test"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(old) in err[0] and "exists" in err[0]


def test_default_log_names_never_collide(tmp_path, monkeypatch):
    fixed = real_dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=real_dt.timezone.utc)
    fake = types.SimpleNamespace(timezone=real_dt.timezone,
                                 datetime=types.SimpleNamespace(now=lambda tz=None: fixed))
    monkeypatch.setattr(rig.session, "_dt", fake)
    monkeypatch.chdir(tmp_path)             # the default log directory is ./logs
    first = default_log_path("smoke").resolve()
    assert first == tmp_path / "logs" / "smoke-20260102T030405Z.mcap"
    first.parent.mkdir()
    first.write_bytes(b"x")
    second = default_log_path("smoke").resolve()   # the same sequence within the same second
    assert second != first and not second.exists()


def test_without_log_the_run_goes_to_logs_and_says_where(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("RIG_LOG_DIR", raising=False)
    monkeypatch.chdir(tmp_path)             # ./logs of the directory the rig runs in
    assert main(["run", str(ROOT / SMOKE), "--fast", "--quiet"]) == 0
    made = list((tmp_path / "logs").glob("smoke-*.mcap"))
    assert len(made) == 1
    assert f"log: logs/{made[0].name}" in capsys.readouterr().out


def test_the_log_directory_is_the_operators_choice(tmp_path, monkeypatch, capsys):
    """--log-dir, else RIG_LOG_DIR, else ./logs."""
    monkeypatch.setenv("RIG_LOG_DIR", str(tmp_path / "env"))
    assert main(["run", SMOKE, "--fast", "--quiet"]) == 0
    assert len(list((tmp_path / "env").glob("smoke-*.mcap"))) == 1
    assert main(["run", SMOKE, "--fast", "--quiet", "--log-dir", str(tmp_path / "opt")]) == 0
    assert len(list((tmp_path / "opt").glob("smoke-*.mcap"))) == 1
    assert len(list((tmp_path / "env").glob("smoke-*.mcap"))) == 1


def test_a_log_path_that_cannot_be_a_file_is_one_line_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    for bad in (tmp_path, blocker / "x.mcap"):
        assert main(["run", SMOKE, "--fast", "--quiet", "--log", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0], err


def _limit_file_size():
    """The log writer (a child) meets a full disk 1 MB into the file: EFBIG instead of
    SIGXFSZ, as ENOSPC on a full file system."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))


def test_a_log_cut_short_by_a_full_disk_fails_the_run(tmp_path):
    log = tmp_path / "run.mcap"
    p = subprocess.run([sys.executable, "-m", "rig.cli", "run", SMOKE, "--fast", "--quiet",
                        "--json", "--log", str(log)], cwd=ROOT, capture_output=True,
                       text=True, timeout=300, preexec_fn=_limit_file_size)
    assert "Traceback" not in p.stderr
    assert p.returncode == 1, p.stdout + p.stderr
    rep = json.loads(p.stdout)
    # no evidence, no test: the log losing data is a fault, the rig's safe stop ends it
    assert rep["ok"] is False and "log lost" in rep["reason"], rep["reason"]
    assert rep["log_problem"] and str(log) in rep["log_problem"]
    assert log.stat().st_size <= 1 << 20
