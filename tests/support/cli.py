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
