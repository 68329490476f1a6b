"""A private network namespace for cross-process runs on machines without kernel CAN.

python-can's udp_multicast carries the frames between `rig sim` and `rig run`; inside a
namespace made for the purpose, loopback is the only link, so no frame can leave the
machine. As root ``unshare -n`` keeps the real-time permissions (SCHED_FIFO, mlockall);
otherwise ``unshare -rn`` maps the user to root in a new user namespace (no SCHED_FIFO).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from rig.can.config import default_config_path

VM_STALE_MS = 50      # ms: rig-side feedback staleness for a rehearsal on a VM that stalls
VM_STALL_MS = 150     # ms: hold-up of a process (the host preempting this VM, back to back)
                      # a whole-chain rehearsal (rig bench loop) tolerates: feedback
                      # staleness, the devices' watchdog and the loop's stall limit
VM_NOTE = ("VM rehearsal: configs/rig.yaml with the rig's feedback staleness, the simulated "
           "devices' watchdog (sim.device_watchdog_ms) and the loop stall limit "
           "(watchdogs.stall_ms) raised to {ms:g} ms and the overrun budget opened, because "
           "on these shared 2-vCPU VMs either process is held up for tens of ms now and then "
           "(cyclictest beside gives the machine's own timer latency; the Python loops see "
           "longer hold-ups when the machine is loaded); a real rig keeps the shipped limits "
           "(feedback 5-40 ms, devices 20 ms, stall 50 ms). loop_shipped_limits_exceeded "
           "counts what the shipped limits would have faulted")

SETUP = ("ip link set lo up && ip link set lo multicast on && "
         "ip route add 224.0.0.0/4 dev lo")
GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"


def unshare_argv() -> list[str]:
    return ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-rn"]


def available() -> tuple[bool, str]:
    """(usable, reason): can this machine make a namespace with multicast on loopback?"""
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return False, f"'{tool}' is not installed (util-linux / iproute2)"
    try:
        p = subprocess.run(unshare_argv() + ["sh", "-c", SETUP], capture_output=True,
                           text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"cannot run unshare: {exc}"
    if p.returncode != 0:
        return False, f"private network namespace refused: {p.stderr.strip()[:200]}"
    return True, ""


def run(script: str, timeout: float, cwd: str | None = None) -> subprocess.CompletedProcess:
    """Run a shell script inside a fresh namespace with multicast loopback set up."""
    return subprocess.run(unshare_argv() + ["sh", "-c", f"{SETUP} && {script}"],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd)


def vm_rehearsal_config(out: Path, stale_ms: float | None = VM_STALE_MS,
                        device_watchdog_ms: float | None = None,
                        stall_ms: float | None = None) -> Path:
    """configs/rig.yaml for a two-process rehearsal on a machine like these VMs, which
    stall for tens of ms now and then: the rig-side feedback staleness limits raised to
    ``stale_ms`` and the overrun budget opened, so a stall of the simulator process is
    not taken for a lost device; ``device_watchdog_ms`` and ``stall_ms`` (None: as
    shipped) raise the devices' own watchdog and the loop's single-stall limit, so a
    stall of the rig process is not taken for a lost controller either.
    ``stale_ms=None``: the shipped limits. The DBC is copied beside it."""
    rig_yaml = default_config_path()
    text = rig_yaml.read_text(encoding="utf-8")
    if stale_ms is not None:
        def raise_limit(m):
            ms = float(m.group(1))
            return m.group(0) if ms == 0 else f"stale_ms: {max(ms, stale_ms):g}"
        text = re.sub(r"stale_ms:\s*([0-9.]+)", raise_limit, text)
        text = re.sub(r"overrun_budget:\s*\d+", "overrun_budget: 1000", text)
    for key, ms in (("device_watchdog_ms", device_watchdog_ms), ("stall_ms", stall_ms)):
        if ms is not None:
            text, n = re.subn(rf"(\n\s+{key}:\s*)([0-9.]+)",
                              lambda m: f"{m.group(1)}{max(float(m.group(2)), ms):g}", text)
            if n != 1:
                raise ValueError(f"{rig_yaml}: no single '{key}:' to raise")
    out = Path(out)
    path = out / "rig.yaml"
    path.write_text(text, encoding="utf-8")
    (out / "empact.dbc").write_text((rig_yaml.parent / "empact.dbc").read_text(encoding="utf-8"))
    return path
