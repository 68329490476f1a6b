"""The compiled plant step (plant/stepkernel.py through numba) is the same model as the
same functions interpreted (NUMBA_DISABLE_JIT=1): no compiler-specific semantics (integer
division, error model, optional arguments) changes a trajectory."""
import json
import os
import subprocess
import sys

import pytest

_SCRIPT = r"""
import json, sys
from plant.model import Actuation, Plant
from plant.params import load_params
pl = Plant(load_params(), r_g=0.5, omega_p=150.0)
out = []
for k in range(400):
    T_ms = min(0.2, 0.2 * (k + 1) / 100.0)
    pl.step(Actuation(T_mp=0.3 if k > 200 else 0.0, T_ms=T_ms, T_d=20.0, T_l=-10.0))
    if k % 50 == 49:
        out.append([v for v in pl.truth_values() if not isinstance(v, str)])
print(json.dumps({"rows": out, "newton": pl.n_newton, "factor": pl.n_factor}))
"""


def _run(disable_jit: bool) -> dict:
    env = dict(os.environ)
    if disable_jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    p = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_interpreted_step_equals_the_compiled_one():
    a, b = _run(False), _run(True)
    assert a["factor"] == b["factor"] and a["newton"] == b["newton"]
    for ra, rb in zip(a["rows"], b["rows"]):
        for x, y in zip(ra, rb):
            assert x == pytest.approx(y, rel=1e-6, abs=1e-9)   # last-bit libm differences grow
    assert a["rows"][-1][6] > 5e3            # F_s (truth_keys order): the belt got clamped
