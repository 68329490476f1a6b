"""configs/empact.dbc: the frames the rig relies on, their ranges, and refusal of bad DBCs."""
import math

import pytest

from plant.config import ConfigError
from rig.can.dbc import Database, load_dbc

DB = load_dbc()
RIG_NODE, DEVICE_NODES = DB.controller, DB.device_nodes

# Measurements and Commands of COMMON.md: what the device layer must carry.
MEASUREMENTS = {
    "theta_mp", "omega_mp", "T_mp_act", "mp_status", "theta_ms", "omega_ms", "T_ms_act",
    "ms_status", "omega_p", "omega_s", "theta_d", "omega_d", "T_d_act", "d_status",
    "theta_l", "omega_l", "T_l_act", "l_status", "T_in", "T_ds", "T_lm", "estop"}
COMMANDS = {"T_mp", "T_ms", "en_mp", "en_ms", "T_d", "T_l", "en_d", "en_l", "rig_state"}


def sig(name):
    return next(s for f in DB.frames.values() for s in f.signals if s.name == name)


def test_nodes_and_one_sender_per_frame():
    assert set(DB.nodes) == {RIG_NODE, *DEVICE_NODES}
    for fc in DB.frames.values():
        assert fc.sender in DB.nodes and fc.sender not in fc.receivers


def test_rig_receives_every_measurement_and_sends_every_command():
    rx = {k for f in DB.received_by([RIG_NODE]) for k in f.keys}
    tx = {k for f in DB.sent_by([RIG_NODE]) for k in f.keys}
    assert rx == MEASUREMENTS
    assert tx == COMMANDS
    dev_rx = {k for f in DB.received_by(DEVICE_NODES) for k in f.keys}
    assert dev_rx == COMMANDS


def test_every_frame_has_alive_counter_and_checksum_byte():
    for fc in DB.frames.values():
        assert fc.alive.length == 4 and not fc.alive.signed
        assert fc.crc.length == 8 and fc.crc.start % 8 == 0
        assert fc.length <= 8
        bits = sorted((s.start, s.start + s.length) for s in (*fc.signals, fc.alive, fc.crc))
        for (a0, a1), (b0, b1) in zip(bits, bits[1:]):
            assert a1 <= b0, f"{fc.name}: signals overlap"


def test_ranges_cover_the_hardware():
    # servo peak about 2x continuous (3.5 and 0.6 N m), resolution finer than CiA 402's 0.1 %
    assert sig("T_mp").maximum >= 7.0 and sig("T_mp").scale <= 0.0035
    assert sig("T_ms").maximum >= 1.2 and sig("T_ms").scale <= 0.0006
    assert sig("T_mp_act").maximum >= 7.0 and sig("T_ms_act").maximum >= 1.2
    # 0.5 -> 2.0 is about 75 motor revolutions of M_p; the absolute window holds both servos'
    # whole stroke from the r_g = 1 origin (about 145 revolutions of M_s end to end)
    for name in ("theta_mp", "theta_ms"):
        s = sig(name)
        assert s.wrap and s.maximum >= 150 * 2 * math.pi and s.scale <= 1e-3
    # motors: 267 N m, 525 rad/s; driveshaft after a 4:1 final drive
    for name in ("T_d", "T_l", "T_d_act", "T_l_act", "T_in", "T_lm"):
        assert sig(name).maximum >= 267
    assert sig("T_ds").maximum >= 4 * 267
    for name in ("omega_d", "omega_l", "omega_p", "omega_s"):
        assert sig(name).maximum >= 525
    assert sig("omega_p").scale <= 0.02   # 0.013 % slip resolution at 150 rad/s
    # a motor angle must not wrap between two 200 Hz frames at full speed, even if some are lost
    assert sig("theta_d").span / 2 > 20 * 525 * 0.005


def test_rates_and_send_types():
    rates = {n: 1000 / f.cycle_time_ms for n, f in DB.frames.items()}
    fast = {n for n, r in rates.items() if r == 1000}
    assert fast == {"SERVO_CMD", "AMP_P_FB", "AMP_S_FB", "SHAFT_SPEED"}
    assert rates["INV_CMD"] == rates["INV_D_FB"] == rates["INV_L_FB"] == 200
    assert rates["TORQUE"] == 100 and rates["RIG_HEARTBEAT"] == 100
    assert DB.frame("ESTOP").send_type == "IfActive"
    assert all(f.send_type == "Cyclic" for n, f in DB.frames.items() if n != "ESTOP")


def test_the_names_the_rig_works_with_come_from_the_dbc():
    """The controller node (NodeRole), the heartbeat's state codes (VAL_ of rig_state) and
    the signal key lists, in the DBC's order (the log channels' field order)."""
    assert RIG_NODE == "RIG"
    assert DEVICE_NODES == ("AMP_P", "AMP_S", "INV_D", "INV_L", "SPD", "TQ", "ESTOP")
    s = sig("rig_state")
    assert DB.rig_states == {v: k for k, v in s.choices.items()} == {
        "INIT": 0, "IDLE": 1, "RUN": 2, "SAFE_STOP": 3, "FAULT": 4, "ESTOP": 5}
    k = DB.keys
    assert k.sensors == ("theta_mp", "omega_mp", "T_mp_act", "theta_ms", "omega_ms",
                         "T_ms_act", "omega_p", "omega_s", "theta_d", "omega_d", "T_d_act",
                         "theta_l", "omega_l", "T_l_act", "T_in", "T_ds", "T_lm")
    assert k.status == ("mp_status", "ms_status", "d_status", "l_status")
    assert k.commands == ("T_mp", "T_ms", "T_d", "T_l")
    assert k.enables == ("en_mp", "en_ms", "en_d", "en_l")
    assert k.amps == ("mp", "ms", "d", "l")


def test_a_dbc_without_one_controller_or_its_states_is_refused(tmp_path):
    text = (tmp_path / "x.dbc")
    src = open(DB.path, encoding="utf-8").read()
    text.write_text(src.replace('BA_ "NodeRole" BU_ RIG 0;\n', ""))
    with pytest.raises(ConfigError, match="exactly one node with NodeRole controller"):
        Database(text)
    i = src.index("VAL_ 80 rig_state")
    text.write_text(src[:i] + src[src.index("\n", i) + 1:])          # no VAL_ table
    with pytest.raises(ConfigError, match="rig_state with a VAL_ table"):
        Database(text)


GOOD_FRAME = """BO_ 256 CMD: 2 A
 SG_ x : 0|4@1+ (1,0) [0|15] "" B
 SG_ CMD_alive : 4|4@1+ (1,0) [0|15] "" B
 SG_ CMD_crc : 8|8@1+ (1,0) [0|255] "" B
"""
HEAD = 'VERSION ""\nNS_ :\nBS_:\nBU_: A B\n'
# the controller node A and its state signal (a VAL_ table): what every rig DBC needs
STATE = """BO_ 80 HB: 2 A
 SG_ rig_state : 0|4@1+ (1,0) [0|15] "" B
 SG_ HB_alive : 4|4@1+ (1,0) [0|15] "" B
 SG_ HB_crc : 8|8@1+ (1,0) [0|255] "" B
"""
TAIL = ('BA_DEF_ BU_ "NodeRole" ENUM "controller","device";\n'
        'BA_DEF_DEF_ "NodeRole" "device";\n'
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;\nBA_ "GenMsgCycleTime" BO_ 256 1;\n'
        'BA_ "GenMsgCycleTime" BO_ 80 10;\nBA_ "NodeRole" BU_ A 0;\n'
        'VAL_ 80 rig_state 0 "IDLE" 1 "RUN" ;\n')


def write(tmp_path, body, tail=TAIL):
    p = tmp_path / "x.dbc"
    p.write_text(HEAD + STATE + body + tail)
    return p


def test_a_conforming_dbc_loads(tmp_path):
    db = Database(write(tmp_path, GOOD_FRAME))
    assert db.frame(256).name == "CMD" and db.frame("CMD").keys == ("x",)


@pytest.mark.parametrize("body, tail, message", [
    (GOOD_FRAME.replace(" SG_ CMD_crc : 8|8@1+ (1,0) [0|255] \"\" B\n", ""), TAIL,
     "needs a <FRAME>_alive counter and a <FRAME>_crc"),
    (GOOD_FRAME.replace("CMD_alive : 4|4", "CMD_alive : 4|3"), TAIL, "alive counter"),
    (GOOD_FRAME.replace("CMD_crc : 8|8", "CMD_crc : 9|7").replace("2 A", "3 A"), TAIL,
     "checksum"),
    (GOOD_FRAME.replace("x : 0|4@1+", "x : 3|4@0+"), TAIL, "Motorola"),
    (GOOD_FRAME, TAIL.replace('BA_ "GenMsgCycleTime" BO_ 256 1;\n', ""), "GenMsgCycleTime"),
])
def test_bad_dbcs_are_refused_naming_the_frame(tmp_path, body, tail, message):
    with pytest.raises(ConfigError) as e:
        Database(write(tmp_path, body, tail))
    assert "frame 0x100 CMD" in str(e.value) and message in str(e.value)
    assert str(tmp_path / "x.dbc") in str(e.value)


def test_duplicate_value_names_across_frames_are_refused(tmp_path):
    second = GOOD_FRAME.replace("256 CMD", "257 CMD2").replace("CMD_", "CMD2_")
    tail = TAIL + 'BA_ "GenMsgCycleTime" BO_ 257 1;\n'
    with pytest.raises(ConfigError, match="signal x is also in frame CMD"):
        Database(write(tmp_path, GOOD_FRAME + second, tail))


def test_missing_or_garbled_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_dbc(tmp_path / "none.dbc")
    p = tmp_path / "bad.dbc"
    p.write_text("BO_ xx X: 8 A\n")
    with pytest.raises(ConfigError, match="not a valid DBC.*line 1"):
        Database(p)
