"""Compiled codecs against cantools (the reference), round trips, checksum and counter."""
import itertools
import math

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from rig.can.codec import CHECKSUM, LENGTH, RANGE, EncodeError
from rig.can.crc import crc8, frame_crc
from rig.can.dbc import load_dbc

DB = load_dbc()
FRAMES = sorted(DB.frames)
CT = DB.cantools
SETTINGS = settings(max_examples=80, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def values_of(fc):
    """A strategy of {signal: physical value}: any float in each signal's [min, max] (off
    the scale grid too), whole numbers for integer signals."""
    parts = {}
    for s in fc.signals:
        if s.is_bool:
            parts[s.name] = st.booleans()
        elif s.is_int:
            parts[s.name] = st.integers(s.raw_min, s.raw_max)
        else:
            parts[s.name] = st.floats(s.phys(s.raw_min), s.phys(s.raw_max))
    return st.fixed_dictionaries(parts)


def middle(fc):
    return {s.name: (True if s.is_bool else s.phys((s.raw_min + s.raw_max) // 2))
            for s in fc.signals}


def test_crc8_sae_j1850_check_value():
    assert crc8(b"123456789") == 0x4B
    assert crc8(b"") == 0x00


@pytest.mark.parametrize("name", FRAMES)
@SETTINGS
@given(data=st.data(), counter=st.integers(0, 15))
def test_encode_equals_cantools_and_every_signal_round_trips(name, data, counter):
    """Any value in a signal's [min, max] comes back within half a scale step, and the
    compiled payload is byte for byte cantools' (counter and CRC given to it)."""
    fc = DB.frame(name)
    values = data.draw(values_of(fc))
    payload = fc.encode(values, counter)
    assert len(payload) == fc.length
    crc = payload[fc.crc_byte]
    assert crc == frame_crc(fc.frame_id, payload, fc.crc_byte)   # the plain reference CRC
    ref = CT.get_message_by_name(name).encode(
        {**values, fc.alive.name: counter, fc.crc.name: crc}, strict=True)
    assert payload == ref
    assert fc.check(payload) == counter
    out = {}
    fc.decode_into(payload, out)
    for s in fc.signals:
        if s.is_bool or s.is_int:
            assert out[s.name] == values[s.name], s.name
        else:
            assert abs(out[s.name] - values[s.name]) <= s.scale / 2 * (1 + 1e-9), s.name


@pytest.mark.parametrize("name", FRAMES)
@SETTINGS
@given(data=st.data())
def test_compiled_decode_equals_cantools_for_any_payload(name, data):
    fc = DB.frame(name)
    payload = data.draw(st.binary(min_size=fc.length, max_size=fc.length))
    ours = fc.decode(payload)
    ref = CT.get_message_by_name(name).decode(payload, decode_choices=False, scaling=True)
    assert ours.keys() == ref.keys()
    for key, value in ref.items():
        assert ours[key] == value, key


@pytest.mark.parametrize("name", FRAMES)
def test_range_ends_round_trip_exactly(name):
    fc = DB.frame(name)
    for end in ("raw_min", "raw_max"):
        values = {s.name: (end == "raw_max") if s.is_bool else s.phys(getattr(s, end))
                  for s in fc.signals}
        out = {}
        fc.decode_into(fc.encode(values, 0), out)
        for s in fc.signals:
            assert out[s.name] == pytest.approx(values[s.name], abs=1e-12), (s.name, end)


@pytest.mark.parametrize("name", FRAMES)
def test_every_one_and_two_bit_corruption_is_refused(name):
    """Exhaustive over the payload, checksum byte included (CRC-8 0x1D: Hamming distance 3
    at these lengths; the bus's own CRC-15 comes first on the wire)."""
    fc = DB.frame(name)
    payload = fc.encode(middle(fc), 7)
    nbits = 8 * fc.length
    for flips in itertools.chain(itertools.combinations(range(nbits), 1),
                                 itertools.combinations(range(nbits), 2)):
        bad = bytearray(payload)
        for bit in flips:
            bad[bit // 8] ^= 1 << (bit % 8)
        assert fc.check(bad) == CHECKSUM, flips
    assert f"frame 0x{fc.frame_id:03X} {name}: checksum" in fc.explain(bad)


def test_checksum_is_salted_with_the_frame_id():
    a, b = DB.frame("AMP_P_FB"), DB.frame("AMP_S_FB")   # same layout, different IDs
    values = {"theta_mp": 1.0, "omega_mp": 2.0, "T_mp_act": 0.5, "mp_status": 1}
    payload = a.encode(values, 3)
    assert a.check(payload) == 3
    assert b.check(payload) == CHECKSUM


@pytest.mark.parametrize("name", FRAMES)
def test_wrong_length_is_refused_with_the_frame_named(name):
    fc = DB.frame(name)
    payload = fc.encode(middle(fc), 1)
    for bad in (payload[:-1], payload + b"\0", b""):
        assert fc.check(bad) == LENGTH
        assert fc.explain(bad) == (f"frame 0x{fc.frame_id:03X} {name}: length {len(bad)} "
                                   f"bytes, expected {fc.length}")


def test_raw_value_outside_the_dbc_range_is_refused():
    fc = DB.frame("RIG_HEARTBEAT")            # rig_state 0..5 in a 4-bit field
    payload = bytearray(fc.encode({"rig_state": 2}, 0))
    payload[0] = (payload[0] & 0xF0) | 9
    payload[fc.crc_byte] = fc.expected_crc(payload)
    assert fc.check(payload) == RANGE
    assert "signal rig_state = 9 outside [0, 5]" in fc.explain(payload)


def test_torque_saturates_instead_of_wrapping():
    fc = DB.frame("SERVO_CMD")
    out = {}
    fc.decode_into(fc.encode({"T_mp": 100.0, "T_ms": -math.inf, "en_mp": 1, "en_ms": 0}, 0), out)
    assert out["T_mp"] == pytest.approx(8.19) and out["T_ms"] == pytest.approx(-1.2285)
    assert out["en_mp"] is True and out["en_ms"] is False


def test_motor_angles_wrap_modulo_their_span():
    fc = DB.frame("INV_D_FB")
    span = next(s for s in fc.signals if s.name == "theta_d").span
    base = {"theta_d": 1.234, "omega_d": 100.0, "T_d_act": 10.0, "d_status": 1}
    assert fc.encode({**base, "theta_d": 1.234 + 7 * span}, 0) == fc.encode(base, 0)


@pytest.mark.parametrize("bad, message", [
    ({"T_mp": math.nan}, "T_mp is NaN"),
    ({"T_ms": None}, "T_ms must be a number, got None"),
    ({"T_mp": "1.0"}, "T_mp must be a number, got '1.0'"),
])
def test_unencodable_values_name_frame_and_signal(bad, message):
    fc = DB.frame("SERVO_CMD")
    values = {"T_mp": 1.0, "T_ms": 0.2, "en_mp": True, "en_ms": True, **bad}
    with pytest.raises(EncodeError) as e:
        fc.encode(values, 0)
    assert str(e.value) == f"frame 0x100 SERVO_CMD: {message}"


def test_missing_value_is_named():
    with pytest.raises(EncodeError, match="frame 0x100 SERVO_CMD: missing value 'en_ms'"):
        DB.frame("SERVO_CMD").encode({"T_mp": 1.0, "T_ms": 0.2, "en_mp": True}, 0)


def test_alive_counter_is_taken_modulo_16():
    fc = DB.frame("TORQUE")
    values = {"T_in": 1.0, "T_ds": 2.0, "T_lm": 3.0}
    assert fc.check(fc.encode(values, 17)) == 1


@pytest.mark.parametrize("theta", [1e17, -1e17, 3.0e21, -7.25e19, 2.0 ** 60 + 0.5, 123456.78949])
def test_wrapping_angles_far_out_keep_the_exact_low_bits(theta):
    """The compiled packer takes a wrapping value modulo its span exactly as Python's
    arbitrary-precision round(p / scale) & mask does, beyond int64 too."""
    fc = DB.frame("INV_D_FB")
    s = next(s for s in fc.signals if s.name == "theta_d")
    payload = fc.encode({"theta_d": theta, "omega_d": 0.0, "T_d_act": 0.0, "d_status": 0}, 0)
    raw = int.from_bytes(payload, "little") >> s.start & s.mask
    assert raw == round(theta / s.scale) & s.mask


def test_an_infinite_wrapping_angle_is_refused_and_named():
    with pytest.raises(EncodeError, match="frame 0x.* INV_D_FB: theta_d is infinite"):
        DB.frame("INV_D_FB").encode({"theta_d": math.inf, "omega_d": 0.0, "T_d_act": 0.0,
                                     "d_status": 0}, 0)


@pytest.mark.parametrize("value, bit", [(True, 1), (False, 0), (1, 1), (0, 0), (None, 0),
                                        (math.nan, 1), (0.0, 0), ("", 0), ("x", 1)])
def test_a_bool_signal_takes_the_truth_of_its_value(value, bit):
    fc = DB.frame("SERVO_CMD")
    out = {}
    fc.decode_into(fc.encode({"T_mp": 0.0, "T_ms": 0.0, "en_mp": value, "en_ms": False}, 0), out)
    assert out["en_mp"] is bool(bit)


def test_numpy_numbers_and_python_ints_encode_like_floats():
    import numpy as np
    fc = DB.frame("SERVO_CMD")
    ref = fc.encode({"T_mp": 2.0, "T_ms": 0.0, "en_mp": True, "en_ms": False}, 5)
    for v in (2, np.float64(2.0), np.float32(2.0), np.int64(2)):
        assert fc.encode({"T_mp": v, "T_ms": 0, "en_mp": True, "en_ms": False}, 5) == ref
