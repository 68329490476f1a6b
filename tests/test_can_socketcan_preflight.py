"""The SocketCAN interface preflight (rig/can/preflight.py, `rig bus-check`): real CAN
controllers judged from `ip -details -json link show` output here, vcan interfaces for
real in the QEMU guest (tests/vcan)."""
import copy
import json
from dataclasses import replace

import pytest
from hypothesis import given, settings, strategies as st

import rig.can.preflight as pf_mod
from rig.can.bus import open_bus
from rig.can.config import BusConfig, CanConfig
from rig.can.preflight import LinkState, check_link, parse_link, tx_queue_bounds
from rig.cli import main
from rig.can.endpoint import Endpoint
from rig.errors import UserError
from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)

CFG = CanConfig.default()
BUS = CFG.bus
BOUNDS = tx_queue_bounds(CFG, 1e-3)
# `ip -details -json link show can0` of an SJA1000-class controller set up as
# docs/real-rig.md says (iproute2 6.x field names, ip/iplink_can.c)
CAN0 = [{
    "ifindex": 5, "ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP", "ECHO"], "mtu": 16,
    "qdisc": "pfifo_fast", "operstate": "UP", "linkmode": "DEFAULT", "group": "default",
    "txqlen": 10, "link_type": "can", "promiscuity": 0,
    "linkinfo": {"info_kind": "can", "info_data": {
        "ctrlmode": ["BERR-REPORTING"],
        "ctrlmode_supported": ["LOOPBACK", "LISTEN-ONLY", "TRIPLE-SAMPLING", "ONE-SHOT",
                               "BERR-REPORTING"],
        "state": "ERROR-ACTIVE", "berr_counter": {"tx": 0, "rx": 0}, "restart_ms": 100,
        "bittiming": {"bitrate": 1000000, "sample_point": "0.750", "tq": 62, "prop_seg": 5,
                      "phase_seg1": 6, "phase_seg2": 4, "sjw": 1, "brp": 5},
        "bittiming_const": {"name": "sja1000", "tseg1": {"min": 1, "max": 16},
                            "tseg2": {"min": 1, "max": 8}, "sjw": {"min": 1, "max": 4},
                            "brp": {"min": 1, "max": 64}, "brp_inc": 1},
        "clock": 8000000},
        "info_xstats": {"restarts": 0, "bus_error": 0, "arbitration_lost": 0,
                        "error_warning": 0, "error_passive": 0, "bus_off": 0}},
    "num_tx_queues": 1, "num_rx_queues": 1}]


def can0(**changes) -> list:
    """CAN0 with ``changes``: top-level keys, or info_data keys prefixed ``data_``."""
    obj = copy.deepcopy(CAN0)
    for key, value in changes.items():
        where = obj[0]["linkinfo"]["info_data"] if key.startswith("data_") else obj[0]
        key = key.removeprefix("data_")
        if value is None:
            where.pop(key, None)
        else:
            where[key] = value
    return obj


def judge(obj, bus=BUS):
    return check_link("socketcan:can0", "can0", parse_link(obj, "can0"), bus, BOUNDS)


def test_a_controller_set_up_as_documented_is_ready():
    pf = judge(CAN0)
    assert pf.ok and pf.problems == [] and pf.fixes == []
    assert [(k, v) for k, _, v in pf.rows] == [
        ("type", "ok"), ("up", "ok"), ("mtu", "ok"), ("state", "ok"), ("bitrate", "ok"),
        ("restart-ms", "ok"), ("txqueuelen", "ok"), ("berr-reporting", "ok")]
    assert pf.text().endswith("ready") and "1000000 bit/s (rig.yaml 1000000)" in pf.text()


SETUP = ("ip link set can0 down && ip link set can0 type can bitrate 1000000 restart-ms 100 "
         "berr-reporting on && ip link set can0 up")


@pytest.mark.parametrize("changes, problem, fix", [
    ({"data_bittiming": {"bitrate": 500000}}, "bitrate 500000 bit/s, rig.yaml bus.bitrate "
     "is 1000000", SETUP),
    ({"data_bittiming": None}, "no bitrate set", SETUP),
    ({"data_restart_ms": 0}, "restart-ms 0", SETUP),
    ({"data_state": "BUS-OFF", "data_berr_counter": {"tx": 256, "rx": 0}},
     "can0 is BUS-OFF, not ERROR-ACTIVE (berr-counter tx 256 rx 0)",
     "ip link set can0 down && ip link set can0 up"),
    ({"data_state": "ERROR-PASSIVE"}, "can0 is ERROR-PASSIVE", "ip link set can0 down && "
     "ip link set can0 up"),
    ({"flags": ["NOARP", "ECHO"], "operstate": "DOWN", "data_state": "STOPPED"},
     "can0 is down", SETUP),
    ({"txqlen": 1000}, f"txqueuelen 1000, outside {BOUNDS[0]}..{BOUNDS[1]}",
     f"ip link set can0 txqueuelen {min(BOUNDS[1], 2 * BOUNDS[0])}"),
    ({"txqlen": 2}, f"txqueuelen 2, outside {BOUNDS[0]}..{BOUNDS[1]}",
     f"ip link set can0 txqueuelen {min(BOUNDS[1], 2 * BOUNDS[0])}"),
    ({"data_ctrlmode": []}, "berr-reporting off", SETUP),
    ({"link_type": "ether", "linkinfo": None}, "can0 is not a CAN interface", ""),
])
def test_each_wrong_setting_is_refused_in_one_line_with_its_fix(changes, problem, fix):
    pf = judge(can0(**changes))
    line = pf.refusal()
    assert not pf.ok and problem in line and "\n" not in line
    assert line.startswith("--bus socketcan:can0: interface not ready: ")
    assert (f"fix: {fix}" in line) if fix else "fix:" not in line
    with pytest.raises(UserError, match="interface not ready"):
        pf.raise_if_refused()


def test_several_problems_make_one_line_and_one_setup_command():
    pf = judge(can0(data_restart_ms=0, data_bittiming={"bitrate": 250000}, txqlen=500))
    line = pf.refusal()
    assert "bitrate 250000" in line and "restart-ms 0" in line and "txqueuelen 500" in line
    assert line.count("type can") == 1 and line.endswith(
        f"{SETUP} && ip link set can0 txqueuelen {min(BOUNDS[1], 2 * BOUNDS[0])}")


def test_berr_reporting_a_driver_does_not_offer_is_not_asked_for():
    unsupported = judge(can0(data_ctrlmode=[], data_ctrlmode_supported=["LOOPBACK"]))
    assert unsupported.ok and ("berr-reporting", "off (not supported by the driver)", "ok") \
        in unsupported.rows
    unknown = judge(can0(data_ctrlmode=[], data_ctrlmode_supported=None))   # older iproute2
    assert unknown.ok and any("berr-reporting is off" in n for n in unknown.notes)


def test_fd_is_checked_where_rig_yaml_enables_it():
    fd_bus = replace(BUS, fd=True, data_bitrate=5_000_000)
    classic = judge(CAN0, fd_bus)
    assert not classic.ok and "not in FD mode (MTU 16" in classic.refusal()
    assert "dbitrate 5000000 fd on" in classic.refusal()
    fd_dev = can0(mtu=72, data_ctrlmode=["BERR-REPORTING", "FD"],
                  data_data_bittiming={"bitrate": 5000000})
    assert judge(fd_dev, fd_bus).ok
    assert "data bitrate 2000000" in judge(
        can0(mtu=72, data_ctrlmode=["FD"], data_data_bittiming={"bitrate": 2000000}),
        fd_bus).refusal()
    assert judge(fd_dev).ok          # an FD controller carries the classic frames too


def test_a_missing_interface_names_how_to_find_or_make_it():
    assert "no interface can0" in check_link("socketcan:can0", "can0", None, BUS).refusal()
    line = check_link("socketcan:vcan3", "vcan3", None, BUS).refusal()
    assert line.endswith("fix: modprobe vcan && ip link add dev vcan3 type vcan && "
                         "ip link set vcan3 up")


def test_the_tx_queue_bounds_are_the_rigs_largest_burst_and_its_longest_age_limit():
    least, most, why = BOUNDS
    rig = Endpoint.rig(CFG)
    values = {"T_mp": 0.0, "T_ms": 0.0, "T_d": 0.0, "T_l": 0.0, "en_mp": False, "en_ms": False,
              "en_d": False, "en_l": False, "rig_state": 0}
    per_cycle = max(len(rig.encode(values, k)) for k in range(100))
    assert least == per_cycle + len(rig.encode_now(values))        # a cycle + the last word
    rates = sum(CFG.timing[n].rate_hz for n in rig.tx_frames)
    assert most == int(rates * max(CFG.timing[n].stale_s for n in rig.tx_frames))
    assert least <= 10 <= most        # the kernel's default txqueuelen of a CAN device fits


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["ifname", "flags", "mtu", "txqlen", "link_type", "linkinfo",
                         "info_kind", "info_data", "state", "bittiming", "bitrate",
                         "restart_ms", "ctrlmode", "berr_counter", "tx", "info_xstats"]),
        inner, max_size=6), max_leaves=30)


@settings(deadline=None, max_examples=300)
@given(json_values)
def test_any_ip_output_gives_a_verdict_never_an_exception(obj):
    link = parse_link(obj, "can0")
    pf = check_link("socketcan:can0", "can0", link, BUS, BOUNDS)
    assert pf.ok == (not pf.problems) and "\n" not in pf.refusal()
    assert isinstance(pf.text(), str)


@settings(deadline=None, max_examples=100)
@given(st.sampled_from(["bitrate", "restart_ms", "txqlen", "mtu"]),
       st.one_of(st.text(max_size=5), st.floats(), st.none(), st.lists(st.integers())))
def test_a_field_of_the_wrong_type_is_treated_as_not_reported(key, value):
    obj = can0(**({f"data_{key}": value} if key == "restart_ms" else {key: value}))
    if key == "bitrate":
        obj = can0(data_bittiming={"bitrate": value})
    pf = judge(obj)
    assert isinstance(pf.ok, bool)
    if key in ("bitrate", "txqlen") and not isinstance(value, (int, float)):
        assert not pf.ok


@pytest.fixture
def fake_link(monkeypatch):
    """The preflight reads ``link`` (a LinkState) instead of asking `ip`."""
    state = {}
    monkeypatch.setattr(pf_mod, "has_af_can", lambda: True)
    monkeypatch.setattr(pf_mod, "read_link", lambda name: state.get("link"))
    return state


def test_open_bus_checks_a_socketcan_interface_before_opening_it(fake_link):
    fake_link["link"] = parse_link(can0(data_bittiming={"bitrate": 500000}), "can0")
    with pytest.raises(UserError, match=r"bitrate 500000 bit/s, rig.yaml bus.bitrate is 1000000"):
        open_bus("socketcan:can0", CFG)
    fake_link["link"] = None
    with pytest.raises(UserError, match="no interface can0"):
        open_bus("socketcan:can0", BusConfig())


@pytest.mark.slow
def test_rig_run_refuses_a_bus_the_preflight_refuses_before_arming(fake_link, capsys, tmp_path):
    fake_link["link"] = parse_link(can0(data_restart_ms=0), "can0")
    rc = main(["run", "configs/sequences/smoke.yaml", "--bus", "socketcan:can0", "--quiet",
               "--log", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert rc == 2 and "restart-ms 0" in err and len(err.strip().splitlines()) == 1


def test_bus_check_prints_the_table_and_exits_by_the_verdict(fake_link, capsys):
    fake_link["link"] = parse_link(CAN0, "can0")
    assert main(["bus-check", "socketcan:can0"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("socketcan:can0\n") and out.rstrip().endswith("ready")
    assert main(["bus-check", "socketcan:can0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ready"] is True and doc["link"]["bitrate"] == 1000000
    fake_link["link"] = parse_link(can0(txqlen=1000), "can0")
    assert main(["bus-check", "socketcan:can0"]) == 2
    cap = capsys.readouterr()
    assert "TOO LONG" in cap.out and cap.err.count("\n") == 1 and "txqueuelen 1000" in cap.err


# -- vcan for real, in the guest --------------------------------------------------------
@pytest.mark.vcan("preflight.ready")
def test_vcan_is_ready_and_the_preflight_says_what_vcan_has_not(vcan):
    assert vcan["ok"] and vcan["cli_rc"] == 0 and vcan["open_bus_checked"] is True
    assert [k for k, _, _ in vcan["rows"]] == ["type", "up", "mtu"]
    assert "no bitrate" in vcan["notes"][0] and "noqueue" in vcan["notes"][0]
    assert vcan["cli_text"].startswith("socketcan:vcan0") and "vcan" in vcan["cli_text"]
    assert [(k, c) for k, c, _ in vcan["events"]] == [("preflight", "ok")]


@pytest.mark.vcan("preflight.refusals")
def test_vcan_missing_down_or_without_fd_is_refused_and_the_fix_works(vcan):
    for case, problem in (("missing", "no interface vcan7"), ("down", "vcan1 is down"),
                          ("fd_on_classic", "not in FD mode (MTU 16")):
        c = vcan[case]
        assert problem in c["message"] and "\n" not in c["message"], c
        assert "fix: " in c["message"] and all(s == 0 for s in c["fix_status"]), c
        assert c["ready_after_fix"] and c["opens_after_fix"], c
    assert vcan["missing"]["fixes"][:2] == ["modprobe vcan", "ip link add dev vcan7 type vcan"]
    assert vcan["cli_missing"]["rc"] == 2 and "no interface vcan7" in vcan["cli_missing"]["refusal"]
    assert json.loads(vcan["vcan0_after"])[0]["mtu"] == 16       # put back for the others
