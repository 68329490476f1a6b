"""The rig's CiA 402 PDO codec (rig/canopen/codec.py) against the canopen package's own
PDO encoding of the same mapping (canopen.pdo.PdoMap over the EDS's object dictionary),
its scaling within the drive's resolution, the status nibble and controlword tables, and
malformed frames: refused and counted, never raising."""
import math

import can
import canopen
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.config import Section
from rig.can.dbc import (STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED, STATUS_WATCHDOG,
                         load_dbc)
from rig.canopen.codec import BusLink, controlword, pdo_struct, pdo_table, status_nibble
from rig.canopen.config import drives_from_section

EDS = "configs/eds/AMP_P.eds"
TX_ROLES = ["position_actual", "velocity_actual", "statusword", "torque_actual",
            "mode_display"]
BITS = {"statusword": 16, "position_actual": 32, "velocity_actual": 32, "torque_actual": 16,
        "mode_display": 8}
OD_NAME = {"statusword": "Statusword", "position_actual": "Position actual value",
           "velocity_actual": "Velocity actual value", "torque_actual": "Torque actual value",
           "mode_display": "Modes of operation display", "controlword": "Controlword",
           "target_torque": "Target torque"}
SETTINGS = settings(deadline=None, max_examples=60,
                    suppress_health_check=[HealthCheck.too_slow])


def config(tpdos, rpdo=("controlword", "target_torque"), rated=3500, max_t=1714,
           gear=(1, 1), feed=(16384, 1), velocity="position_units_per_s"):
    tp = "\n".join(f"      - {{map: [{', '.join(m)}]}}" for m in tpdos)
    text = f"""
canopen: {{sync_hz: {{can: 1000}}}}
drives:
  AMP_P:
    profile: cia402
    node_id: 3
    eds: {EDS}
    scaling: {{rated_torque_mNm: {rated}, max_torque_permille: {max_t}, gear: {list(gear)},
              feed: {list(feed)}, velocity_unit: {velocity}}}
    rpdo:
      - {{map: [{', '.join(rpdo)}]}}
    tpdo:
{tp}
"""
    return drives_from_section(Section.from_text(text, "rig.yaml"), load_dbc())


def canopen_node():
    """The same drive's object dictionary as the canopen package holds it."""
    net = canopen.Network()
    node = net.create_node(3, EDS)
    node.tpdo.read(from_od=True)
    node.rpdo.read(from_od=True)
    return node


NODE = canopen_node()


def canopen_pdo(pdo_map, names):
    pdo_map.clear()
    for name in names:
        pdo_map.add_variable(OD_NAME[name])
    return pdo_map


@st.composite
def tpdo_layouts(draw):
    """The four objects the cycle reads (and maybe the mode display), in any order,
    split into PDOs of at most 8 bytes."""
    names = draw(st.permutations(TX_ROLES[:4] + (["mode_display"] if draw(st.booleans()) else [])))
    pdos, cur, bits = [], [], 0
    for n in names:
        if cur and (bits + BITS[n] > 64 or draw(st.booleans())):
            pdos.append(cur)
            cur, bits = [], 0
        cur.append(n)
        bits += BITS[n]
    pdos.append(cur)
    return pdos[:2] if len(pdos) <= 2 else None


def raw_value(name, draw):
    lo, hi = {16: (-2 ** 15, 2 ** 15 - 1), 32: (-2 ** 31, 2 ** 31 - 1), 8: (-128, 127)}[BITS[name]]
    if name == "statusword":
        lo, hi = 0, 0xFFFF
    if name == "mode_display":
        return 10
    return draw(st.integers(lo, hi))


@SETTINGS
@given(st.data())
def test_tpdo_decoding_matches_canopen_encoding(data):
    layout = data.draw(tpdo_layouts())
    if layout is None:
        return
    gear = data.draw(st.sampled_from([(1, 1), (16, 1), (3, 7)]))
    feed = data.draw(st.sampled_from([(16384, 1), (4096, 1), (1000, 3)]))
    cfg = config(layout, gear=gear, feed=feed)
    d = cfg.drives["AMP_P"]
    link = BusLink(cfg, "can", 1e-3)
    raws = {}
    for number, names in enumerate(layout, 1):
        pdo = canopen_pdo(NODE.tpdo[number], names)
        for name in names:
            raws[name] = raw_value(name, data.draw)
            pdo[OD_NAME[name]].raw = raws[name]
        frame = can.Message(arbitration_id=d.tpdos[number - 1].cob_id, data=bytes(pdo.data),
                            is_extended_id=False)
        assert link.ingest([frame], 0.001 * number) == 1
        assert pdo_struct(d.tpdos[number - 1]).unpack(bytes(pdo.data)) == \
            tuple(raws[n] for n in names)
    v = link.values
    k = 2 * math.pi * (gear[0] / gear[1]) / (feed[0] / feed[1])
    assert v["theta_mp"] == pytest.approx(raws["position_actual"] * k, rel=1e-12)
    assert v["omega_mp"] == pytest.approx(raws["velocity_actual"] * k, rel=1e-12)
    assert v["T_mp_act"] == pytest.approx(raws["torque_actual"] * 3.5e-3, rel=1e-12)
    sw = raws["statusword"]
    assert v["mp_status"] == status_nibble(link.state("AMP_P"), sw)
    assert link.stats["length"] == link.stats["unknown_id"] == 0


@SETTINGS
@given(st.permutations(["controlword", "target_torque"]),
       st.floats(-20.0, 20.0, allow_nan=False), st.booleans())
def test_rpdo_encoding_matches_canopen_decoding_and_scales_within_resolution(order, T, en):
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]], rpdo=order)
    link = BusLink(cfg, "can", 1e-3)
    frames = link.encode({"T_mp": T, "en_mp": en}, cycle=1)
    (rpdo,) = [m for m in frames if m.arbitration_id == 0x203]
    pdo = canopen_pdo(NODE.rpdo[1], order)
    pdo.data = bytearray(rpdo.data)
    cw = pdo["Controlword"].raw
    assert cw == controlword(None, en, armed=en)
    raw = pdo["Target torque"].raw
    if cw != 0x0F:
        assert raw == 0                   # no target without enable operation
        return
    step = 3.5e-3                         # N m per mille of 3.5 N m
    clamp = 1714 * step
    expect = max(-clamp, min(clamp, T))
    assert abs(raw * step - expect) <= step / 2 + 1e-12
    assert abs(raw) <= 1714


@SETTINGS
@given(st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans(), st.booleans())
def test_malformed_or_unknown_frames_are_refused_and_counted(cob, payload, ext, rtr):
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]])
    link = BusLink(cfg, "can", 1e-3)
    before = dict(link.values)
    d = cfg.drives["AMP_P"]
    known = {p.cob_id: p.length for p in d.tpdos}
    known.update({d.emcy_id: 8, d.heartbeat_id: 1})
    msg = can.Message(arbitration_id=cob, data=payload, is_extended_id=ext,
                      is_remote_frame=rtr, check=False)
    taken = link.ingest([msg], 0.5)
    s = link.stats
    if ext or rtr or cob not in known:
        assert taken == 0 and link.values == before
        assert s["unknown_id"] + s["ignored"] == 1
    elif len(payload) != known[cob]:
        assert taken == 0 and s["length"] == 1 and link.values == before
        assert any("rejected" in e for e in link.events())
    else:
        assert taken == 1
    assert s["errors"] == 0


def test_position_counter_wraps_into_a_continuous_angle():
    cfg = config([["position_actual", "velocity_actual"], ["statusword", "torque_actual"]])
    link = BusLink(cfg, "can", 1e-3)
    pdo = cfg.drives["AMP_P"].tpdos[0]
    step = 2 * math.pi / 16384
    for k, raw in enumerate([2 ** 31 - 10, -2 ** 31 + 5, -2 ** 31 + 20]):
        link.ingest([can.Message(arbitration_id=pdo.cob_id, is_extended_id=False,
                                 data=pdo_struct(pdo).pack(raw, 0))], k * 1e-3)
    # 2^31 - 10 -> -2^31 + 5 is +15 counts, then +15 more: 30 counts past the first value
    assert link.values["theta_mp"] == pytest.approx((2 ** 31 - 10 + 30) * step)


def test_status_nibble_table():
    OE, QSA = "OPERATION ENABLED", "QUICK STOP ACTIVE"
    assert status_nibble(OE, 0x1237) == STATUS_ENABLED
    assert status_nibble(QSA, 0x0217) == STATUS_ENABLED | STATUS_WATCHDOG
    assert status_nibble("FAULT", 0x0218) == STATUS_FAULT
    assert status_nibble("SWITCHED ON", 0x0233) == 0
    assert status_nibble("SWITCHED ON", 0x0233, dropped=True) == STATUS_FAULT
    assert status_nibble(OE, 0x1237 | 0x0800) == STATUS_ENABLED | STATUS_TRIPPED
    assert status_nibble(OE, 0x12B7) == STATUS_ENABLED               # warning: no bit
    assert status_nibble(OE, 0x1237, emcy="communication") == STATUS_ENABLED | STATUS_WATCHDOG
    assert status_nibble(OE, 0x1237, emcy="protection") == (STATUS_ENABLED | STATUS_FAULT
                                                            | STATUS_TRIPPED)
    assert status_nibble(OE, 0x1237, nmt_ok=False) == STATUS_ENABLED | STATUS_FAULT
    assert status_nibble("UNKNOWN", 0xFFFF) & STATUS_FAULT


def test_controlword_table():
    SOD, RTSO, SO, OE, QSA = ("SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON",
                              "OPERATION ENABLED", "QUICK STOP ACTIVE")
    # armed (after an enable edge): walked to Operation enabled
    assert [controlword(s, True, True) for s in (None, SOD, RTSO, SO, OE, QSA)] == \
        [0x0F, 0x06, 0x0F, 0x0F, 0x0F, 0x0F]
    # left Operation enabled by itself: not taken back; a quick stop's hold is kept
    assert [controlword(s, True, False) for s in (SOD, SO, QSA, "FAULT")] == \
        [0x00, 0x00, 0x0B, 0x00]
    # en = 0: disable operation (torque off, power stage ready), disable voltage from a
    # quick stop or a fault
    assert [controlword(s, False, False) for s in (None, OE, SO, QSA, "FAULT")] == \
        [0x07, 0x07, 0x07, 0x00, 0x00]


def test_drive_leaving_operation_enabled_is_a_fault_until_disabled():
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]])
    link = BusLink(cfg, "can", 1e-3)
    d = cfg.drives["AMP_P"]
    status_pdo = d.tpdos[1]

    def statusword(sw, t):
        data = pdo_struct(status_pdo).pack(sw, 0)
        link.ingest([can.Message(arbitration_id=status_pdo.cob_id, data=data,
                                 is_extended_id=False)], t)

    link.encode({"T_mp": 0.5, "en_mp": True}, 0)          # the enable edge
    statusword(0x1237, 0.001)
    assert link.values["mp_status"] == STATUS_ENABLED
    statusword(0x0250, 0.002)                              # dropped to Switch on disabled
    assert link.values["mp_status"] == STATUS_FAULT
    frames = link.encode({"T_mp": 0.5, "en_mp": True}, 1)
    assert frames[0].data[:2] == b"\x00\x00"               # not taken back
    link.encode({"T_mp": 0.0, "en_mp": False}, 2)           # the rig's release
    assert link.values["mp_status"] == 0


def test_emcy_and_heartbeat_reach_the_nibble_and_events():
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]])
    link = BusLink(cfg, "can", 1e-3)
    d = cfg.drives["AMP_P"]
    emcy = can.Message(arbitration_id=d.emcy_id, data=bytes.fromhex("1023030000000000"),
                       is_extended_id=False)
    link.ingest([emcy], 0.1)
    assert link.values["mp_status"] & STATUS_TRIPPED and link.emcy_code("AMP_P") == 0x2310
    assert any("EMCY 0x2310" in e for e in link.events())
    link.ingest([can.Message(arbitration_id=d.emcy_id, data=bytes(8), is_extended_id=False)],
                0.2)
    assert link.values["mp_status"] == 0 and link.emcy_code("AMP_P") == 0
    link.ingest([can.Message(arbitration_id=d.heartbeat_id, data=b"\x00",
                             is_extended_id=False)], 0.3)
    assert link.values["mp_status"] & STATUS_FAULT
    assert any("boot-up" in e for e in link.events())
    assert link.age("AMP_P_HB", 0.35) == pytest.approx(0.05)


def test_frames_of_a_cycle_and_the_last_word():
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]])
    link = BusLink(cfg, "can", 1e-3)
    ids = [[m.arbitration_id for m in link.encode({"T_mp": 0.1, "en_mp": True}, k)]
           for k in range(11)]
    assert ids[0] == [0x77F, 0x203, 0x080]     # heartbeat, RPDO, then SYNC
    assert ids[1] == [0x203, 0x080]
    assert ids[10][0] == 0x77F
    last = link.encode_now({"T_mp": 0.0, "en_mp": False})
    assert [m.arbitration_id for m in last] == [0x203, 0x080]
    assert last[0].data[:2] == b"\x07\x00"
    # a NaN command is not sent (the drive's RPDO deadline then reacts), logged once
    assert [m.arbitration_id for m in link.encode({"T_mp": math.nan, "en_mp": True}, 12)] \
        == [0x080]
    link.encode({"T_mp": math.nan, "en_mp": True}, 13)
    assert link.stats["encode_errors"] == 2
    assert sum("not sent" in e for e in link.events()) == 1


def test_pdo_table_is_the_codec_as_data():
    cfg = config([TX_ROLES[:2], TX_ROLES[2:4]])
    rows = pdo_table(cfg, "can")
    assert [(r["kind"], r["cob_id"], r["format"], r["length"]) for r in rows] == [
        ("tpdo", 0x183, "<ii", 8), ("tpdo", 0x283, "<Hh", 4), ("rpdo", 0x203, "<Hh", 4)]
    assert rows[0]["fields"][0] == ("position", "theta_mp", pytest.approx(2 * math.pi / 16384))
