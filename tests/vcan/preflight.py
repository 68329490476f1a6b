"""Guest scenarios: the interface preflight on real vcan interfaces: ready, missing, down,
FD configured on a classic interface; each refusal one line whose ``ip link`` fix, run,
makes the interface ready."""
from __future__ import annotations

import argparse
import contextlib
import io
from dataclasses import replace

from rig.can.bus import open_bus
from rig.can.config import default_config_path
from rig.can.preflight import preflight
from rig.commands import buscheck
from rig.errors import UserError
from vcan.common import CFG, sh


def _bus_check(spec: str) -> tuple[int, str, str]:
    """`rig bus-check SPEC` (its command function: the whole CLI imports more than the
    guest can afford); (exit status, stdout, the refusal line)."""
    out = io.StringIO()
    args = argparse.Namespace(spec=spec, config=str(default_config_path()), json=False)
    with contextlib.redirect_stdout(out):
        try:
            return buscheck.run(args), out.getvalue(), ""
        except UserError as exc:
            return 2, out.getvalue(), str(exc)


def ready() -> dict:
    """vcan0 as the guest set it up: ready; the table says what vcan has and has not."""
    pf = preflight("socketcan:vcan0", "vcan0", CFG.bus, CFG)
    rc, text, refusal = _bus_check("socketcan:vcan0")
    with open_bus("socketcan:vcan0", CFG) as bus:
        opened_with = bus.preflight.ok if bus.preflight else None
        events = bus.bus_events()
    return {"ok": pf.ok, "rows": pf.rows, "notes": pf.notes, "cli_rc": rc, "cli_text": text,
            "refusal": refusal, "open_bus_checked": opened_with, "events": events}


def _refused(spec: str, cfg) -> str:
    try:
        open_bus(spec, cfg).close()
    except UserError as exc:
        return str(exc)
    return ""


def _case(spec: str, dev: str, cfg, breakage: str | None, restore: str | None) -> dict:
    """Break the interface, try to open it, run the fix the refusal names, check again."""
    if breakage:
        sh(breakage)
    try:
        message = _refused(spec, cfg)
        pf = preflight(spec, dev, cfg)
        fixed = [sh(cmd) for cmd in pf.fixes]
        after = preflight(spec, dev, cfg)
        return {"message": message, "problems": pf.problems, "fixes": pf.fixes,
                "fix_status": [s for s, _ in fixed], "fix_output": [o for _, o in fixed],
                "ready_after_fix": after.ok, "after_problems": after.problems,
                "opens_after_fix": _refused(spec, cfg) == ""}
    finally:
        if restore:
            sh(restore)


def refusals() -> dict:
    fd = replace(CFG.bus, fd=True)
    out = {
        "missing": _case("socketcan:vcan7", "vcan7", CFG.bus, None, "ip link del dev vcan7"),
        "down": _case("socketcan:vcan1", "vcan1", CFG.bus, "ip link set vcan1 down", None),
        "fd_on_classic": _case("socketcan:vcan0", "vcan0", fd, None,
                               "ip link set vcan0 down && ip link set vcan0 mtu 16 && "
                               "ip link set vcan0 up"),
    }
    sh("ip link set vcan0 down && ip link set vcan0 mtu 16 && ip link set vcan0 up")
    rc, text, refusal = _bus_check("socketcan:vcan7")
    out["cli_missing"] = {"rc": rc, "text": text, "refusal": refusal}
    out["vcan0_after"] = sh("ip -details -json link show vcan0")[1]
    return out
