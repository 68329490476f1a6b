"""The compiler of the plant's per-step functions (numba, nopython mode).

Why: the plant must run far faster than real time at the rig's 1 ms step
(plant_rt_factor >= 50 on one core, `rig bench --json plant`) and the model is scalar
arithmetic in loops, which CPython runs a hundred times slower than compiled code
(NUMBA_DISABLE_JIT=1 rig bench --json plant: docs/figures.md). They stay
ordinary Python functions (callable from tests and from the slower tools), written once:
``NUMBA_DISABLE_JIT=1`` runs the identical code interpreted, for debugging.

Compiled code is cached next to the sources (``cache=True``, numba's __pycache__ files),
so only the first process after an install or an edit pays the compile (about 20 s of
CPU, docs/figures.md).
IEEE semantics are kept (no fastmath): the trajectories are deterministic and the same
in every process.
"""
from __future__ import annotations

from numba import njit as _njit

__all__ = ["njit", "cached"]


def njit(fn=None, **kw):
    """numba.njit with the plant's options: cached, no fastmath, errors as exceptions.
    ``@njit("signature")`` compiles that signature only (arguments of other numeric
    types are converted to it, never a new compile inside a loop)."""
    opts = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
    opts.update(kw)
    if fn is None:
        return lambda f: _njit(**opts)(f)
    if isinstance(fn, str):
        return lambda f: _njit(fn, **opts)(f)
    return _njit(**opts)(fn)


def cached(dispatcher) -> bool:
    """True when numba's cache holds compiled code for this function's current source (so
    the next call loads it instead of compiling): for a one-line note before a compile."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())   # {} on a stale source
    except Exception:     # numba internals changed: say nothing rather than guess
        return True
