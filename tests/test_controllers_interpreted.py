"""The controllers, the estimator, the supervisor and the sequence stay Python that a
control engineer edits; what of the plant's code they call is compiled by numba
(plant.traction, plant.kinematics through plant/jit.py). Run with numba's JIT off
(NUMBA_DISABLE_JIT=1, in a subprocess: the switch is read at import), the rig's update
gives the very commands the compiled run logged, cycle by cycle: the replay of a log of
the simulated rig (made with the JIT on) compares the four torque commands (logged with
17 digits: exact) and the supervisor's state on every cycle. One log runs every
controller; one has a lost torque sensor, so the supervisor faults and runs its safe
stop."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.replay import SEQUENCE, sim_log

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


def _fault_log(tmp_path_factory) -> Path:
    """The replay test's sequence with the torque sensor lost at 2 s: the supervisor
    faults on the stale frame and runs its safe stop."""
    from rig.session import Session
    d = tmp_path_factory.mktemp("interpreted")
    seq = d / "replay_test.yaml"
    seq.write_text(SEQUENCE, encoding="utf-8")
    res = Session(str(seq), fast=True, log=d / "lost_torque.mcap",
                  inject=["loss_TORQUE@2.0"]).run()
    assert not res.ok and "TORQUE stale" in res.reason, res.reason
    return d / "lost_torque.mcap"


@pytest.mark.parametrize("name, end", [("sim", "SAFE"), ("lost_torque", "FAULT")])
def test_interpreted_update_gives_the_compiled_runs_commands(tmp_path_factory, name, end):
    log = sim_log(tmp_path_factory) if name == "sim" else _fault_log(tmp_path_factory)
    rep = _replay_interpreted(log)
    assert rep["jit_off"] and not rep["dispatcher"]       # plant code really interpreted
    assert rep["identical"] is True, rep["notes"]
    assert rep["compared"] == rep["cycles"] > 1000, rep["notes"]
    assert "RUNNING" in rep["states"] and rep["states"][-1] == end, rep["states"]
