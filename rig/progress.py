"""The operator's view of a run: a progress bar and a status line, off the loop thread.

A thread samples the rig a few times a second through RigCycle's public attributes
(``decision``, ``status``, ``est``, ``meas``, ``requests``); the cycle never formats or
writes text. On a terminal it redraws in place, fitted to the terminal's width at every
redraw: one line where head and status fit, else two (the head: bar, elapsed / nominal
total, state, step; the status: r_g, nu, omega_p, omega_s, F_s), no line longer than
the terminal is wide, and every line it rewrites cleared to its end (ESC [K). Without a
terminal (CI, a pipe) it writes no escape codes: a plain line when the step or the
rig's state has changed (a fault, the safe stop) and every few seconds.

States say what happened: RUNNING, STOPPING (the sequence is done, the safe stop runs),
SAFE; ABORT for a planned end (a wait timing out with on_timeout abort, an abort rule of
the sequence), E-STOP for an e-stop (Ctrl-C, SIGTERM, the e-stop frame), FAULT for
anything else the supervisor stopped the rig for. An estimate is shown only where it is
defined: nu only while |omega_p| is at least limits.nu.omega_min (below it the slip of a
standing belt is noise over a vanishing speed).

Timing: a lockstep run shows how fast it runs against the wall clock (``3.1x`` with
--fast); a paced run that falls behind the wall clock says ``BEHIND 0.7x``.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import deque

__all__ = ["Progress", "state_label", "terminal_columns", "fit", "CLEAR_EOL", "timing_lines"]

CLEAR_EOL = "\x1b[K"          # erase from the cursor to the end of the line
_UP = "\x1b[{}A"              # cursor up N lines
BEHIND = 0.95                 # a paced run below this fraction of real time is behind
_PACE_WINDOW_S = 3.0          # the speed factor is measured over the last 3 s of wall time


def terminal_columns(stream, default: int = 80) -> int:
    """The width of the terminal ``stream`` writes to: $COLUMNS where set (as
    shutil.get_terminal_size reads it), else the terminal's own (asked at every call, so
    a resized window is followed), else ``default``."""
    env = os.environ.get("COLUMNS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return os.get_terminal_size(stream.fileno()).columns or default
    except (AttributeError, OSError, ValueError):
        return default


def state_label(rig) -> str:
    """What the rig is doing, in words that mean what they say (module docstring)."""
    from rig.safety.supervisor import State
    d = rig.decision
    if d is None:
        return "IDLE"
    if d.state != State.FAULT:
        return d.state.name
    if rig.requests.get("estop") or rig.meas.get("estop"):
        return "E-STOP"
    st = rig.status
    if st is not None and st.abort_reason:
        return "ABORT"
    return "FAULT"


class Progress:
    def __init__(self, stream=None, period_s: float = 0.25, plain_period_s: float = 5.0,
                 clock=time.monotonic):
        self.stream = stream or sys.stderr
        self._clock = clock             # the wall clock the run's speed is measured on
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = period_s if self.tty else 0.5
        self.plain_period = plain_period_s
        self._stop = threading.Event()
        self._thread = None
        self._last_key = None
        self._last_plain = 0.0
        self._drawn = 0                 # terminal lines of the last redraw
        self._pace: deque = deque()     # (wall [s], sequence elapsed [s]) samples
        self.behind = False             # a paced run fell behind the wall clock (sticky)
        self.total = self.longest = 0.0
        self.omega_min = 0.0
        self.lockstep = self.paced = False

    def start(self, rig, session) -> None:
        self.rig = rig
        self.total, self.longest = session.seq.total, session.seq.longest
        self.omega_min = session.rc.limits.nu_omega_min
        self.lockstep = session.spec.is_sim
        self.paced = self.lockstep and not session.fast
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="progress", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._draw(final=True)
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._draw()

    # -- what is shown ---------------------------------------------------------------
    def _speed(self, st, running: bool) -> str:
        """The run's speed against the wall clock over the last few seconds ('' where it
        is not measured: while the sequence's clock does not run, i.e. before the rig
        runs and once it stops, and on the real-time loop)."""
        if not self.lockstep or st is None or st.done or not running:
            self._pace.clear()
            return ""
        now = self._clock()
        pace = self._pace
        pace.append((now, st.elapsed))
        while len(pace) > 2 and now - pace[1][0] >= _PACE_WINDOW_S:
            pace.popleft()
        w0, e0 = pace[0]
        if now - w0 < 1.0:
            return ""
        factor = (st.elapsed - e0) / (now - w0)
        if self.paced:
            if factor < BEHIND:
                self.behind = True
                return f"BEHIND {factor:.1f}x"
            return ""
        return f"{factor:.1f}x"

    def fields(self) -> tuple[str, str, str]:
        """(head, status, key): the head (bar, times, state, step), the status (the
        estimates and speeds) and what a plain line is written again for (state, step)."""
        rig = self.rig
        st = rig.status
        state = state_label(rig)
        m, est = rig.meas, rig.est
        if st is None:
            step, elapsed, frac = "-", 0.0, 0.0
        else:
            step = f"{min(st.index + 1, st.count)}/{st.count} {st.name or 'done'}"
            elapsed, frac = st.elapsed, st.progress
        speed = self._speed(st, state == "RUNNING")
        fill = int(round(frac * 20))
        head = (f"[{'#' * fill}{'-' * (20 - fill)}] {elapsed:5.1f}/{self.total:.1f} s  "
                f"{state:<8} step {step}")
        if speed:
            head = f"{head}  {speed}"
        w_p = m.get("omega_p")
        w_s = m.get("omega_s")
        nu = (f"{est.nu * 100:5.2f} %" if w_p is not None and abs(w_p) >= self.omega_min
              else "    - %")
        status = (f"r_g {est.r_g:5.3f}  nu {nu}  omega_p {_num(w_p, 6, 1)}  omega_s "
                  f"{_num(w_s, 6, 1)} rad/s  F_s {est.F_s / 1e3:4.1f} kN")
        return head, status, f"{state} {step}"

    def layout(self, columns: int) -> list[str]:
        """The lines of one redraw on a terminal ``columns`` wide: one where head and
        status fit beside each other, else two; each at most columns - 1 characters (a
        character in the last column makes some terminals wrap)."""
        head, status, _ = self.fields()
        room = max(10, columns - 1)
        one = f"{head} | {status}"
        lines = [one] if len(one) <= room else [head, status]
        return [fit(line, room) for line in lines]

    # -- drawing -----------------------------------------------------------------------
    def _draw(self, final: bool = False) -> None:
        try:
            if self.tty:
                lines = self.layout(terminal_columns(self.stream))
            else:
                head, status, key = self.fields()
        except Exception:          # the rig is mid-update; the next sample will do
            return
        if self.tty:
            # back to the first line drawn last time, then every line rewritten and
            # cleared to its end (a shorter line leaves nothing of the longer one behind)
            # (a redraw with fewer lines than the last clears the ones left over)
            up = _UP.format(self._drawn - 1) if self._drawn > 1 else ""
            lines += [""] * (self._drawn - len(lines))
            self.stream.write(up + "\r" + "\n".join(line + CLEAR_EOL for line in lines))
            self.stream.flush()
            self._drawn = len(lines)
            return
        now = time.monotonic()
        if final or key != self._last_key or now - self._last_plain >= self.plain_period:
            self._last_key, self._last_plain = key, now
            self.stream.write(f"{head} | {status}\n")
            self.stream.flush()


def _num(x, width: int, digits: int) -> str:
    return f"{x:{width}.{digits}f}" if isinstance(x, (int, float)) else "-".rjust(width)


def fit(line: str, room: int) -> str:
    """``line`` cut to ``room`` characters (the cut marked with '~')."""
    return line if len(line) <= room else line[:room - 1] + "~"


def timing_lines(res, seq, compile_s: float | None = None) -> list[str]:
    """The run's time in the summary of `rig run`: the sequence's real duration beside
    its nominal total and worst case (rig/sequence: the one total `rig check` shows),
    the loop's speed against the wall clock (the loop's own wall time: neither the
    plant's compile nor opening and closing the log is in it), and, for a paced run
    that fell behind the wall clock, how far (one line, also while it ran: BEHIND)."""
    t = res.timing or {}
    st = res.rig.status if res.rig is not None else None
    lines = []
    ran = f"sequence {st.elapsed:.2f} s" if st is not None else "sequence not started"
    lines.append(f"{ran} (nominal {seq.total:.2f} s, at most {seq.longest:.2f} s)")
    wall = t.get("wall_s") or res.wall_time
    factor = res.sim_time / wall if wall > 0 else 0.0
    lines.append(f"{res.sim_time:.2f} s of rig time in {wall:.2f} s wall ({factor:.1f}x), "
                 f"{res.cycles} cycles, overruns {t.get('overruns', 0)}, "
                 f"missed {t.get('missed', 0)}")
    if compile_s is not None:
        lines.append(f"plant model compiled in {compile_s:.1f} s before the run (once after "
                     "an install or an edit; not in the figures above)")
    behind = t.get("behind_s", 0.0)
    if t.get("paced") and (behind > 0.05 * max(res.sim_time, 1.0) or factor < BEHIND):
        lines.append(f"BEHIND the wall clock: the paced run fell {behind:.2f} s behind "
                     f"({factor:.2f}x real time; cycles up to "
                     f"{t.get('lateness_us_max', 0) / 1e3:.1f} ms late, compute p99 "
                     f"{t.get('compute_us_p99', 0) / 1e3:.2f} ms of the "
                     f"{res.sim_time / max(res.cycles, 1) * 1e3:.0f} ms step): this machine "
                     "did not keep real time (--fast runs unpaced)")
    return lines
