"""Where a run's time goes, by timing the methods it calls (no second copy of the code).

``with timed({"ingest": (Endpoint, "ingest"), ...}) as acc:`` wraps each method of a
class with a perf_counter accumulator for the duration of the block, then puts the
originals back; ``acc[name]`` holds the seconds spent in it (nested calls are counted in
each part they belong to, so parts can add up to more than the whole). Each wrapper adds
a little of its own (``overhead_s()``: per call), which ``per_cycle_us`` subtracts.
"""
from __future__ import annotations

import contextlib
import time

__all__ = ["timed", "per_cycle_us", "overhead_s"]


@contextlib.contextmanager
def timed(targets: dict):
    acc = dict.fromkeys(targets, 0.0)
    calls = dict.fromkeys(targets, 0)
    saved = []
    pc = time.perf_counter
    for name, (cls, attr) in targets.items():
        orig = getattr(cls, attr)

        def wrap(*a, _f=orig, _n=name, **kw):
            t0 = pc()
            try:
                return _f(*a, **kw)
            finally:
                acc[_n] += pc() - t0
                calls[_n] += 1

        saved.append((cls, attr, cls.__dict__.get(attr)))
        setattr(cls, attr, wrap)
    try:
        yield acc, calls
    finally:
        for cls, attr, orig in reversed(saved):
            if orig is None:            # inherited: the base class's again
                delattr(cls, attr)
            else:
                setattr(cls, attr, orig)


def overhead_s(n: int = 200_000) -> float:
    """Seconds one wrapper adds to a call (a timed no-op against a plain one)."""
    class _C:
        def f(self):
            return None
    c = _C()
    pc = time.perf_counter
    t0 = pc()
    for _ in range(n):
        c.f()
    plain = pc() - t0
    with timed({"f": (_C, "f")}):
        t0 = pc()
        for _ in range(n):
            c.f()
        wrapped = pc() - t0
    return max(0.0, (wrapped - plain) / n)


def per_cycle_us(acc: dict, calls: dict, cycles: int) -> dict:
    """{part: us per cycle}, each wrapper's own cost taken out."""
    over = overhead_s()
    return {k: round(max(0.0, acc[k] - calls[k] * over) / cycles * 1e6, 2) for k in acc}
