"""What the guest's scenarios share: the configuration, values for both ends, a second
process, a raw python-can socket (light imports only: this runs in the guest)."""
from __future__ import annotations

import multiprocessing
import subprocess
import time
import traceback

import can

from rig.can.config import CanConfig
CFG = CanConfig.default()
RIG_NODE, DEVICE_NODES = CFG.db.controller, CFG.db.device_nodes


def values_sent_by(nodes) -> dict:
    """A value for every signal ``nodes`` send, a third of the way up its raw range (true
    for a flag, the e-stop released): every frame carries something other than zero."""
    out = {}
    for fc in CFG.db.sent_by(nodes):
        for s in fc.signals:
            out[s.name] = True if s.is_bool else s.phys((s.raw_min + 2 * s.raw_max) // 3)
    out["estop"] = False
    return out


COMMANDS = values_sent_by([RIG_NODE])                               # the rig's commands
MEASURED = values_sent_by([n for n in DEVICE_NODES if n != "ESTOP"])  # the devices' feedback
_ctx = multiprocessing.get_context("fork")   # the child has every module imported already
BARRIER, EVENT = _ctx.Barrier, _ctx.Event


def raw(channel: str = "vcan0", **kw) -> can.BusABC:
    """A plain python-can socketcan bus (cansend, an e-stop panel, an injector)."""
    return can.Bus(interface="socketcan", channel=channel, **kw)


def send_as(nodes, values: dict, cycles: int, sleep_s: float, start=None) -> int:
    """Another sender on vcan0, a plain socket: the frames ``nodes`` send with ``values``,
    ``cycles`` cycles (after the barrier ``start``); returns how many went."""
    from rig.can.endpoint import Endpoint

    ep = Endpoint(CFG, nodes)
    n = 0
    with raw("vcan0") as bus:
        if start is not None:
            start.wait(300)
        for k in range(cycles):
            for m in ep.encode(values, k, k * 1e-3):
                bus.send(m)
                n += 1
            time.sleep(sleep_s)
    return n


class Peer:
    """``fn(*args)`` in a second process; ``result()`` is what it returned (its exception
    re-raised here with the child's traceback)."""

    def __init__(self, fn, *args):
        self._rx, tx = _ctx.Pipe(duplex=False)

        def main():
            try:
                tx.send(("ok", fn(*args)))
            except BaseException:   # noqa: BLE001 - back to the parent
                tx.send(("error", traceback.format_exc()))

        self.proc = _ctx.Process(target=main, daemon=True)
        self.proc.start()

    def result(self, timeout: float = 60.0):
        if not self._rx.poll(timeout):
            self.proc.kill()
            raise TimeoutError("the second process gave no result")
        status, value = self._rx.recv()
        self.proc.join(5)
        if status != "ok":
            raise RuntimeError(f"in the second process:\n{value}")
        return value


def sh(cmd: str) -> tuple[int, str]:
    """Run a shell command (an ``ip link`` fix); (exit status, output)."""
    p = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=30)
    return p.returncode, (p.stdout + p.stderr).strip()


def wait_for(cond, timeout: float = 10.0, step: float = 0.01):
    """Poll ``cond()`` until it is true (returns it) or ``timeout`` s passed (returns the
    last value)."""
    end = time.monotonic() + timeout
    while True:
        v = cond()
        if v or time.monotonic() > end:
            return v
        time.sleep(step)
