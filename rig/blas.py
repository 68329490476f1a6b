"""One thread per BLAS library, for every process of the rig (the `rig` command, the
campaign engine and its Dask workers).

Why: the model's matrices are 12 x 12 to 36 x 36, where BLAS worker threads gain nothing
and, spinning beside a real-time loop or beside the other workers of a campaign (one
single-threaded run per core), take their CPU. The variables are read when numpy is
imported, so ``one_blas_thread()`` must run before that; an operator's own setting wins.
"""
from __future__ import annotations

import os

__all__ = ["BLAS_THREAD_VARS", "one_blas_thread", "blas_env"]

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread(environ=None) -> None:
    """Set every BLAS thread variable to 1 in ``environ`` (default os.environ) where it is
    not set already."""
    env = os.environ if environ is None else environ
    for var in BLAS_THREAD_VARS:
        env.setdefault(var, "1")


def blas_env() -> dict:
    """The variables as this process has them (1 unless the operator chose otherwise), for
    a child process's environment."""
    env: dict = {}
    one_blas_thread(env)
    env.update({v: os.environ[v] for v in BLAS_THREAD_VARS if v in os.environ})
    return env
