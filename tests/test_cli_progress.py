"""The progress display (rig/progress.py): on a pipe, the plain lines a CI log shows (a
change of the rig's state gets its line even when the step stays the same, nothing new
gets no line); on a pseudo-terminal of 80 and 160 columns, redraws that fit the terminal
and clear what they overwrite; the words for the rig's states."""
import io
import os
import re
import signal
from types import SimpleNamespace

import pytest

from rig.log import read_log
from rig.progress import CLEAR_EOL, Progress, state_label
from support.cli import run_and_act, run_in_terminal
from support.configs import rig_config_with

SMOKE = "configs/sequences/smoke.yaml"
LINE = re.compile(r"^\[[#-]+\] +[\d.]+/[\d.]+ s  ([\w-]+) +step (\d+/\d+ .*?) \| ")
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
    assert "RUNNING" in states and states[-1] == "E-STOP", err
    k = states.index("E-STOP")
    # the first E-STOP line is in the step of the last RUNNING line: the state changed
    assert states[k - 1] == "RUNNING" and lines[k][1] == lines[k - 1][1], lines
    # then nothing new until the run's end: one more line, the final one
    assert states[k:] == ["E-STOP", "E-STOP"], lines[k:]
    # a paced run's /rig/timing is the wall's: real compute times, lateness measured
    timing = [m for _, _, m in read_log(tmp_path / "run.mcap", topics=("/rig/timing",))]
    compute = [m["compute_us"] for m in timing[1:]]
    assert len(compute) > 1000 and sum(c > 0 for c in compute) > 0.99 * len(compute)
    assert any(m["lateness_us"] > 0 for m in timing)


# -- on a terminal ---------------------------------------------------------------------
ESCAPE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
# clamp, a short spin up and down, then a wait that times out: a planned abort
TINY = """name: tiny
initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}
steps:
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.3}}
  - {name: spin up, ramp: {omega_p: 40, rate: 50}}
  - {name: spin down, ramp: {omega_p: 0, rate: 50}}
  - {name: never, wait: {until: "omega_p > 1000", timeout: 0.3}}
"""
STATUS = re.compile(r"nu +(-?[\d.]+|-) %  omega_p +(-?[\d.]+)")


@pytest.mark.parametrize("columns", [80, 160])
def test_the_display_fits_its_terminal_clears_its_tail_and_names_a_planned_abort(
        tmp_path, columns):
    """`rig run` (paced) with its stderr on a pseudo-terminal of 80 and 160 columns: every piece
    the display writes between carriage returns, newlines and cursor moves ends with
    erase-to-end-of-line (a shorter redraw leaves nothing of a longer one) and is shorter
    than the terminal is wide; every field is shown (two lines at 80 columns, one at 160);
    nu only above limits.nu.omega_min (10 rad/s); the wait timing out shows as ABORT,
    never as FAULT."""
    seq = tmp_path / "tiny.yaml"
    seq.write_text(TINY)
    status, out, term = run_in_terminal(["run", seq, "--log", tmp_path / "r.mcap"],
                                        columns)
    assert status == 1 and "sequence aborted: step 4/4 'never' timed out" in out, out + term
    pieces = [p for p in re.split(r"\r|\n|\x1b\[\d+A", term) if p]
    assert pieces, term
    for p in pieces:
        assert p.endswith(CLEAR_EOL), repr(p)
        assert len(ESCAPE.sub("", p)) <= columns - 1, (columns, p)
    lines = [ESCAPE.sub("", p) for p in pieces]
    heads = [ln for ln in lines if " step " in ln]
    stats = [ln for ln in lines if "omega_s" in ln and "F_s" in ln and "r_g" in ln]
    assert heads and stats
    assert all((" step " in ln) == (columns == 160) for ln in stats)   # one line or two
    assert "ABORT" in heads[-1] and not any("FAULT" in ln for ln in heads)
    shown = [STATUS.search(ln).groups() for ln in stats]
    assert all((nu == "-") == (abs(float(w)) < 10.0) for nu, w in shown), shown
    assert any(nu == "-" for nu, _ in shown) and any(nu != "-" for nu, _ in shown)


def test_states_name_the_cause_and_the_bar_keeps_its_total():
    """The display's words for a stop: ABORT (the sequence's own), E-STOP (Ctrl-C,
    SIGTERM, the e-stop frame), FAULT (anything else); the head shows the nominal total
    (Sequence.total) whatever the status's position; a narrower terminal gets two lines,
    a redraw with fewer lines clears the one left over."""
    from rig.safety.supervisor import State
    from rig.sequence import Status

    def rig(state, abort=None, estop=None, frame=False, omega_p=0.0):
        st = Status(3, 4, "never", 2.2, 0.3, 1.9, abort is not None, abort, 1.9)
        return SimpleNamespace(decision=SimpleNamespace(state=state), status=st,
                               est=SimpleNamespace(r_g=0.5, nu=0.02, F_s=9.9e3),
                               meas={"omega_p": omega_p, "omega_s": 0.0, "estop": frame},
                               requests={"estop": estop})
    assert state_label(rig(State.FAULT, abort="timed out")) == "ABORT"
    assert state_label(rig(State.FAULT, estop="SIGINT")) == "E-STOP"
    assert state_label(rig(State.FAULT, frame=True)) == "E-STOP"
    assert state_label(rig(State.FAULT)) == "FAULT"
    assert state_label(rig(State.STOPPING)) == "STOPPING"

    stream = io.StringIO()
    p = Progress(stream)
    p.tty, p.rig, p.total, p.omega_min = True, rig(State.RUNNING, omega_p=50.0), 47.13, 10.0
    head, status, _ = p.fields()
    assert "2.2/47.1 s" in head and "nu  2.00 %" in status
    assert len(p.layout(200)) == 1 and len(p.layout(80)) == 2
    assert all(len(line) <= 79 for line in p.layout(80))
    p._drawn = 2
    os.environ["COLUMNS"] = "200"
    try:
        p._draw()
    finally:
        del os.environ["COLUMNS"]
    text = stream.getvalue()
    assert text.startswith("\x1b[1A\r") and text.endswith("\n" + CLEAR_EOL)


def test_the_summary_says_a_paced_run_fell_behind_and_keeps_the_compile_apart():
    """`rig run`'s summary: the sequence's duration beside its nominal total and worst
    case, the speed from the loop's own wall time, the compile on a line of its own, and
    a paced run that fell behind the wall clock named as such (a fast run never is)."""
    from rig.progress import timing_lines
    seq = SimpleNamespace(total=18.0, longest=26.0)
    st = SimpleNamespace(elapsed=20.1)

    def res(paced, behind_s, wall_s):
        return SimpleNamespace(sim_time=20.64, wall_time=wall_s + 25.0, cycles=20640,
                               rig=SimpleNamespace(status=st),
                               timing={"paced": paced, "behind_s": behind_s, "wall_s": wall_s,
                                       "overruns": 0, "missed": 0, "lateness_us_max": 6100.0,
                                       "compute_us_p99": 1800.0})
    lines = timing_lines(res(True, 9.37, 30.01), seq, compile_s=23.4)
    assert lines[0] == "sequence 20.10 s (nominal 18.00 s, at most 26.00 s)"
    assert lines[1].startswith("20.64 s of rig time in 30.01 s wall (0.7x)")
    assert lines[2].startswith("plant model compiled in 23.4 s")
    assert lines[3].startswith("BEHIND the wall clock: the paced run fell 9.37 s behind (0.69x")
    assert not any("BEHIND" in ln for ln in timing_lines(res(True, 0.0, 20.7), seq))
    assert not any("BEHIND" in ln for ln in timing_lines(res(False, 0.0, 30.0), seq))


def test_a_log_pass_draws_its_bar_to_the_terminals_width(monkeypatch):
    """The progress of replay, export, plot (rig/replay/progress.py) keeps the display's
    rules: fitted to the terminal, its tail cleared, no escape code on a pipe."""
    from rig.replay.progress import Progress as LogProgress

    class Terminal(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setenv("COLUMNS", "40")
    term = Terminal()
    p = LogProgress("replay", 48.0, stream=term)
    p.update(12.0)
    p._draw(0.0)
    drawn = term.getvalue().split("\r")[-1]
    assert drawn.endswith(CLEAR_EOL) and len(drawn) - len(CLEAR_EOL) <= 39
    pipe = io.StringIO()
    q = LogProgress("replay", 48.0, stream=pipe)
    q._draw(0.0)
    assert "\x1b" not in pipe.getvalue() and "\r" not in pipe.getvalue()


def test_a_paced_run_behind_the_wall_clock_says_so_while_it_runs():
    """The speed of the sequence's clock against the wall over the last seconds: a paced
    run at 0.7x shows BEHIND 0.7x (and keeps it in mind for the summary), one that keeps
    up shows nothing, a --fast run its speed; once the rig has stopped (the sequence's
    clock stands still) nothing."""
    from rig.safety.supervisor import State
    from rig.sequence import Status

    def head(paced, rate, stop_after=None):
        wall = [0.0]
        p = Progress(io.StringIO(), clock=lambda: wall[0])
        p.total, p.omega_min, p.lockstep, p.paced = 10.0, 10.0, True, paced
        shown = ""
        for k in range(24 if stop_after else 12):
            wall[0] = 0.25 * k
            # an e-stop at stop_after [s of wall]: the sequence's clock stops (not done)
            state = State.FAULT if stop_after and wall[0] >= stop_after else State.RUNNING
            seq_t = rate * min(wall[0], stop_after or wall[0])
            st = Status(0, 1, "hold", seq_t, seq_t, 10.0, False, None, 0.0)
            p.rig = SimpleNamespace(decision=SimpleNamespace(state=state), status=st,
                                    est=SimpleNamespace(r_g=0.5, nu=0.0, F_s=1e4),
                                    meas={"omega_p": 0.0, "estop": state == State.FAULT},
                                    requests={})
            shown = p.fields()[0]
        return shown, p.behind
    assert head(True, 0.7)[0].endswith("BEHIND 0.7x") and head(True, 0.7)[1]
    assert "BEHIND" not in head(True, 1.0)[0] and not head(True, 1.0)[1]
    assert head(False, 2.0)[0].endswith("  2.0x")
    # stopped, the sequence's clock stands still: that is not falling behind
    shown, behind = head(True, 1.0, stop_after=2.0)
    assert "E-STOP" in shown and "BEHIND" not in shown and not behind
