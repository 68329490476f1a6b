"""The start-up master (rig/canopen/startup.py) against the simulated drives in lockstep
(rig/sim/cia402.py) with the proposed configuration configs/rig-cia402-draft.yaml: every
configured object written and read back, NMT start, Operation enabled, the one fault
reset; and each refusal as one line naming node, object and values: an SDO timeout, an
SDO abort (the drive lacks an object), a read-back mismatch, the wrong drive, a drive
refusing Operation enabled, a fault that persists, two devices with one node id, no
boot-up. Also the blocking runner over a python-can virtual bus. About 10 s (the boot-up
timeout runs 2 s of lockstep; the real-time run about 1 s)."""
import os
import threading
import time

import can

from plant.config import Section
from rig.can.dbc import load_dbc
from rig.canopen.config import drives_from_section
from rig.canopen.objects import state_of
from rig.canopen.startup import Startup, run_startup
from rig.sim.cia402 import EMCY_OVERCURRENT, SimDrive, SimDrives, run_startup_lockstep

DRAFT = "configs/rig-cia402-draft.yaml"
CFG = drives_from_section(Section.load(DRAFT), load_dbc())


def drives(eds_p: str, eds_s: str = "configs/eds/AMP_S.eds") -> SimDrives:
    """The two servos of the drives bus, from these EDS files, switched on."""
    sims = SimDrives([SimDrive("AMP_P", eds_p, 1, CFG.drives["AMP_P"].signals),
                      SimDrive("AMP_S", eds_s, 2, CFG.drives["AMP_S"].signals)])
    for d in sims.devices.values():
        d.power_on(0.0)
    return sims


def start(sims=None, bus="drives", cfg=CFG):
    sims = sims or SimDrives.from_config(cfg)
    st = Startup(cfg, bus)
    t = run_startup_lockstep([st], sims)
    return st, sims, t


def test_every_object_written_read_back_and_operation_enabled():
    sims = SimDrives.from_config(CFG)
    sts = [Startup(CFG, bus) for bus in CFG.buses]
    t = run_startup_lockstep(sts, sims)
    assert all(st.ok for st in sts), [st.errors for st in sts]
    assert t < 0.5                                     # lockstep cycles of 1 ms
    for d in CFG.cia402:
        sim = sims.devices[d.name]
        assert sim.state == "OPERATION ENABLED" and sim.nmt == 5
        # what the drive holds now is what the configuration says, object by object
        final = {(o.index, o.subindex): o.value for o in d.objects}
        assert {k: sim._od(*k) for k in final} == final
        # ... and so the drive scales as the rig does
        for key in ("rated_torque_mNm", "max_torque_permille", "gear", "feed"):
            assert getattr(sim.scale, key) == getattr(d.scaling, key), (d.name, key)
        assert sim.scale.Nm_per_permille == d.scaling.Nm_per_permille
        assert sim.scale.rad_per_position_unit == d.scaling.rad_per_position_unit
    lines = "\n".join(line for st in sts for line in st.lines)
    assert "AMP_P (node 1) on bus drives: Operation enabled" in lines
    assert "INV_L (node 4) on bus sensors: Operation enabled" in lines


def test_a_drive_in_fault_gets_one_reset_with_its_code():
    sims = SimDrives.from_config(CFG)
    sims.devices["AMP_S"].trip("before the start", EMCY_OVERCURRENT)
    st, _, _ = start(sims)
    assert st.ok, st.errors
    assert any("AMP_S (node 2) on bus drives: in Fault, 0x603F = 0x2310" in line
               for line in st.lines), st.lines
    assert sims.devices["AMP_S"].state == "OPERATION ENABLED"


def test_a_fault_that_persists_is_refused():
    sims = SimDrives.from_config(CFG)
    sims.devices["AMP_S"].trip("overtemperature", 0x4310, persist=True)
    st, _, _ = start(sims)
    assert not st.ok
    (line,) = st.errors
    assert line.startswith("AMP_S (node 2) on bus drives: ") and "0x603F = 0x4310" in line
    assert "\n" not in line
    assert sims.devices["AMP_P"].state == "OPERATION ENABLED"    # the other one went on


def test_a_drive_refusing_operation_enabled():
    sims = SimDrives.from_config(CFG)
    sims.devices["AMP_P"].sto = True               # its safe torque off input is active
    st, _, _ = start(sims)
    (line,) = st.errors
    assert line == ("AMP_P (node 1) on bus drives: refused Operation enabled: statusword "
                    "0x0223 (switched on) 500 ms after enable operation 0x000F "
                    "(canopen.timeouts.state_ms)")


def test_an_sdo_timeout_names_node_object_and_the_timeout():
    sims = SimDrives.from_config(CFG)
    drive = sims.devices["AMP_S"]
    answer = drive.node.sdo.on_request

    def deaf_to_6007(cob, data, t):   # the drive never answers writes of 0x6007
        if data[1:3] != b"\x07\x60":
            answer(cob, data, t)
    drive.node.sdo.on_request = deaf_to_6007
    st, _, _ = start(sims)
    (line,) = st.errors
    assert line == ("AMP_S (node 2) on bus drives: SDO write 0x6007 = 0: no answer within "
                    "100 ms (canopen.timeouts.sdo_ms)")


def test_an_sdo_abort_names_node_object_and_the_abort(tmp_path):
    """The drive's own dictionary lacks an object the (vendor's) EDS promised."""
    text = open("configs/eds/AMP_P.eds").read()
    head, rest = text.split("[605A]", 1)
    lacking = tmp_path / "AMP_P_lacking.eds"
    lacking.write_text(head + "[XXXX]" + rest.replace("\n[605A]", "\n[XXXX]"))
    st, _, _ = start(drives(str(lacking)))
    (line,) = st.errors
    assert line == ("AMP_P (node 1) on bus drives: SDO write 0x605A = 6 (lost_link: hold) "
                    "aborted: Code 0x06020000, Object does not exist")


def test_a_read_back_mismatch():
    sims = SimDrives.from_config(CFG)
    sims.devices["AMP_S"].node.add_read_callback(
        lambda index, subindex, od: 1000 if index == 0x6072 else None)   # the drive clamps
    st, _, _ = start(sims)
    (line,) = st.errors
    assert line == ("AMP_S (node 2) on bus drives: 0x6072 reads back 1000 after writing 1500 "
                    "(scaling.max_torque_permille)")


def test_the_wrong_drive_at_a_node_id():
    st, _, _ = start(drives("configs/eds/AMP_S.eds"))
    (line,) = st.errors
    assert line == ("AMP_P (node 1) on bus drives: product code 0x1018:02 is 0x00000002, "
                    "configs/eds/AMP_P.eds says 0x00000001: not the drive configured")


def test_two_devices_with_one_node_id_are_refused():
    twin = SimDrive("AMP_P", "configs/eds/AMP_P.eds", 1, CFG.drives["AMP_P"].signals)
    sims = SimDrives.from_config(CFG)
    sims.devices["AMP_P twin"] = twin
    twin.power_on(0.0)
    st, _, _ = start(sims)
    (line,) = st.errors
    assert line.startswith("AMP_P (node 1) on bus drives: ") and "node id 1" in line


def test_no_boot_up_is_refused_after_boot_ms():
    sims = SimDrives.from_config(CFG)
    del sims.devices["AMP_S"]                      # not connected
    st, _, t = start(sims)
    (line,) = st.errors
    assert line == ("AMP_S (node 2) on bus drives: no boot-up within 2000 ms of NMT reset "
                    "communication (canopen.timeouts.boot_ms)")
    assert 2.0 < t < 2.1


def test_run_startup_in_real_time_over_a_python_can_bus():
    """The same state machine, stepped by the blocking runner with the monotonic clock."""
    channel = f"startup-{os.getpid()}-{os.urandom(3).hex()}"
    rig = can.Bus(interface="virtual", channel=channel)
    dev = can.Bus(interface="virtual", channel=channel)
    sims = SimDrives.from_config(CFG)
    stop = threading.Event()

    def pump():
        while not stop.is_set():
            msg = dev.recv(timeout=0.0005)
            t = time.monotonic()
            sims.receive([msg] if msg is not None else [], t)
            sims.check_watchdogs(t)
            for m in sims.transmit():
                dev.send(m)
    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    try:
        st = run_startup(Startup(CFG, "drives"), rig)
    finally:
        stop.set()
        thread.join(5)
        rig.shutdown()
        dev.shutdown()
    assert st.ok, st.errors
    assert state_of(sims.devices["AMP_P"].statusword) == "OPERATION ENABLED"
