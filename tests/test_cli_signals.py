"""Ctrl-C and SIGTERM during `rig run`: the safe stop runs, the log is whole, the summary
is printed, exit 1; a second Ctrl-C while the log is being closed cuts nothing off."""
import os
import signal

import pytest

from rig.log.reader import LogReader
from rig.log.tap import LogTap
from rig.session import Session

from support.cli import run_and_act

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
    status, out, err = run_and_act([SMOKE, "--log", log], lambda p: p.send_signal(sig))
    assert status == 1, out + err
    assert "Traceback" not in err
    assert f"e-stop requested ({sig.name})" in out
    assert f"log: {log}" in out
    events, topics, problems = _read(log)
    assert problems == []
    assert any("safe stop done" in e for e in events), events
    assert {"/rig/commands", "/rig/sensors", "/can/rx", "/can/tx"} <= topics


def test_second_ctrl_c_while_the_log_closes_cuts_nothing_off(tmp_path, monkeypatch):
    # "while the log closes" is a moment no outside observer can aim a signal at: the
    # signal is sent from inside the log tap's public close(), the one seam there is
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
