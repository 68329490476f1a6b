"""Ctrl-C and SIGTERM during a run: an e-stop request, never an exception in the loop.

``with on_stop_signals(callback):`` installs handlers that call ``callback(name)`` (for the
rig its e-stop request: the safe stop runs, the log is closed whole; for the simulator
the end of its loop) and restores the
previous handlers on exit, which the caller places after the log is closed: a second
Ctrl-C after the safe stop must not cut the file's end off nor skip the summary. Only
the main thread can install handlers; elsewhere (a test's thread) nothing is installed.
"""
from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["on_stop_signals", "SIGNALS"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def on_stop_signals(callback, signals=SIGNALS):
    old = {}

    def handler(signum, frame):
        callback(signal.Signals(signum).name)

    if threading.current_thread() is threading.main_thread():
        for s in signals:
            old[s] = signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
