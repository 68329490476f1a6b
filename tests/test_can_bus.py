"""`--bus SPEC`: parsing, opening, own-echo filtering, error counting, real transports.

The udp_multicast test runs two processes inside a private network namespace
(`unshare -rn`), so no frame leaves this machine's test; this file is also the peer
program they run (``python3 tests/test_can_bus.py peer ROLE``).
"""
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:   # when run as the peer program
    sys.path.insert(0, str(ROOT))

from rig.can.bus import LOCKSTEP, CanBus, _bus_kwargs, open_bus, parse_bus_spec  # noqa: E402
from rig.can.error_frames import CAN_ERR_BUSOFF  # noqa: E402
from rig.can.config import BusConfig, CanConfig  # noqa: E402
from rig.can.endpoint import Endpoint  # noqa: E402
from rig.errors import UserError  # noqa: E402
from support.frames import COMMANDS, MEASURED  # noqa: E402  (the shared lockstep values)

CFG = CanConfig.default()


def msg(fid, data=b"\x01\x02"):
    return can.Message(arbitration_id=fid, is_extended_id=False, data=data)


# -- spec parsing ---------------------------------------------------------------------
def test_specs_parse_to_interface_and_channel():
    a, b = parse_bus_spec("sim"), parse_bus_spec("sim")
    assert a.interface == LOCKSTEP and a.is_sim and a.channel != b.channel
    for text in ("socketcan:can0", "socketcan:vcan0", "udp_multicast:239.74.163.2"):
        spec = parse_bus_spec(text)
        assert (spec.interface, spec.channel) == tuple(text.split(":")) and not spec.is_sim
    v6 = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
    assert parse_bus_spec(f"udp_multicast:{v6}").channel == v6


@pytest.mark.parametrize("spec, message", [
    ("", "expected 'sim' or INTERFACE:CHANNEL"),
    ("can0", "expected 'sim' or INTERFACE:CHANNEL"),
    ("socketcan:", "expected 'sim' or INTERFACE:CHANNEL"),
    ("nosuchcan:x", "unknown python-can interface 'nosuchcan'"),
])
def test_bad_specs_are_one_line_user_errors(spec, message):
    with pytest.raises(UserError) as e:
        parse_bus_spec(spec)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_bitrate_fd_and_options_come_from_the_config():
    cfg = BusConfig(bitrate=500_000, fd=False,
                    options={"udp_multicast": {"port": 43114, "hop_limit": 1}})
    kw = _bus_kwargs(parse_bus_spec("udp_multicast:239.74.163.2"), cfg)
    assert kw == {"bitrate": 500_000, "fd": False, "port": 43114, "hop_limit": 1}
    kw = _bus_kwargs(parse_bus_spec("socketcan:can0"), BusConfig(fd=True, data_bitrate=2_000_000))
    assert kw["fd"] is True and kw["data_bitrate"] == 2_000_000


def af_can_missing():
    """Why this machine cannot open a SocketCAN socket, or None if it can."""
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except AttributeError:
        return "this Python has no socket.AF_CAN"
    except OSError as exc:
        return f"no kernel CAN here (AF_CAN socket: {exc.strerror or exc})"
    s.close()
    return None


def test_an_interface_that_cannot_open_is_one_user_error_line():
    with pytest.raises(UserError) as e:
        open_bus("socketcan:nosuchcan9")
    text = str(e.value)
    assert text.startswith("--bus socketcan:nosuchcan9: ") and "\n" not in text
    if af_can_missing():
        assert "cannot open socketcan channel" in text and "no SocketCAN/AF_CAN" in text
    else:   # the preflight (tests/test_can_socketcan_preflight.py)
        assert "no interface nosuchcan9" in text


# -- the simulated bus ------------------------------------------------------------------
def test_sim_buses_talk_within_a_run_and_never_across_runs():
    s1, s2 = parse_bus_spec("sim"), parse_bus_spec("sim")
    with open_bus(s1) as a, open_bus(s1) as b, open_bus(s2) as c:
        assert a.send(msg(0x110))
        time.sleep(0.01)
        got = b.recv_all()
        assert [m.arbitration_id for m in got] == [0x110]
        assert c.recv_all() == [] and a.recv_all() == []


def test_own_frames_coming_back_are_not_device_frames():
    # the lockstep bus with receive_own_messages behaves like udp_multicast: echoes
    cfg = BusConfig(options={LOCKSTEP: {"receive_own_messages": True}})
    rig_ep, dev_ep = Endpoint.rig(CFG), Endpoint.devices(CFG)
    spec = parse_bus_spec("sim")
    with open_bus(spec, cfg, rig_ep.tx_ids) as rig, open_bus(spec, cfg, dev_ep.tx_ids) as dev:
        n_rig = n_dev = 0
        for k in range(10):
            n_rig += len(rig.send_all(rig_ep.encode(COMMANDS, k)))
            n_dev += len(dev.send_all(dev_ep.encode(MEASURED, k)))
        time.sleep(0.01)
        got = rig.recv_all()
        assert {m.arbitration_id for m in got} == dev_ep.tx_ids - {CFG.db.frame("ESTOP").frame_id}
        assert len(got) == n_dev and rig.counts["echo"] == n_rig == 10 + 2 + 1
        assert rig_ep.ingest(got, 0.0) == n_dev and rig_ep.stats["ignored"] == 0
        assert len(dev.recv_all()) == n_rig and dev.counts["echo"] == n_dev


def test_error_frames_and_bus_off_are_counted_not_returned():
    spec = parse_bus_spec("sim")
    with open_bus(spec) as a, open_bus(spec) as b:
        a.send(can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF, data=bytes(8)))
        a.send(can.Message(is_error_frame=True, arbitration_id=0x004, data=bytes(8)))
        a.send(msg(0x120))
        time.sleep(0.01)
        got = b.recv_all()
        assert [m.arbitration_id for m in got] == [0x120]
        assert b.counts["error_frames"] == 2 and b.counts["bus_off"] == 1
        assert any("bus_off" in e for e in b.events())


class FlakyBus(can.BusABC):
    """An interface that fails now and then, as real ones do."""

    def __init__(self, script):
        self.script = list(script)
        super().__init__(channel="flaky")

    def _recv_internal(self, timeout):
        if not self.script:
            return None, False
        item = self.script.pop(0)
        if isinstance(item, Exception):
            raise item
        return item, False

    def send(self, msg, timeout=None):
        raise can.CanOperationError("transmit buffer full")


def test_interface_errors_are_counted_never_raised():
    bus = CanBus(FlakyBus([msg(1), can.CanOperationError("could not unpack"), msg(2),
                           OSError(100, "Network is down"), msg(3)]), parse_bus_spec("sim"))
    assert [m.arbitration_id for m in bus.recv_all()] == [1, 2]
    assert bus.counts["rx_errors"] == 2
    assert [m.arbitration_id for m in bus.recv_all()] == [3]   # the next call goes on
    assert bus.send(msg(4)) is False and bus.counts["tx_errors"] == 1
    assert bus.send_all([msg(5), msg(6)]) == []
    events = bus.events()
    assert any("could not unpack" in e for e in events) and any("transmit" in e for e in events)
    bus.close()


def test_a_cycle_sent_at_once_on_the_lockstep_bus_still_counts_each_refusal(monkeypatch):
    """send_all hands the lockstep bus a cycle's frames in one call; a frame it refuses
    is counted, reported, left out of the frames it returns, and the rest go."""
    spec = parse_bus_spec("sim")
    with open_bus(spec) as a, open_bus(spec) as b:
        frames = [msg(0x300 + i) for i in range(3)]
        assert a.send_all(frames) is frames and a.counts["tx"] == 3
        assert [m.arbitration_id for m in b.recv_all()] == [0x300, 0x301, 0x302]
        send = type(a.bus).send

        def refuse_odd(bus, m, timeout=None):       # as a full TX queue refuses frames
            if m.arbitration_id & 1:
                raise can.CanOperationError("Failed to transmit: No buffer space available",
                                            105)
            send(bus, m, timeout)

        monkeypatch.setattr(type(a.bus), "send", refuse_odd)
        got = a.send_all([msg(0x310 + i) for i in range(4)])
        assert [m.arbitration_id for m in got] == [0x310, 0x312]
        assert a.counts["tx"] == 5 and a.counts["tx_errors"] == 2
        events = a.bus_events()
        assert [(k, c) for k, c, _ in events] == [("tx_refused", "enobufs")]
        assert "0x311" in events[0][2] and "(and 1 more)" in events[0][2]
        assert [m.arbitration_id for m in b.recv_all()] == [0x310, 0x312]


def test_drain_is_bounded_per_call():
    spec = parse_bus_spec("sim")
    with open_bus(spec) as a, open_bus(spec, max_drain=100) as b:
        for i in range(250):
            a.send(msg(0x200 + i % 16))
        time.sleep(0.01)
        assert len(b.recv_all()) == 100 and len(b.recv_all(limit=20)) == 20
        assert len(b.recv_all()) == 100 and len(b.recv_all()) == 30 and b.recv_all() == []


class ScriptBus(can.BusABC):
    """An interface that hands out the frames of ``script`` and keeps what it is sent."""

    def __init__(self, script=()):
        self.script, self.sent = list(script), []
        super().__init__(channel="script")

    def _recv_internal(self, timeout):
        return (self.script.pop(0) if self.script else None), False

    def send(self, msg, timeout=None):
        self.sent.append(msg)


def frame(fid, data=b"\x01\x02", is_rx=True):
    return can.Message(arbitration_id=fid, is_extended_id=False, data=data, is_rx=is_rx)


def test_frames_of_other_local_senders_are_taken_whatever_is_rx_says():
    """SocketCAN hands a frame sent by another process on this machine over with
    is_rx False: it is a device frame like any other (own frames come back only where the
    interface echoes, and are told by this node's own sends)."""
    bus = CanBus(ScriptBus([frame(0x110, is_rx=False), frame(0x111)]), parse_bus_spec("sim"),
                 own_ids={0x100})
    assert [m.arbitration_id for m in bus.recv_all()] == [0x110, 0x111]
    assert bus.counts["echo"] == 0 and bus.counts["rx"] == 2
    bus.close()


def test_echoes_are_told_by_this_nodes_sends_and_a_second_master_is_flagged():
    script = ScriptBus()
    bus = CanBus(script, parse_bus_spec("udp_multicast:239.74.163.2"), own_ids={0x100, 0x200},
                 echoing=True)
    sent = [frame(0x100, b"\x01"), frame(0x200, b"\x02"), frame(0x100, b"\x03")]
    assert bus.send_all(sent) is sent
    # the first echo was lost on the way (a full receive buffer): the later ones still
    # match, a device frame passes, a foreign frame with an own ID is a second master
    script.script = [frame(0x200, b"\x02"), frame(0x110), frame(0x100, b"\x03"),
                     frame(0x100, b"\x09")]
    assert [m.arbitration_id for m in bus.recv_all()] == [0x110]
    assert bus.counts["echo"] == 2 and bus.counts["second_master"] == 1
    assert [(k, c) for k, c, _ in bus.bus_events()] == [("second_master", "0x100")]
    assert not bus._sent and not bus._sent_ids           # nothing left to match
    bus.close()


def test_without_echoes_every_frame_with_an_own_id_is_a_second_master():
    spec = parse_bus_spec("sim")
    with open_bus(spec, own_ids={0x100}) as rig, open_bus(spec) as other:
        other.send_all([frame(0x100), frame(0x120), frame(0x100, b"\x05")])
        assert [m.arbitration_id for m in rig.recv_all()] == [0x120]
        assert rig.counts["second_master"] == 2 and rig.counts["echo"] == 0
        events = rig.events()
        assert len(events) == 1 and "second_master: 0x100: frame 0x100" in events[0]


def test_recv_all_stops_at_its_time_budget_and_leaves_the_rest_queued():
    t = [0.0]

    def clock():                        # every look at the clock: 0.1 ms later
        t[0] += 1e-4
        return t[0]

    script = ScriptBus([frame(0x120, bytes([i])) for i in range(50)])
    bus = CanBus(script, parse_bus_spec("sim"), drain_budget_s=0.25e-3, clock=clock,
                 min_drain=2)
    calls = []
    while True:
        got = bus.recv_all()
        if not got:
            break
        calls.append([m.data[0] for m in got])
    # the clock is looked at from the third frame on (min_drain 2), at 0.2, 0.3, 0.4 ms:
    # the fifth frame is the first past the 0.25 ms budget, every call stops after it
    assert calls[0] == [0, 1, 2, 3, 4] and all(len(c) == 5 for c in calls)
    assert [x for c in calls for x in c] == list(range(50))        # in order, none lost
    assert [(k, c) for k, c, _ in bus.bus_events()] == [("backlog", "cut"),
                                                         ("backlog", "drained")]
    assert bus.counts["drain_cut"] == len(calls)   # the last one too (the queue looked full)
    bus.close()
    with CanBus(ScriptBus([frame(0x120)] * 50), parse_bus_spec("sim"), clock=clock) as whole:
        assert len(whole.recv_all()) == 50                 # no budget: the frame limit only
    with CanBus(ScriptBus([frame(0x120)] * 50), parse_bus_spec("sim"), drain_budget_s=1e-9,
                clock=clock, min_drain=5) as slow:
        assert len(slow.recv_all()) == 6   # a slow call still takes min_drain frames first


def test_send_all_returns_only_the_frames_the_interface_took():
    class Refusing(ScriptBus):
        def send(self, msg, timeout=None):
            if msg.arbitration_id == 0x101:
                raise can.CanOperationError("Failed to transmit: No buffer space available", 105)
            super().send(msg)

    bus = CanBus(Refusing(), parse_bus_spec("sim"))
    frames = [frame(0x100), frame(0x101), frame(0x102)]
    assert [m.arbitration_id for m in bus.send_all(frames)] == [0x100, 0x102]
    assert bus.counts["tx"] == 2 and bus.counts["tx_errors"] == 1
    ok = [frame(0x100)]
    assert bus.send_all(ok) is ok and bus.send_all([]) == []
    assert bus.bus_events()[0][:2] == ("tx_refused", "enobufs")
    bus.close()


def _error(can_id, data=bytes(8)):
    return can.Message(arbitration_id=can_id, is_error_frame=True, data=data)


def test_error_frames_are_judged_by_class_by_the_watchdogs():
    """Lost arbitration and a return to error-active are normal on a healthy bus: a second
    of them in numbers does not raise the "bus errors" fault; bus trouble beyond the
    budget does, and bus-off at once."""
    from rig.can import error_frames as ef
    from rig.hardware.dbc import DbcHardware
    from rig.rigconfig import load_rig_config
    from rig.safety.watchdogs import Watchdogs

    rc = load_rig_config()

    def judged(frames):
        wd = Watchdogs(rc.watchdogs, rc.limits)
        spec = parse_bus_spec("sim")
        findings = []
        with open_bus(spec) as bus, open_bus(spec) as injector:
            rig = DbcHardware(rc.can, bus, 1e-3)     # the health the rig's cycle judges
            for k, msg in enumerate(frames):
                injector.send(msg)
                health = rig.read(k * 1e-3).health
                findings += [f.key for f in wd.check(k * 1e-3, {}, {}, health, {}, {}, True)
                             if f.key.startswith("bus")]
        return set(findings), dict(bus.counts)

    budget = rc.watchdogs.bus_error_budget
    healthy = [_error(ef.CAN_ERR_LOSTARB, bytes([5] + [0] * 7)),
               _error(ef.CAN_ERR_CRTL, bytes([0, ef.CAN_ERR_CRTL_ACTIVE] + [0] * 6)),
               _error(ef.CAN_ERR_RESTARTED), _error(ef.CAN_ERR_CNT)] * (budget * 2)
    found, counts = judged(healthy)
    assert "bus_errors" not in found and "bus_off" not in found
    assert counts["error_frames"] == 0 and counts["error_frames_info"] == len(healthy)
    trouble = [_error(ef.CAN_ERR_PROT, bytes([0, 0, 0x01, 0x19] + [0] * 4))] * (budget + 1)
    found, counts = judged(trouble)
    assert "bus_errors" in found and counts["error_frames"] == budget + 1
    found, counts = judged([_error(ef.CAN_ERR_BUSOFF)])
    assert found == {"bus_off"} and counts["bus_off"] == 1


def test_a_bus_off_in_the_start_up_backlog_is_counted_not_discarded():
    spec = parse_bus_spec("sim")
    with open_bus(spec) as rig, open_bus(spec) as other:
        other.send_all([frame(0x110), _error(CAN_ERR_BUSOFF), frame(0x111)])
        assert rig.discard_pending() == 2
        assert rig.counts["backlog"] == 2 and rig.counts["bus_off"] == 1
        assert [(k, c) for k, c, _ in rig.bus_events()] == [("backlog", "startup"),
                                                            ("error_frame", "bus_off")]


def test_an_error_frame_in_a_raw_udp_multicast_backlog_is_found():
    from can.interfaces.udp_multicast.utils import pack_message

    from rig.can.bus import _UDP_ERROR_MARK, _udp_error_frame
    err = pack_message(_error(CAN_ERR_BUSOFF | 0x20))
    data = pack_message(frame(0x110, b"is_error_frame"))
    assert _UDP_ERROR_MARK in err and _UDP_ERROR_MARK not in data
    got = _udp_error_frame(err)
    assert got.is_error_frame and got.arbitration_id == CAN_ERR_BUSOFF | 0x20
    assert _udp_error_frame(b"\xae" + _UDP_ERROR_MARK) is None


def test_text_and_structured_events_drain_one_queue_and_a_flood_is_one_event():
    spec = parse_bus_spec("sim")
    with open_bus(spec) as rig, open_bus(spec) as other:
        other.send_all([_error(0x020)] * 30 + [_error(0x002, bytes([3] + [0] * 7))])
        rig.recv_all()
        events = rig.bus_events()
        assert [(k, c) for k, c, _ in events] == [("error_frame", "ack"),
                                                  ("error_frame", "lost_arbitration")]
        assert events[0][2].endswith("(and 29 more)") and rig.events() == []
        other.send_all([_error(0x020)])
        rig.recv_all()
        assert rig.events() == [f"bus sim: error_frame: ack: no acknowledgement (no other "
                                f"node on the bus received the frame) [0x020 "
                                f"0000000000000000]"]


def test_rig_and_simulator_endpoints_over_the_sim_bus():
    rig_ep, dev_ep = Endpoint.rig(CFG), Endpoint.devices(CFG)
    spec = parse_bus_spec("sim")
    with open_bus(spec, CFG.bus, rig_ep.tx_ids) as rig, open_bus(spec, CFG.bus, dev_ep.tx_ids) as dev:
        for k in range(30):
            now = k * 1e-3
            dev.send_all(dev_ep.encode(MEASURED, k, now))
            rig_ep.ingest(rig.recv_all(), now)
            rig.send_all(rig_ep.encode(COMMANDS, k, now))
            dev_ep.ingest(dev.recv_all(), now)
    assert rig_ep.values["omega_p"] == pytest.approx(150.0)
    assert dev_ep.values["T_mp"] == pytest.approx(1.25)
    assert rig_ep.stale(29e-3) == [] and dev_ep.stale(29e-3) == []
    # the sim bus keeps the sender's loop time as the frame's stamp (deterministic logs)
    assert rig_ep.rx_stamp["AMP_P_FB"] == rig_ep.rx_time["AMP_P_FB"] == 29e-3
    assert rig_ep.rx_stamp["TORQUE"] == pytest.approx((20 + CFG.schedule()["TORQUE"][1]) * 1e-3)


# -- SocketCAN (the hardware path) ------------------------------------------------------
def test_socketcan_vcan0_exchange():
    reason = af_can_missing()
    if reason:
        pytest.skip(f"SocketCAN test skipped: {reason}")
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip("SocketCAN test skipped: no vcan0 (modprobe vcan; ip link add vcan0 type "
                    "vcan; ip link set vcan0 up)")
    rig_ep, dev_ep = Endpoint.rig(CFG), Endpoint.devices(CFG)
    with open_bus("socketcan:vcan0", CFG.bus, rig_ep.tx_ids) as rig, \
            open_bus("socketcan:vcan0", CFG.bus, dev_ep.tx_ids) as dev:
        for k in range(20):
            dev.send_all(dev_ep.encode(MEASURED, k, k * 1e-3))
            rig.send_all(rig_ep.encode(COMMANDS, k, k * 1e-3))
            time.sleep(0.002)
            rig_ep.ingest(rig.recv_all(), k * 1e-3)
            dev_ep.ingest(dev.recv_all(), k * 1e-3)
    assert rig_ep.values["omega_p"] == pytest.approx(150.0)
    assert dev_ep.values["T_ms"] == pytest.approx(0.2, abs=2e-4)


# -- udp_multicast across two processes in a private network namespace ------------------
from rig import netns                                   # noqa: E402
from support.netns import netns_missing                 # noqa: E402


@pytest.mark.netns
def test_udp_multicast_two_processes_both_ways():
    reason = netns_missing()
    if reason:
        pytest.skip(f"udp_multicast cross-process test skipped: {reason}")
    me = Path(__file__).resolve()
    py = sys.executable
    script = (f"{netns.SETUP} && ({py} {me} peer dev > dev.json & "
              f"{py} {me} peer rig > rig.json; wait)")
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"empact-netns-{os.getpid()}"
    out.mkdir(exist_ok=True)
    proc = subprocess.run(netns.unshare_argv() + ["sh", "-c", script], cwd=out, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    reports = {role: json.loads((out / f"{role}.json").read_text()) for role in ("rig", "dev")}
    shutil.rmtree(out, ignore_errors=True)
    rig, dev = reports["rig"], reports["dev"]
    for r in (rig, dev):
        assert r["rejected"] == 0 and r["ignored"] == 0 and r["lost"] == 0, r
        assert r["echo"] > 0      # udp_multicast gave each its own frames back: filtered
    assert rig["frames"]["AMP_P_FB"] >= 100 and dev["frames"]["SERVO_CMD"] >= 100
    assert rig["values"]["omega_p"] == pytest.approx(150.0)
    assert rig["values"]["T_ds"] == pytest.approx(80.0)
    assert dev["values"]["T_mp"] == pytest.approx(1.25)
    assert dev["values"]["en_l"] is True


def peer(role: str, seconds: float = 0.6, wait: float = 10.0) -> dict:
    """One side of the udp_multicast test: send every 1 ms, ingest what comes, until
    ``seconds`` after the first frame from the other side, then report."""
    ep = Endpoint.rig(CFG) if role == "rig" else Endpoint.devices(CFG)
    values = COMMANDS if role == "rig" else MEASURED
    bus = open_bus("udp_multicast:239.74.163.2", CFG.bus, ep.tx_ids)
    t0 = time.monotonic()
    first = None
    k = 0
    try:
        while True:
            now = time.monotonic() - t0
            got = bus.recv_all()
            if got and first is None:
                first = now
            ep.ingest(got, now)
            bus.send_all(ep.encode(values, k, now))
            k += 1
            if (first is not None and now - first > seconds) or now > wait:
                break
            time.sleep(0.001)
        # keep answering a little longer so the other side's last cycles are served too
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            ep.ingest(bus.recv_all(), time.monotonic() - t0)
            bus.send_all(ep.encode(values, k, time.monotonic() - t0))
            k += 1
            time.sleep(0.001)
    finally:
        bus.close()
    s = ep.stats
    return {"role": role, "rejected": s["length"] + s["checksum"] + s["counter"] + s["decode"],
            "ignored": s["ignored"] + s["unknown_id"], "lost": s["lost"],
            "echo": bus.counts["echo"], "values": ep.values,
            "frames": {n: v["accepted"] for n, v in ep.frame_stats().items()},
            "events": ep.events()[:5]}


if __name__ == "__main__" and len(sys.argv) >= 3 and sys.argv[1] == "peer":
    print(json.dumps(peer(sys.argv[2])))
