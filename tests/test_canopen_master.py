"""The simulated CiA 402 drive (rig/sim/cia402.py) behaves as the canopen package's own
master expects a drive to: canopen.BaseNode402 on a canopen.Network over python-can's
virtual bus, with the Notifier thread canopen uses, brings it from boot-up to Operation
enabled in cyclic synchronous torque mode, reads its statusword and position over PDOs
(SYNC and RPDO sent periodically by the library), and a fault reset works.

The drive is pumped by a thread of this test on its own virtual Bus (the drive itself is
stepped, never threaded). About 3 s (the library's fault reset waits its 0.4 s timeout).
"""
import math
import os
import queue
import threading
import time

import can
import canopen
import pytest

from rig.canopen.config import DeviceSignals
from rig.sim.cia402 import EMCY_OVERCURRENT, SimDrive

EDS = os.path.join(os.path.dirname(__file__), "..", "configs", "eds", "AMP_S.eds")
SIGNALS = DeviceSignals("theta_ms", "omega_ms", "T_ms_act", "ms_status", "T_ms", "en_ms",
                        "omega_ms_ref")
NODE = 5
PERIOD = 0.005
THETA = 1.2345          # rad at the motor: 16384 increments per revolution
INCREMENTS = round(THETA / (2 * math.pi) * 16384)


class Pump(threading.Thread):
    """Steps the simulated drive with the frames of its bus, in wall-clock time."""

    def __init__(self, channel: str):
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.drive = SimDrive("AMP_S", EDS, NODE, SIGNALS)
        self.drive.feedback({"theta_ms": THETA, "omega_ms": 0.0, "T_ms_act": 0.0})
        self.todo: queue.Queue = queue.Queue()
        self.stop = threading.Event()
        self.error = None

    def run(self) -> None:
        try:
            self.drive.power_on(time.monotonic())
            while not self.stop.is_set():
                msg = self.bus.recv(timeout=0.0005)
                t = time.monotonic()
                while not self.todo.empty():
                    self.todo.get()(self.drive)
                if msg is not None:
                    self.drive.receive(msg, t)
                self.drive.check_watchdogs(t)
                for m in self.drive.transmit():
                    self.bus.send(m)
        except Exception as exc:  # reported by the test
            self.error = exc
        finally:
            self.bus.shutdown()


@pytest.fixture
def master():
    channel = f"cia402-master-{os.getpid()}-{os.urandom(3).hex()}"
    pump = Pump(channel)
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    net.connect()
    node = canopen.BaseNode402(NODE, EDS)
    net.add_node(node)
    pump.start()
    try:
        yield net, node, pump
    finally:
        net.sync.stop()
        net.disconnect()
        pump.stop.set()
        pump.join(5)
    assert pump.error is None, pump.error


def test_base_node_402_enables_the_simulated_drive_and_resets_a_fault(master):
    net, node, pump = master
    node.nmt.state = "RESET COMMUNICATION"
    node.nmt.wait_for_bootup(2)
    assert node.nmt.state == "PRE-OPERATIONAL"
    # TPDO1: statusword + position on every SYNC (canopen's own PDO set-up over SDO)
    node.tpdo.read()
    node.tpdo[1].clear()
    node.tpdo[1].add_variable("Statusword")
    node.tpdo[1].add_variable("Position actual value")
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.tpdo.save()
    node.setup_402_state_machine()          # reads the PDO configuration back
    assert 0x6041 in node.tpdo_values and 0x6040 in node.rpdo_pointers
    node.nmt.state = "OPERATIONAL"
    net.sync.start(PERIOD)
    node.rpdo[1].start(PERIOD)              # controlword + target torque, every period

    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    node.check_statusword()
    assert node.statusword & 0x6F == 0x27
    assert node.tpdo[1]["Position actual value"].raw == INCREMENTS
    assert pump.drive.state == "OPERATION ENABLED"

    # a trip: Fault over the TPDO, EMCY with the code, one fault reset back to enabled
    node.emcy.reset()
    pump.todo.put(lambda d: d.trip("test"))
    emcy = node.emcy.wait(EMCY_OVERCURRENT, timeout=1.0)
    assert emcy is not None and emcy.code == EMCY_OVERCURRENT
    deadline = time.monotonic() + 1.0
    while not node.is_faulted() and time.monotonic() < deadline:
        node.check_statusword()
    assert node.state == "FAULT"
    assert node.sdo[0x603F].raw == EMCY_OVERCURRENT
    node.reset_from_fault()
    assert node.state == "OPERATION ENABLED"
    assert node.sdo[0x603F].raw == 0
    assert pump.drive.state == "OPERATION ENABLED"
