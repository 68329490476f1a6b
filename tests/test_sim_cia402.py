"""The simulated CiA 402 drive (rig/sim/cia402.py), configured by the start-up and run by
the rig's codec in lockstep (rig/canopen/codec.py BusLink): NMT and heartbeat, the state
machine's transitions, CST timing (targets at the next SYNC, values sampled at SYNC,
every n-th SYNC), the lost-link reactions chosen for the belt, EMCY on a trip and the
fault reset on the rising edge. About 2 s."""
import math
import struct

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.config import Section
from rig.can.dbc import STATUS_ENABLED, STATUS_FAULT, STATUS_WATCHDOG, load_dbc
from rig.canopen.codec import BusLink
from rig.canopen.config import drives_from_section
from rig.canopen.startup import Startup
from rig.sim.cia402 import (EMCY_HEARTBEAT, EMCY_OVERCURRENT, EMCY_PDO_LENGTH,
                            EMCY_RPDO_TIMEOUT, SimDrives, run_startup_lockstep)
from rig.sim.devices import HoldConfig

CFG = drives_from_section(Section.load("configs/rig-cia402-draft.yaml"), load_dbc())
DT = 1e-3
SENSORS = {"theta_mp": 5.0, "omega_mp": 0.0, "T_mp_act": 0.1, "theta_ms": 2.0,
           "omega_ms": 0.0, "T_ms_act": 0.3, "theta_d": 1.0, "omega_d": 100.0,
           "T_d_act": 50.0, "theta_l": 1.5, "omega_l": 30.0, "T_l_act": -40.0}
ON = {"T_mp": 0.5, "en_mp": True, "T_ms": 0.3, "en_ms": True, "T_d": 80.0, "en_d": True,
      "T_l": -60.0, "en_l": True}


class Rig:
    """The drives after the start-up, cycled by the rig's codec on both buses."""

    def __init__(self):
        self.sims = SimDrives.from_config(CFG)
        sts = [Startup(CFG, bus) for bus in CFG.buses]
        self.t = run_startup_lockstep(sts, self.sims, DT)
        assert all(st.ok for st in sts), [st.errors for st in sts]
        self.links = {bus: BusLink(CFG, bus, DT) for bus in CFG.buses}
        self.k = 0
        self.inbox = self.sims.transmit()
        self.sent: list[can.Message] = []
        self.emcy: list[tuple[int, int]] = []

    def cycle(self, commands, sensors=SENSORS, drop=lambda m: False):
        out = []
        for link in self.links.values():
            link.ingest(self.inbox, self.t)
            out += link.encode(commands, self.k, self.t)
        out = [m for m in out if not drop(m)]
        self.sims.receive(out, self.t)
        self.sims.check_watchdogs(self.t)
        torques = self.sims.torques()
        self.sims.feedback(sensors)
        self.inbox = self.sims.transmit()
        self.sent = out
        self.emcy += [(m.arbitration_id, m.data[0] | m.data[1] << 8) for m in self.inbox
                      if 0x081 <= m.arbitration_id <= 0x0FF]
        self.k += 1
        self.t = round(self.t + DT, 9)
        return torques

    def run(self, n, commands, **kw):
        for _ in range(n):
            torques = self.cycle(commands, **kw)
        return torques

    def values(self):
        out = {}
        for link in self.links.values():
            out.update(link.values)
        return out


@pytest.fixture
def rig():
    return Rig()


def test_enable_follow_and_disable(rig):
    T = rig.run(30, ON)
    assert T["AMP_P"] == pytest.approx(0.5, abs=3.5e-3 / 2)
    assert T["AMP_S"] == pytest.approx(0.3, abs=0.6e-3 / 2)
    assert T["INV_D"] == pytest.approx(80.0, abs=0.267 / 2)
    assert T["INV_L"] == pytest.approx(-60.0, abs=0.267 / 2)
    v = rig.values()
    assert all(v[k] == STATUS_ENABLED for k in ("mp_status", "ms_status", "d_status", "l_status"))
    for key, res in (("theta_mp", 2 * math.pi / 16384), ("omega_d", 2 * math.pi / 65536),
                     ("T_ms_act", 0.6e-3), ("T_l_act", 0.267)):
        assert v[key] == pytest.approx(SENSORS[key], abs=res / 2 + 1e-12), key
    off = dict(ON, en_mp=False, en_ms=False, en_d=False, en_l=False)
    T = rig.run(10, off)
    assert set(T.values()) == {0.0}
    assert {d.state for d in rig.sims.devices.values()} == {"SWITCHED ON"}


def test_targets_take_effect_at_the_next_sync_and_values_are_sampled_at_sync(rig):
    rig.run(10, ON)
    inv = rig.sims.devices["INV_D"]           # SYNC every 5th cycle on the sensors bus
    while rig.k % 5 != 1:
        rig.cycle(ON)
    torques = [rig.cycle(dict(ON, T_d=120.0))["INV_D"] for _ in range(5)]
    # the rig sends the new RPDO on the SYNC cycle: none before it, then applied at it
    assert torques[:4] == [pytest.approx(80.0, abs=0.14)] * 4
    assert torques[4] == pytest.approx(120.0, abs=0.14)
    # an RPDO alone changes nothing until the SYNC
    amp = rig.sims.devices["AMP_P"]
    rpdo = can.Message(arbitration_id=0x201, data=struct.pack("<Hh", 0x0F, 200),
                       is_extended_id=False)
    rig.sims.receive([rpdo], rig.t)
    assert amp.torque() == pytest.approx(0.5, abs=2e-3)
    rig.sims.receive([can.Message(arbitration_id=0x080, is_extended_id=False)], rig.t)
    assert amp.torque() == pytest.approx(200 * 3.5e-3)
    # a TPDO carries the value of its SYNC, not what the sensors say later
    sensors = dict(SENSORS, omega_d=200.0)
    rig.cycle(ON, sensors=sensors)            # SYNC of this cycle: sampled before it
    tpdo = [m for m in rig.inbox if m.arbitration_id == 0x183]
    assert tpdo and struct.unpack("<ii", tpdo[0].data)[1] == round(100.0 / (2 * math.pi) * 65536)
    assert inv.sensed["omega"] == 200.0


def test_tpdo_every_nth_sync(rig):
    ids = []
    for _ in range(12):
        rig.cycle(ON)
        ids.append(sorted(m.arbitration_id for m in rig.inbox if m.arbitration_id in (0x181, 0x281)))
    assert sum(0x181 in x for x in ids) == 12 and sum(0x281 in x for x in ids) == 3


FROM_RIG = (0x77F, 0x080, 0x201, 0x202, 0x203, 0x204)


@pytest.mark.parametrize("drop, emcy", [
    (lambda m: m.arbitration_id in FROM_RIG, (EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT)),  # all
    (lambda m: 0x200 < m.arbitration_id < 0x280, (EMCY_RPDO_TIMEOUT,)),            # RPDOs
])
def test_lost_link_reactions_keep_the_belt_clamped(rig, drop, emcy):
    rig.run(30, ON)
    held = dict(SENSORS)
    T = rig.run(26, ON, drop=drop)            # past the 20 ms consumer / deadline
    devs = rig.sims.devices
    assert devs["AMP_P"].state == "QUICK STOP ACTIVE" and devs["AMP_P"].holding
    assert devs["AMP_S"].state == "OPERATION ENABLED"
    assert T["AMP_S"] == pytest.approx(0.3, abs=0.6e-3 / 2)   # the last torque stays
    assert devs["INV_D"].state == devs["INV_L"].state == "SWITCH ON DISABLED"
    assert T["INV_D"] == T["INV_L"] == 0.0
    for cob in (0x081, 0x082, 0x083, 0x084):
        assert {code for c, code in rig.emcy if c == cob} & set(emcy), cob
    # the hold is a position loop at the angle of the loss
    pushed = dict(held, theta_mp=held["theta_mp"] + 0.1)
    rig.cycle(ON, sensors=pushed, drop=drop)
    T = rig.cycle(ON, sensors=pushed, drop=drop)
    assert T["AMP_P"] == pytest.approx(-HoldConfig().kp * 0.1, rel=1e-6)
    v = rig.values()                          # what the rig hears from the drives
    assert v["mp_status"] == v["ms_status"] == STATUS_ENABLED | STATUS_WATCHDOG
    assert v["d_status"] & STATUS_WATCHDOG             # its EMCY
    if drop(can.Message(arbitration_id=0x080)):        # no SYNC: no TPDO, the rig sees them age
        assert "INV_D_TPDO2" in rig.links["sensors"].stale(rig.t)
    else:                                              # its statusword: Switch on disabled
        assert not v["d_status"] & STATUS_ENABLED
    # the link comes back: error reset EMCY; the inverters stay off (their statusword
    # shows the rig they left Operation enabled: 0x00); the primary servo keeps its hold
    # where the rig saw its quick stop (0x0B), else the first enable operation ends it
    # (CiA 402 transition 16) and it follows the rig again
    seen = rig.links["drives"].state("AMP_P")
    rig.emcy.clear()
    rig.run(10, ON)
    assert (0x081, 0) in rig.emcy
    assert devs["AMP_P"].state == ("QUICK STOP ACTIVE" if seen == "QUICK STOP ACTIVE"
                                   else "OPERATION ENABLED")
    assert seen == ("OPERATION ENABLED" if drop(can.Message(arbitration_id=0x080))
                    else "QUICK STOP ACTIVE")
    assert devs["INV_D"].state == "SWITCH ON DISABLED"
    assert rig.cycle(ON)["AMP_S"] == pytest.approx(0.3, abs=0.6e-3 / 2)
    # the rig's release, then a fresh enable edge brings every drive back
    rig.run(5, dict(ON, en_mp=False, en_ms=False, en_d=False, en_l=False))
    T = rig.run(20, ON)
    assert {d.state for d in devs.values()} == {"OPERATION ENABLED"}
    assert T["INV_D"] == pytest.approx(80.0, abs=0.14)


def test_heartbeat_lost_while_the_rpdos_still_come(rig):
    """Only the rig's heartbeat stops: every drive reports it (EMCY 0x8130), the
    inverters drop their torque, the clamping servo keeps it; the primary servo's quick
    stop ends at the next RPDO's enable operation (transition 16: the rig, alive, is
    obeyed again) and the rig's status nibble says watchdog until the error reset."""
    rig.run(30, ON)
    T = rig.run(26, ON, drop=lambda m: m.arbitration_id == 0x77F)
    devs = rig.sims.devices
    assert {(c, code) for c, code in rig.emcy} >= {(c, EMCY_HEARTBEAT)
                                                   for c in (0x081, 0x082, 0x083, 0x084)}
    assert devs["INV_D"].state == devs["INV_L"].state == "SWITCH ON DISABLED"
    assert T["INV_D"] == 0.0
    assert T["AMP_S"] == pytest.approx(0.3, abs=0.6e-3 / 2)
    assert devs["AMP_P"].state == "OPERATION ENABLED"
    assert any("AMP_P (node 1): heartbeat of node 127 lost" in e and "quick stop (holds)" in e
               for e in rig.sims.events)
    v = rig.values()
    assert v["mp_status"] & STATUS_WATCHDOG and v["ms_status"] & STATUS_WATCHDOG


def test_trip_sends_emcy_with_its_code_and_reset_needs_the_rising_edge(rig):
    rig.run(10, ON)
    amp = rig.sims.devices["AMP_S"]
    amp.trip("over-current")
    T = rig.run(6, ON)
    assert (0x082, EMCY_OVERCURRENT) in rig.emcy
    assert T["AMP_S"] == 0.0 and amp.state == "FAULT"
    v = rig.values()
    assert v["ms_status"] & STATUS_FAULT
    assert rig.links["drives"].emcy_code("AMP_S") == EMCY_OVERCURRENT
    assert amp._od(0x603F) == EMCY_OVERCURRENT
    # fault reset: only on the rising edge of bit 7
    amp._control(0x80)
    assert amp.state == "SWITCH ON DISABLED" and amp._od(0x603F) == 0
    amp.trip("again")
    amp._control(0x80)                         # bit 7 still set: no edge
    assert amp.state == "FAULT"
    amp._control(0x00)
    amp._control(0x80)
    assert amp.state == "SWITCH ON DISABLED"


def test_state_machine_transitions():
    sims = SimDrives.from_config(CFG)
    d = sims.devices["AMP_P"]
    d.feedback(SENSORS)
    steps = [(0x0F, "SWITCH ON DISABLED"),     # no transition from Switch on disabled
             (0x06, "READY TO SWITCH ON"),     # 2
             (0x0F, "OPERATION ENABLED"),      # 3 + 4
             (0x07, "SWITCHED ON"),            # 5
             (0x0F, "OPERATION ENABLED"),      # 4
             (0x06, "READY TO SWITCH ON"),     # 8
             (0x07, "SWITCHED ON"),            # 3
             (0x06, "READY TO SWITCH ON"),     # 6
             (0x00, "SWITCH ON DISABLED"),     # 7
             (0x06, "READY TO SWITCH ON"), (0x0F, "OPERATION ENABLED"),
             (0x02, "SWITCH ON DISABLED"),     # 11 with 0x605A = 2 (EDS default): stop, off
             (0x06, "READY TO SWITCH ON"), (0x07, "SWITCHED ON"),
             (0x02, "SWITCH ON DISABLED"),     # 10
             (0x06, "READY TO SWITCH ON"), (0x0F, "OPERATION ENABLED"),
             (0x00, "SWITCH ON DISABLED")]     # 9
    for cw, state in steps:
        d._control(cw)
        assert d.state == state, hex(cw)
        assert (d.torque() != 0.0) == False     # noqa: E712  (no target set)
    # quick stop with 0x605A = 6: stays in Quick stop active and holds; 16 back
    d.node.sdo.download(0x605A, 0, struct.pack("<h", 6))
    for cw in (0x06, 0x0F, 0x02):
        d._control(cw)
    assert d.state == "QUICK STOP ACTIVE" and d.holding
    d._control(0x0F)
    assert d.state == "OPERATION ENABLED"      # 16
    d._control(0x02)
    d._control(0x00)
    assert d.state == "SWITCH ON DISABLED"     # 12


def test_nmt_and_heartbeat(rig):
    sims = rig.sims
    amp = sims.devices["AMP_P"]
    rig.run(10, ON)
    beats = []
    for _ in range(45):
        rig.cycle(ON)
        beats += [rig.t for m in rig.inbox if m.arbitration_id == 0x701]
    assert len(beats) in (2, 3)                 # 0x1017 = 20 ms
    assert all(m.data == b"\x05" for m in rig.inbox if m.arbitration_id == 0x701)
    # NMT stop while enabled: the abort connection option (hold)
    sims.receive([can.Message(arbitration_id=0, data=bytes([0x02, 1]), is_extended_id=False)],
                 rig.t)
    assert amp.nmt == 4 and amp.state == "QUICK STOP ACTIVE"
    # reset communication: boot-up message, pre-operational
    sims.receive([can.Message(arbitration_id=0, data=bytes([0x82, 1]), is_extended_id=False)],
                 rig.t)
    out = sims.transmit()
    assert any(m.arbitration_id == 0x701 and m.data == b"\x00" for m in out)
    assert amp.nmt == 127


def test_pdo_of_the_wrong_length_is_not_processed(rig):
    rig.run(10, ON)
    amp = rig.sims.devices["AMP_P"]
    rig.sims.receive([can.Message(arbitration_id=0x201, data=b"\x0f\x00\xff", is_extended_id=False),
                      can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)], rig.t)
    out = rig.sims.transmit()
    assert any(m.arbitration_id == 0x081 and m.data[:2] == struct.pack("<H", EMCY_PDO_LENGTH)
               for m in out)
    assert amp.torque() == pytest.approx(0.5, abs=2e-3)


_ROUND_TRIP = []


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(-500, 500), st.floats(-525, 525), st.floats(-8, 8), st.floats(-267, 267))
def test_values_reach_the_rig_within_the_drives_resolution(theta, omega, T_mp, T_d):
    """SI at the simulated drive -> its units at SYNC -> SI at the rig: within half a step
    (the drive's scaling from its dictionary, the rig's from its configuration)."""
    if not _ROUND_TRIP:
        rig = Rig()
        rig.run(10, ON)
        _ROUND_TRIP.append(rig)
    rig = _ROUND_TRIP[0]
    sensors = dict(SENSORS, theta_mp=theta, omega_mp=omega, T_mp_act=T_mp, theta_d=theta,
                   omega_d=omega, T_d_act=T_d)
    for _ in range(6):                       # one sensors-bus SYNC at least, TPDO2 too
        rig.cycle(ON, sensors=sensors)
    rig.cycle(ON, sensors=sensors)
    v = rig.values()
    for key, x, step in (("theta_mp", theta, 2 * math.pi / 16384),
                         ("omega_mp", omega, 2 * math.pi / 16384),
                         ("theta_d", theta, 2 * math.pi / 65536),
                         ("omega_d", omega, 2 * math.pi / 65536),
                         ("T_mp_act", T_mp, 3.5e-3), ("T_d_act", T_d, 0.267)):
        assert abs(v[key] - x) <= step / 2 + 1e-9, (key, v[key], x)
