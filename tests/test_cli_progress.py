"""The plain (non-terminal) progress lines a CI log shows: a change of the rig's state
(the e-stop, the safe stop) gets its line even when the step stays the same."""
import io
import types

from rig.progress import Progress


def _rig(state):
    return types.SimpleNamespace(
        status=types.SimpleNamespace(index=3, count=13, name="spin up", elapsed=1.4,
                                     total=13.0, progress=0.1),
        decision=types.SimpleNamespace(state=types.SimpleNamespace(name=state)),
        meas={"omega_p": 25.0, "omega_s": 12.5},
        est=types.SimpleNamespace(r_g=0.5, nu=0.001, F_s=10e3))


def test_a_state_change_in_the_same_step_gets_a_plain_line():
    out = io.StringIO()
    pr = Progress(stream=out, plain_period_s=1e9)
    pr.rig, pr.total = _rig("RUNNING"), 13.0
    pr._draw()
    pr.rig = _rig("FAULT")                   # Ctrl-C: same step, the rig now stops
    pr._draw()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert "RUNNING" in lines[0] and "FAULT" in lines[1]
    pr._draw()                               # nothing new: no line
    assert len(out.getvalue().splitlines()) == 2
