"""The controllers, the estimator, the supervisor and the sequence stay Python that a
control engineer edits; what of the plant's code they call is compiled by numba
(plant.traction, plant.kinematics through plant/jit.py). Run with numba's JIT off
(NUMBA_DISABLE_JIT=1, in a subprocess: the switch is read at import), the rig's update
gives the very commands the compiled run logged, cycle by cycle: the replay of a log of
the simulated rig (made with the JIT on) compares the four torque commands (logged with
17 digits: exact) and the supervisor's state on every cycle. The run clamps by slip
control (controllers/slip.py: plant.traction's compiled curve tables on every cycle
above its hand-back speed) and runs every other controller; a second run of it loses
the torque sensor, so the supervisor faults and runs its safe stop."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# about 5 s: clamp, spin-up past slip control's hand-back speed (30 rad/s), load on
# and off, spin-down, standstill
SEQUENCE = """\
name: interpreted_test
initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: slip, nu: 0.02, omega_p: 0, T_load: 0,
          T_ms: 0}
steps:
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.3}}
  - {name: spin up, ramp: {omega_p: 50, rate: 50}}
  - {name: load on, ramp: {T_load: 10, duration: 0.3}}
  - {name: hold, hold: 1.2}
  - {name: load off, ramp: {T_load: 0, rate: 100}}
  - {name: spin down, ramp: {omega_p: 0, rate: 50}}
  - {name: standstill, wait: {until: "abs(omega_p) < 2", timeout: 0.8}}
"""

REPO = Path(__file__).resolve().parents[1]

_SCRIPT = r"""
import json, sys
import numba
from plant import traction
from rig.replay import replay_controllers
rep = replay_controllers(sys.argv[1], parallel=False)
states = []
from rig.log.reader import read_log
for _, _, m in read_log(sys.argv[1], ["/rig/commands"]):
    if not states or states[-1] != m["state"]:
        states.append(m["state"])
print(json.dumps({"jit_off": bool(numba.config.DISABLE_JIT),
                  "dispatcher": hasattr(traction.slip_partials_eps, "py_func"),
                  "identical": rep["identical"], "cycles": rep["cycles"],
                  "compared": rep["cycles_compared"], "notes": rep["notes"],
                  "states": states}))
"""


def _replay_interpreted(log: Path) -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    p = subprocess.run([sys.executable, "-c", _SCRIPT, str(log)], env=env, cwd=REPO,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _log(tmp_path_factory, inject) -> tuple[Path, object]:
    """A lockstep log of SEQUENCE (JIT on, this process) and the run's result."""
    from rig.session import Session
    d = tmp_path_factory.mktemp("interpreted")
    seq = d / "interpreted_test.yaml"
    seq.write_text(SEQUENCE, encoding="utf-8")
    res = Session(str(seq), fast=True, log=d / "run.mcap", inject=list(inject)).run()
    return d / "run.mcap", res


@pytest.mark.parametrize("inject, end", [((), "SAFE"), (("loss_TORQUE@2.0",), "FAULT")])
def test_interpreted_update_gives_the_compiled_runs_commands(tmp_path_factory, inject, end):
    log, res = _log(tmp_path_factory, inject)
    assert res.ok if not inject else "TORQUE stale" in res.reason, res.reason
    rep = _replay_interpreted(log)
    assert rep["jit_off"] and not rep["dispatcher"]       # plant code really interpreted
    assert rep["identical"] is True, rep["notes"]
    assert rep["compared"] == rep["cycles"] > 1000, rep["notes"]
    assert "RUNNING" in rep["states"] and rep["states"][-1] == end, rep["states"]
