"""The lockstep bus (rig/can/lockstep_bus.py): a python-can interface of its own, found by
python-can through the ``can.interface`` entry point, that behaves as a python-can bus."""
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import can
import pytest

from rig.can.lockstep_bus import INTERFACE, LockstepBus

ROOT = Path(__file__).resolve().parents[1]


def test_python_can_finds_it_by_the_entry_point_pyproject_declares(tmp_path):
    """Through python-can's own lookup (can.Bus(interface=...)), as any python-can user
    (a CANopen master here) opens it once the package is installed: the distribution
    metadata is written as pip writes it, from pyproject.toml."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    points = project["entry-points"]["can.interface"]
    assert points == {INTERFACE: "rig.can.lockstep_bus:LockstepBus"}
    dist = tmp_path / "empact_rig-0.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: empact-rig\nVersion: 0.0\n")
    (dist / "entry_points.txt").write_text(
        "[can.interface]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()))
    code = """
import can, canopen
assert "rig_lockstep" in can.interfaces.VALID_INTERFACES
rx = can.Bus(interface="rig_lockstep", channel="ep-test")
assert type(rx).__module__ == "rig.can.lockstep_bus"
net = canopen.Network()
net.connect(interface="rig_lockstep", channel="ep-test")
net.send_message(0x601, b"\\x40\\x00\\x10\\x00\\x00\\x00\\x00\\x00")
m = rx.recv(1.0)
assert m is not None and m.arbitration_id == 0x601 and m.data[0] == 0x40, m
net.disconnect(); rx.shutdown()
print("ok")
"""
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def msg(fid, data=b"\x01", **kw):
    return can.Message(arbitration_id=fid, is_extended_id=False, data=data, **kw)


def test_it_behaves_as_a_python_can_bus():
    a = LockstepBus("lb-1")
    b, c = LockstepBus("lb-1", receive_own_messages=True), LockstepBus("lb-2")
    try:
        sent = msg(0x123, b"\x01\x02", timestamp=5.0)
        a.send(sent)
        got = b.recv(0.5)
        assert (got.arbitration_id, bytes(got.data), got.is_rx, got.channel) == \
            (0x123, b"\x01\x02", True, "lb-1")
        assert got is not sent and got.timestamp != 5.0     # stamped when sent
        assert a.recv(0) is None and c.recv(0) is None      # not its own, not another channel
        b.send(msg(0x124))
        own = b.recv(0.5)
        assert own.arbitration_id == 0x124 and own.is_rx is False   # receive_own_messages
        assert a.recv(0.5).arbitration_id == 0x124
        t0 = time.monotonic()
        assert a.recv(0.05) is None and time.monotonic() - t0 >= 0.04   # recv waits
        a.set_filters([{"can_id": 0x200, "can_mask": 0x7FF}])
        b.send(msg(0x124))
        b.send(msg(0x200))
        assert a.recv(0.5).arbitration_id == 0x200 and a.recv(0) is None
        assert a.protocol == can.CanProtocol.CAN_20
        with pytest.raises(can.CanOperationError, match="without fd"):
            a.send(msg(0x300, bytes(12), is_fd=True))
        kept = LockstepBus("lb-1", preserve_timestamps=True, fd=True)
        assert kept.protocol == can.CanProtocol.CAN_FD
        kept.send(msg(0x200, timestamp=7.25))      # the sender keeps its stamp
        assert a.recv(0.5).timestamp == 7.25
        kept.shutdown()
    finally:
        a.shutdown()
        b.shutdown()
        c.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.send(msg(0x126))


def test_a_bus_that_left_its_channel_gets_nothing_more():
    a, b = LockstepBus("lb-3"), LockstepBus("lb-3")
    b.shutdown()
    a.send(msg(0x100))                   # nobody left to receive it: no error
    assert b.drain(10) == []
    a.shutdown()
    c, d = LockstepBus("lb-3"), LockstepBus("lb-3")   # a channel is made again on demand
    c.send(msg(0x101))
    assert [m.arbitration_id for m in d.drain(10)] == [0x101]
    c.shutdown()
    d.shutdown()
