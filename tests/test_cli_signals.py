"""Ctrl-C and SIGTERM during `rig run`: the safe stop runs, the log is whole, the summary
is printed, exit 1; a second Ctrl-C while the log is being closed cuts nothing off."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rig.log.reader import LogReader
from rig.log.tap import LogTap
from rig.session import Session

ROOT = Path(__file__).resolve().parents[1]
SMOKE = "configs/sequences/smoke.yaml"


def _read(log):
    """(events text, topics, problems) of a log, read through the project's reader."""
    r = LogReader(str(log))
    events, topics = [], set()
    for topic, _t, msg in r.messages():
        topics.add(topic)
        if topic == "/rig/events":
            events.append(msg["text"])
    r.close()
    assert r.complete, "the log has no footer: the writer did not finish it"
    return events, topics, list(r.problems)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_is_a_safe_stop_with_a_whole_log(tmp_path, sig):
    log = tmp_path / "run.mcap"
    # without --fast the lockstep run is paced to the wall clock: a signal sent once the
    # progress line says RUNNING lands mid-sequence (14 s long)
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", SMOKE, "--log", str(log)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for line in p.stderr:
            seen.append(line)
            if "RUNNING" in line:
                break
        else:
            pytest.fail(f"no RUNNING progress line: {''.join(seen)}")
        p.send_signal(sig)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    err = "".join(seen) + err
    assert p.returncode == 1, out + err
    assert "Traceback" not in err
    assert f"e-stop requested ({sig.name})" in out
    assert f"log: {log}" in out
    events, topics, problems = _read(log)
    assert problems == []
    assert any("safe stop done" in e for e in events), events
    assert {"/rig/commands", "/rig/sensors", "/can/rx", "/can/tx"} <= topics


def test_second_ctrl_c_while_the_log_closes_cuts_nothing_off(tmp_path, monkeypatch):
    real_close = LogTap.close
    sent = []

    def close(self, *a, **kw):
        if not sent:                                  # the operator's second Ctrl-C
            sent.append(1)
            os.kill(os.getpid(), signal.SIGINT)
        return real_close(self, *a, **kw)

    monkeypatch.setattr(LogTap, "close", close)
    log = tmp_path / "run.mcap"
    try:
        res = Session(SMOKE, fast=True, log=log, max_sim_s=3.0).run()
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C while the log was closing interrupted the close")
    assert sent
    assert res.log_problem is None
    events, topics, problems = _read(log)
    assert problems == []
    assert "/rig/commands" in topics
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
