"""The device layer (rig/can/endpoint.py): both ends of the protocol, in lockstep without a bus."""
import math

import can
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from rig.can.config import CanConfig
from rig.can.endpoint import Endpoint

from support.frames import COMMANDS, MEASURED

CFG = CanConfig.default()
DT = 1e-3
def pair():
    return Endpoint.rig(CFG, DT), Endpoint.devices(CFG, DT)


def run(rig, dev, cycles, start=0, measured=MEASURED, drop=()):
    """Lockstep: devices send, rig ingests, rig sends, devices ingest; ``drop`` removes
    frames (by name) on their way to the rig."""
    ids = {CFG.db.frame(n).frame_id for n in drop}
    for k in range(start, start + cycles):
        now = k * DT
        rig.ingest([m for m in dev.encode(measured, k, now) if m.arbitration_id not in ids], now)
        dev.ingest(rig.encode(COMMANDS, k, now), now)


def one(endpoint, name, values, cycle=0):
    fid = CFG.db.frame(name).frame_id
    return next(m for m in endpoint.encode(values, cycle) if m.arbitration_id == fid)


def test_both_ends_carry_every_value_within_resolution():
    rig, dev = pair()
    run(rig, dev, 20)
    for key, value in MEASURED.items():
        s = next(s for f in CFG.db.frames.values() for s in f.signals if s.name == key)
        assert rig.values[key] == pytest.approx(value, abs=s.scale / 2 + 1e-12), key
    for key, value in COMMANDS.items():
        s = next(s for f in CFG.db.frames.values() for s in f.signals if s.name == key)
        assert dev.values[key] == pytest.approx(value, abs=s.scale / 2 + 1e-12), key
    assert rig.stale(19 * DT) == [] and dev.stale(19 * DT) == []
    assert rig.stats["accepted"] > 0 and all(rig.stats[r] == 0 for r in
                                             ("length", "checksum", "counter", "decode"))
    assert rig.events() == [] and dev.events() == []
    assert rig.rx_time["AMP_P_FB"] == pytest.approx(19 * DT)


def test_frames_go_out_at_their_rates_by_cycle_count():
    rig, dev = pair()
    sent = {}
    for k in range(100):
        for m in rig.encode(COMMANDS, k) + dev.encode(MEASURED, k):
            sent.setdefault(CFG.db.frame(m.arbitration_id).name, []).append(k)
    assert len(sent["SERVO_CMD"]) == len(sent["AMP_P_FB"]) == len(sent["SHAFT_SPEED"]) == 100
    assert len(sent["INV_CMD"]) == len(sent["INV_D_FB"]) == 20
    assert len(sent["TORQUE"]) == len(sent["RIG_HEARTBEAT"]) == 10
    assert "ESTOP" not in sent
    period, phase = CFG.schedule(DT)["INV_CMD"]
    assert all(k % period == phase for k in sent["INV_CMD"])


def test_internal_cycle_count_follows_calls():
    rig = Endpoint.rig(CFG, DT)
    counts = [len(rig.encode(COMMANDS)) for _ in range(10)]
    assert rig.cycle == 10 and sum(counts) == 10 + 2 + 1   # SERVO_CMD, 2 x INV_CMD, heartbeat


def test_a_stopped_frame_is_stale_on_the_cycle_after_its_limit():
    rig, dev = pair()
    run(rig, dev, 50)                              # last AMP_P_FB accepted at cycle 49
    limit = rig.limit("AMP_P_FB")
    assert limit == pytest.approx(0.005)
    stale_at = None
    for k in range(50, 70):
        run(rig, dev, 1, start=k, drop=("AMP_P_FB",))
        if "AMP_P_FB" in rig.stale(k * DT):
            stale_at = stale_at or k
    assert stale_at == 55                          # age 6 ms > 5 ms; at cycle 54 it is 5 ms
    assert rig.age("AMP_P_FB", 69 * DT) == pytest.approx(0.020)
    assert rig.stale(69 * DT) == ["AMP_P_FB"]      # the others keep coming
    run(rig, dev, 1, start=70)
    assert rig.stale(70 * DT) == []


def test_slow_frames_have_slower_limits_and_never_received_frames_are_stale():
    rig, dev = pair()
    assert set(rig.stale(0.0)) == {"AMP_P_FB", "AMP_S_FB", "SHAFT_SPEED", "INV_D_FB",
                                   "INV_L_FB", "TORQUE"}            # ESTOP is not aged
    assert rig.age("TORQUE", 0.0) == math.inf
    run(rig, dev, 12)
    assert rig.stale(11 * DT) == []
    assert rig.limit("TORQUE") == pytest.approx(0.040) and rig.limit("ESTOP") == 0
    assert dev.limit("RIG_HEARTBEAT") == pytest.approx(0.020)


def test_repeated_counter_is_refused_and_skips_are_counted():
    rig, dev = pair()
    m0 = one(dev, "SHAFT_SPEED", MEASURED, 0)
    assert rig.ingest([m0], 0.0) == 1
    assert rig.ingest([m0], 0.001) == 0               # same alive counter: stale data
    assert rig.stats["counter"] == 1 and rig.frame_stats()["SHAFT_SPEED"]["counter"] == 1
    for k in range(1, 4):                              # three frames lost on the way
        one(dev, "SHAFT_SPEED", MEASURED, k)
    m4 = one(dev, "SHAFT_SPEED", {**MEASURED, "omega_p": 10.0}, 4)
    assert rig.ingest([m4], 0.004) == 1
    assert rig.values["omega_p"] == pytest.approx(10.0)
    assert rig.stats["counter_skip"] == 1 and rig.stats["lost"] == 3
    events = rig.events()
    assert any("frame 0x120 SHAFT_SPEED: alive counter" in e and "repeated" in e for e in events)
    assert any("3 frame(s) lost" in e for e in events)


def corrupt(msg, data):
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=data)


def test_corrupted_frames_are_rejected_counted_and_named():
    rig, dev = pair()
    good = one(dev, "AMP_P_FB", MEASURED)
    before = dict(rig.values)
    flipped = bytearray(good.data)
    flipped[2] ^= 0x10
    frames = [corrupt(good, flipped), corrupt(good, good.data[:7]),
              can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\0" * 8),
              can.Message(arbitration_id=0x110, is_extended_id=True, data=good.data),
              can.Message(arbitration_id=0x110, is_extended_id=False, is_remote_frame=True),
              can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\0" * 5),
              can.Message(is_error_frame=True, arbitration_id=0x40)]
    assert rig.ingest(frames, 0.0) == 0
    assert rig.values == before
    s = rig.stats
    assert (s["checksum"], s["length"], s["unknown_id"], s["ignored"], s["error_frames"]) == \
        (1, 2, 2, 1, 1)
    assert rig.frame_stats()["AMP_P_FB"]["checksum"] == 1
    events = rig.events()
    assert "rejected frame 0x110 AMP_P_FB: checksum" in events[0]
    assert "frame 0x110 AMP_P_FB: length 7 bytes, expected 8" in events[1]
    assert "unknown frame ID 0x7FF" in events[2]
    assert rig.ingest([good], 0.001) == 1             # the good one is still taken afterwards


def test_implausible_value_is_a_decode_reject():
    rig, dev = pair()
    fc = CFG.db.frame("RIG_HEARTBEAT")
    data = bytearray(fc.encode({"rig_state": 1}, 0))
    data[0] = (data[0] & 0xF0) | 0xF
    data[fc.crc_byte] = fc.expected_crc(data)
    assert dev.ingest([can.Message(arbitration_id=fc.frame_id, is_extended_id=False,
                                   data=data)], 0.0) == 0
    assert dev.stats["decode"] == 1
    assert "signal rig_state = 15 outside [0, 5]" in dev.events()[0]


messages = st.builds(
    lambda fid, ext, data, dlc, remote, err, fd: can.Message(
        arbitration_id=fid, is_extended_id=ext, data=data, dlc=dlc, is_remote_frame=remote,
        is_error_frame=err, is_fd=fd, check=False),
    fid=st.one_of(st.sampled_from(sorted(CFG.db.by_id)), st.integers(0, 0x1FFFFFFF)),
    ext=st.booleans(), data=st.binary(max_size=64), dlc=st.integers(0, 64),
    remote=st.booleans(), err=st.booleans(), fd=st.booleans())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(messages, max_size=12), side=st.booleans())
def test_ingest_never_raises_on_any_frame(frames, side):
    ep = Endpoint.rig(CFG) if side else Endpoint.devices(CFG)
    keys = set(ep.values)
    taken = ep.ingest(frames, 1.0)
    s = ep.stats
    counted = (s["accepted"] + s["length"] + s["checksum"] + s["counter"] + s["decode"]
               + s["unknown_id"] + s["ignored"] + s["error_frames"])
    assert counted == len(frames) and 0 <= taken <= len(frames)
    assert set(ep.values) == keys
    assert all(isinstance(e, str) for e in ep.events())


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(CFG.db.frames)), body=st.binary(min_size=8, max_size=8),
       ext=st.booleans())
def test_ingest_never_raises_on_frames_with_a_valid_checksum(name, body, ext):
    fc = CFG.db.frame(name)
    data = bytearray(body[:fc.length])
    data[fc.crc_byte] = fc.expected_crc(data)
    for ep in (Endpoint.rig(CFG), Endpoint.devices(CFG)):
        keys = set(ep.values)
        ep.ingest([can.Message(arbitration_id=fc.frame_id, is_extended_id=ext, data=data)], 0.0)
        assert set(ep.values) == keys and all(isinstance(v, (bool, int, float))
                                              for v in ep.values.values())


def test_non_message_objects_do_not_escape_either():
    rig = Endpoint.rig(CFG)
    assert rig.ingest([None, object()], 0.0) == 0
    assert rig.stats["decode"] == 2 and "receive error" in rig.events()[0]


def test_estop_is_sent_at_once_repeated_while_pressed_and_once_on_release():
    rig, dev = pair()
    fid = CFG.db.frame("ESTOP").frame_id
    sent = []
    for k in range(200):
        pressed = 10 <= k < 120
        msgs = [m for m in dev.encode({**MEASURED, "estop": pressed}, k) if m.arbitration_id == fid]
        sent += [k] * len(msgs)
        rig.ingest(msgs, k * DT)
        if k == 10:
            assert rig.values["estop"] is True
    assert sent == [10, 60, 110, 120]
    assert rig.values["estop"] is False and rig.stats["accepted"] == 4


def test_motor_angles_are_unwrapped_over_many_turns():
    rig, dev = pair()
    values = dict(MEASURED)
    for k in range(0, 2000):
        t = k * DT
        values.update(theta_d=525.0 * t, omega_d=525.0, theta_l=-300.0 * t, theta_mp=-40.0 * t)
        rig.ingest(dev.encode(values, k, t), t)
    last = max(k for k in range(2000) if k % 5 == CFG.schedule(DT)["INV_D_FB"][1])
    assert rig.values["theta_d"] == pytest.approx(525.0 * last * DT, abs=1e-3)   # 4 wraps
    last_l = max(k for k in range(2000) if k % 5 == CFG.schedule(DT)["INV_L_FB"][1])
    assert rig.values["theta_l"] == pytest.approx(-300.0 * last_l * DT, abs=1e-3)
    assert rig.values["theta_mp"] == pytest.approx(-40.0 * 1999 * DT, abs=1e-3)


def test_a_nan_command_is_not_sent_counted_and_logged_once_per_run():
    rig, dev = pair()
    bad = {**COMMANDS, "T_mp": math.nan}
    fid = CFG.db.frame("SERVO_CMD").frame_id
    out = []
    for k in range(3):
        out += rig.encode(bad, k)
    assert fid not in {m.arbitration_id for m in out}
    assert rig.stats["encode_errors"] == 3
    assert [e for e in rig.events() if "not sent" in e] == [
        "t=0.000000 not sent: frame 0x100 SERVO_CMD: T_mp is NaN"]
    dev.ingest(out, 0.0)
    dev.ingest(rig.encode(COMMANDS, 3), 0.003)       # the device still sees no gap in counters
    dev.ingest(rig.encode(COMMANDS, 4), 0.004)
    assert dev.stats["counter_skip"] == 0 and dev.frame_stats()["SERVO_CMD"]["accepted"] == 2


def test_lockstep_is_deterministic():
    def trace():
        rig, dev = pair()
        log = []
        for k in range(300):
            now = k * DT
            values = {**MEASURED, "theta_d": 3.0 * k, "omega_p": 150 + 0.01 * k}
            d = dev.encode(values, k, now)
            rig.ingest(d, now)
            r = rig.encode({**COMMANDS, "T_mp": rig.values["omega_p"] / 100}, k, now)
            dev.ingest(r, now)
            log += [(m.arbitration_id, bytes(m.data)) for m in d + r]
        return log
    assert trace() == trace()


def test_unknown_node_is_refused():
    with pytest.raises(ValueError, match="unknown DBC node 'AMP_X'"):
        Endpoint(CFG, ["AMP_X"])


def _fields(m: can.Message) -> dict:
    return {k: getattr(m, k) for k in can.Message.__slots__ if k != "__weakref__"}


def test_frames_built_field_by_field_are_what_python_can_builds():
    # Endpoint.encode and the lockstep bus (rig/can/lockstep_bus.py) set can.Message's
    # fields one by one instead of calling its constructor: every field must be what
    # python-can itself makes (a new field in a later python-can fails here, not later)
    import copy

    from rig.can.bus import open_bus, parse_bus_spec

    rig, dev = pair()
    out = rig.encode(COMMANDS, 0, now=0.25) + dev.encode(MEASURED, 0, now=0.25)
    assert out
    for m in out:
        want = can.Message(timestamp=0.25, arbitration_id=m.arbitration_id,
                           is_extended_id=False, data=bytes(m.data), check=False)
        assert _fields(m) == _fields(want) and type(m.data) is bytearray
    spec = parse_bus_spec("sim")
    with open_bus(spec) as a, open_bus(spec) as b:
        for m in out:
            a.bus.send(m)
        got = b.bus.drain(100)
    assert len(got) == len(out)
    for m, r in zip(out, got):
        want = copy.deepcopy(m)                   # what python-can's VirtualBus delivers
        want.channel, want.is_rx = spec.channel, True
        assert _fields(r) == _fields(want) and r is not m
