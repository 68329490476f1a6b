"""`rig bench sequence`: cost of loading a sequence and of one executor update.

The executor runs every cycle of the 1 kHz loop inside a budget of about 100 us for
everything; its target is under 10 us per update. Figures are medians over repeats.
"""
from __future__ import annotations

import statistics
import time
import timeit
from pathlib import Path

from controllers.gains import load_gains
from plant.params import load_params
from rig.rigconfig import load_rig_config
from rig.sequence.executor import SequenceRunner
from rig.sequence.parser import load_sequence

SEQUENCE = Path(__file__).resolve().parents[1] / "configs" / "sequences" / "paper_validation.yaml"


def _per_call_us(fn, number: int = 20000, repeat: int = 7) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _runner_in(seq, kind: str, signals: dict) -> tuple[SequenceRunner, list]:
    """A runner stepped at 1 ms up to the first step of ``kind``, and its time cell."""
    run = SequenceRunner(seq, 1e-3)
    k = 0
    while True:
        _, _, st = run.update(k * 1e-3, signals)
        if st.done:
            raise RuntimeError(f"{seq.name} has no {kind} step reachable with {signals}")
        if seq.steps[st.index].kind == kind:
            return run, [k * 1e-3]
        k += 1


def run() -> dict:
    limits, params, gains = load_rig_config().limits, load_params(), load_gains()
    loads = []
    for _ in range(5):
        t0 = time.perf_counter()
        seq = load_sequence(SEQUENCE, limits, params, gains=gains)
        loads.append(time.perf_counter() - t0)
    signals = {"omega_p": 150.0, "nu": 0.01, "r_g": 0.5, "omega_s": 75.0}
    out = {"sequence_load_ms": statistics.median(loads) * 1e3}
    for kind in ("ramp", "hold"):
        runner, t = _runner_in(seq, kind, signals)

        def one(runner=runner, t=t):
            t[0] += 1e-9               # stay inside the step
            return runner.update(t[0], signals)
        out[f"sequence_update_{kind}_us"] = _per_call_us(one)
    # a shift waiting for r_g (the estimate never arrives): condition + timeout check
    runner, t = _runner_in(seq, "shift", signals)

    def wait_one(runner=runner, t=t):
        t[0] += 1e-9
        return runner.update(t[0], signals)
    out["sequence_update_shift_us"] = _per_call_us(wait_one)
    return out
