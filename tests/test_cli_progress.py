"""The plain (non-terminal) progress lines a CI log shows: a change of the rig's state
(the e-stop, the safe stop) gets its line even when the step stays the same, and nothing
new gets no line (`rig run` with its progress on a pipe, Ctrl-C mid-run)."""
import re
import signal

from support.cli import run_and_act
from support.configs import rig_config_with

SMOKE = "configs/sequences/smoke.yaml"
LINE = re.compile(r"^\[[#-]+\] +[\d.]+/\d+ s  (\w+) +step (\d+/\d+ .*?) \| ")
# the shafts must stay below the torque threshold this long before the clamping is
# released: the stop after Ctrl-C lasts > 2 s, several of the progress thread's 0.5 s
# samples and less than its 5 s plain period
DEBOUNCE_S = 2.0


def test_a_state_change_in_the_same_step_gets_a_plain_line(tmp_path):
    cfg = rig_config_with(tmp_path, safe_stop={"debounce_s": DEBOUNCE_S})
    status, out, err = run_and_act([SMOKE, "--config", cfg, "--log", tmp_path / "run.mcap"],
                                   lambda p: p.send_signal(signal.SIGINT))
    assert status == 1 and "e-stop requested (SIGINT)" in out, out + err
    lines = [m.groups() for m in map(LINE.match, err.splitlines()) if m]
    states = [state for state, _ in lines]
    assert "RUNNING" in states and states[-1] == "FAULT", err
    k = states.index("FAULT")
    # the first FAULT line is in the step of the last RUNNING line: the state changed
    assert states[k - 1] == "RUNNING" and lines[k][1] == lines[k - 1][1], lines
    # then nothing new until the run's end: one more line, the final one
    assert states[k:] == ["FAULT", "FAULT"], lines[k:]
