"""`rig run` as an operator starts it, in a process of its own (no tests here)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_and_act(args: list, act, timeout: float = 120.0) -> tuple[int, str, str]:
    """``python -m rig.cli run ARGS`` paced to the wall clock (no --fast), and once its
    progress (stderr) says RUNNING, ``act(process)``: a signal, a kill. Returns (exit
    status, stdout, the whole stderr)."""
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", *map(str, args)], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for line in p.stderr:
            seen.append(line)
            if "RUNNING" in line:
                break
        else:
            raise AssertionError(f"no RUNNING progress line: {''.join(seen)}")
        act(p)
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, out, "".join(seen) + err


def run_in_terminal(args: list, columns: int, timeout: float = 120.0) -> tuple[int, str, str]:
    """``python -m rig.cli ARGS`` with its stderr on a pseudo-terminal ``columns`` wide (and
    24 lines; $COLUMNS unset, so the terminal's own size is what the rig reads). Returns
    (exit status, stdout, everything the process wrote to the terminal, escape codes
    included)."""
    import fcntl
    import os
    import pty
    import select
    import struct
    import termios
    import time

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["TERM"] = "xterm"
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", *map(str, args)], cwd=ROOT,
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave,
                         env=env)
    os.close(slave)
    chunks = []
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:              # EIO: every writer has closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif p.poll() is not None:
                break
        out = p.communicate(timeout=max(1.0, deadline - time.monotonic()))[0]
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, out.decode(), b"".join(chunks).decode(errors="replace")
