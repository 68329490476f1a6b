"""Operator test sequences: the file format, conditions, the load-time limit check, the executor.

    from rig.sequence import load_sequence, SequenceRunner
    seq = load_sequence("configs/sequences/smoke.yaml", limits)   # ConfigError if bad
    run = SequenceRunner(seq, dt=1e-3)
    setpoints, events, status = run.update(t, signals)           # every loop cycle

The format is described in docs/sequences.md; the setpoints a sequence may
set are the table in rig/sequence/setpoints.py.
"""
from rig.sequence.conditions import Condition, compile_condition
from rig.sequence.executor import SequenceRunner, Status
from rig.sequence.model import AbortRule, Sequence, Step
from rig.sequence.parser import load_sequence, parse_sequence
from rig.sequence.setpoints import SETPOINTS, SIGNALS

__all__ = ["load_sequence", "parse_sequence", "Sequence", "Step", "AbortRule",
           "SequenceRunner", "Status", "Condition", "compile_condition", "SETPOINTS", "SIGNALS"]
