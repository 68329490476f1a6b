"""The operator's view of a run: a progress bar and a status line, off the loop thread.

A thread samples the rig a few times a second (the cycle never formats or writes text).
On a terminal it redraws one line; otherwise (CI, a pipe) it prints a plain line when the
step or the rig's state has changed (a fault, the safe stop) and every few seconds.
"""
from __future__ import annotations

import sys
import threading
import time


class Progress:
    def __init__(self, stream=None, period_s: float = 0.25, plain_period_s: float = 5.0):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = period_s if self.tty else 0.5
        self.plain_period = plain_period_s
        self._stop = threading.Event()
        self._thread = None
        self._last_step = None
        self._last_plain = 0.0

    def start(self, rig, session) -> None:
        self.rig, self.total = rig, session.seq.total
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="progress", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._draw(final=True)
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._draw()

    def line(self) -> tuple[str, str, str | None]:
        rig = self.rig
        st = rig.status
        d = rig.decision
        state = d.state.name if d is not None else "IDLE"
        m = rig.meas
        est = rig.est
        if st is None:
            step, elapsed, total, frac = "-", 0.0, self.total, 0.0
        else:
            step = f"{min(st.index + 1, st.count)}/{st.count} {st.name or 'done'}"
            elapsed, total, frac = st.elapsed, st.total, st.progress
        bar_w = 24
        fill = int(round(frac * bar_w))
        bar = "#" * fill + "-" * (bar_w - fill)
        head = f"[{bar}] {elapsed:6.1f}/{total:.0f} s  {state:<8} step {step}"
        status = (f"r_g {est.r_g:5.3f}  nu {est.nu * 100:5.2f} %  omega_p {m.get('omega_p', 0):6.1f}"
                  f"  omega_s {m.get('omega_s', 0):6.1f} rad/s  F_s~{est.F_s / 1e3:5.1f} kN")
        return head, status, f"{state} {step}"

    def _draw(self, final: bool = False) -> None:
        try:
            head, status, step = self.line()
        except Exception:          # the rig is mid-update; the next sample will do
            return
        now = time.monotonic()
        if self.tty:
            text = f"\r{head} | {status}"
            self.stream.write(text[:200].ljust(120))
            self.stream.flush()
        elif final or step != self._last_step or now - self._last_plain >= self.plain_period:
            self._last_step, self._last_plain = step, now
            self.stream.write(f"{head} | {status}\n")
            self.stream.flush()
