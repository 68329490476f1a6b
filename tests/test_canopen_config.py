"""The drive configuration (rig/canopen/config.py), the EDS reader (rig/canopen/eds.py) and
the bus layout (rig/canopen/layout.py): configs/rig-cia402-draft.yaml as proposed, every
bad input refused with one line naming the file and key or the EDS and object, a fuzzed
drive entry never raising anything else, and the worst-case load of each bus."""
import os
import re

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.config import ConfigError, Section
from rig.can.config import CanConfig
from rig.can.dbc import load_dbc
from rig.canopen.config import REACTION_OBJECTS, drives_from_section
from rig.canopen.eds import load_eds
from rig.canopen.layout import bus_reports, frames_by_bus

DRAFT = "configs/rig-cia402-draft.yaml"
DB = load_dbc()


def load(text: str, tmp_path, name="rig.yaml"):
    path = tmp_path / name
    path.write_text(text)
    if not (tmp_path / "eds").exists():
        (tmp_path / "eds").symlink_to(os.path.abspath("configs/eds"))
    root = Section.load(path)
    return drives_from_section(root, DB), root


def refused(text: str, tmp_path) -> str:
    with pytest.raises(ConfigError) as e:
        load(text, tmp_path)
    line = str(e.value)
    assert "\n" not in line and "Traceback" not in line
    return line


def test_the_draft_configures_four_cia402_drives_on_two_buses():
    co = drives_from_section(Section.load(DRAFT), DB)
    assert {d.name: (d.bus, d.node_id, d.mode, d.lost_link) for d in co.cia402} == {
        "AMP_P": ("drives", 1, 10, "hold"), "AMP_S": ("drives", 2, 10, "keep_torque"),
        "INV_D": ("sensors", 3, 10, "torque_off"), "INV_L": ("sensors", 4, 10, "torque_off")}
    p = co.drives["AMP_P"]
    obj = {(o.index, o.subindex): o.value for o in p.objects}
    assert obj[(0x6007, 0)], obj[(0x605A, 0)] == REACTION_OBJECTS["hold"]
    assert obj[(0x1016, 1)] == (127 << 16) | 20          # watches the rig's heartbeat
    assert obj[(0x1006, 0)] == 1000                      # us, the SYNC period
    assert obj[(0x1A00, 1)] == 0x60640020                # position actual, 32 bits
    assert obj[(0x1801, 2)] == 4                         # TPDO2 every 4th SYNC
    assert obj[(0x1401, 1)] & 0x80000000                 # RPDO2 unused: switched off
    assert p.scaling.Nm_per_permille == pytest.approx(3.5e-3)
    assert co.drives["INV_D"].scaling.Nm_per_permille == pytest.approx(0.267)
    assert co.sync_hz == {"drives": 1000, "sensors": 200}


def test_without_drives_every_device_is_a_dbc_device_on_the_one_bus():
    co = drives_from_section(Section.load("configs/rig.yaml"), DB)
    assert {d.profile for d in co.drives.values()} == {"dbc"}
    assert list(co.buses) == ["can"] and not co.cia402


def test_each_bus_of_the_draft_is_at_most_60_percent_worst_case():
    root = Section.load(DRAFT)
    can_cfg = CanConfig.from_section(root)
    co = drives_from_section(root, can_cfg.db)
    assert frames_by_bus(co, can_cfg) == {"drives": [], "sensors": ["ESTOP", "SHAFT_SPEED",
                                                                   "TORQUE"]}
    reports = bus_reports(co, can_cfg)
    assert {b: round(r.total_pct, 2) for b, r in reports.items()} == {"drives": 58.09,
                                                                      "sensors": 28.94}
    assert all(r.ok and r.total_pct <= 60 for r in reports.values())
    rows = {r.name: r for r in reports["drives"].rows}
    assert (rows["SYNC"].bits, rows["AMP_P RPDO1"].bits, rows["AMP_P TPDO1"].bits) == (55, 95, 135)
    # the figure of docs/canopen.md: a servo pair in CST at 1 kHz with SYNC
    pair = sum(rows[n].load_pct for n in ("SYNC", "AMP_P RPDO1", "AMP_S RPDO1",
                                          "AMP_P TPDO1", "AMP_S TPDO1"))
    assert pair == pytest.approx(51.5)


EDS_TEXT = open("configs/eds/AMP_P.eds").read()


def without(index: str) -> str:
    """The AMP_P EDS without object ``index`` (its sections renamed away)."""
    return re.sub(rf"^\[{index}(sub[0-9A-F]+)?\]", r"[X\1]", EDS_TEXT, flags=re.M)


@pytest.mark.parametrize("eds_text, expect", [
    (None, "AMP_P.eds: file not found"),
    ("hello\n", "AMP_P.eds: not an EDS (CiA 306 INI): File contains no section headers."),
    ("", "AMP_P.eds: not an EDS (CiA 306): no object sections"),
    ("[1000]\nParameterName=x\n", "AMP_P.eds: not an EDS (CiA 306 INI): No option 'DataType'"),
    (without("6007"), "AMP_P.eds: object 0x6007 missing (drives.AMP_P: lost_link: hold)"),
    (without("1A01"), "AMP_P.eds: object 0x1A01 missing (drives.AMP_P: drives.AMP_P.tpdo[1].map)"),
    (without("1801"), "AMP_P.eds: object 0x1801 missing (TPDO2 communication parameters, "
                      "drives.AMP_P.tpdo[1])"),
    (EDS_TEXT.replace("[6064]\nParameterName=Position actual value\nObjectType=0x7\n"
                      "DataType=0x0004\nAccessType=ro\nDefaultValue=0\nPDOMapping=1",
                      "[6064]\nParameterName=Position actual value\nObjectType=0x7\n"
                      "DataType=0x0004\nAccessType=ro\nDefaultValue=0\nPDOMapping=0"),
     "AMP_P.eds: object 0x6064 (position_actual) is not PDO-mappable"),
])
def test_eds_problems_name_the_file_and_object(tmp_path, eds_text, expect):
    (tmp_path / "eds").mkdir()
    for name in ("AMP_S", "INV_D", "INV_L"):
        (tmp_path / "eds" / f"{name}.eds").symlink_to(os.path.abspath(f"configs/eds/{name}.eds"))
    if eds_text is not None:
        (tmp_path / "eds" / "AMP_P.eds").write_text(eds_text)
    line = refused(open(DRAFT).read(), tmp_path)
    assert expect in line, line


def test_the_eds_reader_gives_the_standard_objects():
    eds = load_eds("configs/eds/INV_D.eds", 3)
    assert eds.default(0x1014) == 0x83                   # $NODEID+0x80
    assert eds.default(0x1800, 1) == 0x183
    assert eds.default(0x6502) & 0x200                   # CST supported
    assert eds.variable(0x6041).pdo_mappable and not eds.variable(0x6076).pdo_mappable
    assert eds.variable(0x9999) is None and eds.variable(0x6041, 3) is None


@pytest.mark.parametrize("edit, expect", [
    (("node_id: 2", "node_id: 1"), "drives.AMP_S: node_id 1 is used twice on bus drives "
                                   "(AMP_P and AMP_S)"),
    (("node_id: 4", "node_id: 127"), "drives.INV_L: node_id 127 is the rig's own "
                                     "(canopen.master_node_id) on bus sensors"),
    (("    bus: sensors\n    node_id: 3", "    bus: spare\n    node_id: 3"),
     "drives.INV_D.bus: bus 'spare' is not declared in buses: (drives, sensors)"),
    (("eds: eds/AMP_S.eds", "eds: eds/NOPE.eds"), "eds/NOPE.eds: file not found"),
    (("{map: [position_actual, velocity_actual], every: 1}   # 0x181",
      "{map: [position_actual, velocity_actual, statusword], every: 1}  #"),
     "drives.AMP_P.tpdo[0].map: 80 bits (10 bytes) is over the 8 bytes of a classic CAN frame"),
    (("{map: [statusword, torque_actual], every: 4}          # 0x281",
      "{map: [torque_actual], every: 4}  #"),
     "drives.AMP_P.tpdo: statusword (0x6041) is mapped in no TPDO: it carries mp_status"),
    (("- {map: [controlword, target_torque]}              # 0x201",
      "- {map: [controlword, target_torque, statusword]}  #"),
     "drives.AMP_P.rpdo[0].map: 'statusword' cannot be mapped into a RPDO"),
    (("    mode: 10                # cyclic synchronous torque", "    mode: 9"),
     "drives.AMP_P.mode: 9 (CSV) takes target velocity 0x60FF from omega_mp_ref, which the "
     "rig's cycle does not write (it writes T_mp)"),
    (("    mode: 10                # CST on the sensors bus's 200 Hz SYNC", "    mode: 8"),
     "drives.INV_D.mode: mode 8 not supported"),
    (("    lost_link: torque_off   # 0x6007 = 2 disable voltage", "    lost_link: coast"),
     "drives.INV_D.lost_link: must be one of torque_off, hold, keep_torque; got 'coast'"),
    (("    sensors: 200            # the inverters' CST cycle", "    sensors: 0  #"),
     "drives.INV_D.mode: mode 10 (CST) runs on SYNC: set canopen.sync_hz.sensors"),
    (("      max_torque_permille: 1714   # 0x6072", "      max_torque_permille: 40000  #"),
     "drives.AMP_P.scaling.max_torque_permille: must be <= 32767"),
    (("      gear: [1, 1]                # 0x6091", "      gear: [1, 0]  #"),
     "drives.AMP_P.scaling.gear: expected [numerator, denominator]"),
    (("    consumer_heartbeat_ms: 20   # 0x1016", "    consumer_heartbeat_ms: 10  #"),
     "drives.AMP_P.consumer_heartbeat_ms: 10 ms is not longer than the rig's heartbeat period"),
    (("    rpdo_timeout_ms: 20     # 4 RPDO periods", "    rpdo_timeout_ms: 5  #"),
     "drives.INV_D.rpdo_timeout_ms: 5 ms is not longer than the RPDO period 5 ms"),
    (("  AMP_P:                    # primary servo", "  AMP_X:\n    profile: dbc\n  AMP_P:  #"),
     "drives.AMP_X: unknown drive 'AMP_X'"),
    (("    emcy_inhibit_ms: 50\n    scaling:\n      rated_torque_mNm: 600",
      "    emcy_inhibit_ms: 50\n    sdo: {0x6007: 9}\n    scaling:\n      rated_torque_mNm: 600"),
     "drives.AMP_S: sdo.0x6007: 9 is outside [0, 3] of object 0x6007 (Abort connection "
     "option code)"),
    (("    emcy_inhibit_ms: 50\n    scaling:\n      rated_torque_mNm: 600",
      "    emcy_inhibit_ms: 50\n    sdo: {0x6502: 0}\n    scaling:\n      rated_torque_mNm: 600"),
     "sdo.0x6502: object 0x6502 is read-only in"),
    (("    eds: eds/AMP_P.eds", "    eds: eds/AMP_P.eds\n    colour: blue"),
     "drives.AMP_P.colour: unknown key"),
])
def test_configuration_refusals_are_one_line(tmp_path, edit, expect):
    text = open(DRAFT).read()
    assert edit[0] in text, edit[0]
    line = refused(text.replace(edit[0], edit[1], 1), tmp_path)
    assert expect in line, line
    assert line.startswith(str(tmp_path)), line          # names the file


@pytest.mark.parametrize("edit, expect", [
    (("  SHAFT_SPEED:   {rate_hz: 1000, stale_ms: 5,  bus: sensors}",
      "  SHAFT_SPEED:   {rate_hz: 1000, stale_ms: 5}"),
     "frames.SHAFT_SPEED.bus: missing: frame SHAFT_SPEED is in use and rig.yaml declares buses "
     "drives, sensors"),
    (("  TORQUE:        {rate_hz: 100,  stale_ms: 40, bus: sensors}",
      "  TORQUE:        {rate_hz: 100,  stale_ms: 40, bus: spare}"),
     "frames.TORQUE.bus: bus 'spare' is not declared in buses: (drives, sensors)"),
    (("    node_id: 3\n", "    node_id: 3\n    sdo: {}\n"), None),
])
def test_frame_layout_refusals(tmp_path, edit, expect):
    text = open(DRAFT).read()
    assert edit[0] in text
    co, root = load(text.replace(edit[0], edit[1]), tmp_path)
    can_cfg = CanConfig.from_section(Section.load(tmp_path / "rig.yaml"))
    if expect is None:
        assert frames_by_bus(co, can_cfg)["sensors"] == ["ESTOP", "SHAFT_SPEED", "TORQUE"]
        return
    with pytest.raises(ConfigError) as e:
        frames_by_bus(co, can_cfg)
    assert expect in str(e.value) and "\n" not in str(e.value)


def test_a_dbc_frame_on_a_cia402_cob_id_is_refused(tmp_path):
    """TORQUE (0x300) would be RPDO2 of node 0 only; SHAFT_SPEED 0x120 is free: move INV_D
    to node 0x20 - 0x200 + 0x120... simplest: a TPDO COB-ID set onto SHAFT_SPEED's."""
    text = open(DRAFT).read().replace(
        "      - {map: [position_actual, velocity_actual], every: 1}   # 0x183, 200 Hz",
        "      - {map: [position_actual, velocity_actual], every: 1, cob_id: 0x120}")
    co, _ = load(text, tmp_path)
    can_cfg = CanConfig.from_section(Section.load(tmp_path / "rig.yaml"))
    with pytest.raises(ConfigError) as e:
        frames_by_bus(co, can_cfg)
    assert "frames.SHAFT_SPEED: frame SHAFT_SPEED 0x120 has the COB-ID of INV_D TPDO1 on bus " \
           "sensors" in str(e.value)


DRIVE_KEYS = ["profile", "bus", "node_id", "eds", "mode", "lost_link", "heartbeat_ms",
              "consumer_heartbeat_ms", "rpdo_timeout_ms", "emcy_inhibit_ms", "scaling", "rpdo",
              "tpdo", "sdo"]
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 40, 2 ** 40),
                   st.floats(allow_nan=True), st.text(max_size=12),
                   st.lists(st.integers(-5, 70000), max_size=3),
                   st.dictionaries(st.sampled_from(["map", "every", "cob_id", "x"]),
                                   st.one_of(st.integers(-3, 300),
                                             st.lists(st.sampled_from(
                                                 ["statusword", "controlword", "nope",
                                                  "position_actual", "target_torque"]),
                                                 max_size=5)), max_size=3))


@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["AMP_P", "INV_D"]), st.sampled_from(DRIVE_KEYS), VALUES)
def test_fuzzed_drive_entries_parse_or_are_refused_in_one_line(tmp_path, drive, key, value):
    data = yaml.safe_load(open(DRAFT).read())
    data["drives"][drive][key] = value
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(data))
    if not (tmp_path / "eds").exists():
        (tmp_path / "eds").symlink_to(os.path.abspath("configs/eds"))
    try:
        drives_from_section(Section.load(path), DB)
    except ConfigError as e:
        assert "\n" not in str(e) and str(e)
