"""The log pipe's encodings (rig/log/wire.py): a message batch sent as msgpack writes the
same file bytes as the same batch pickled, for every kind of value a channel declares and
for the odd ones the writer's safe path handles; what msgpack cannot carry exactly goes
pickled."""
from __future__ import annotations

import math
import pickle

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.log import wire
from rig.log.mcapfile import McapFile
from rig.log.schema import FIELD_TYPES
from rig.log.writer import _Session


class _Reply:
    def send(self, msg) -> None:
        pass


def _file_bytes(path, frames: list) -> bytes:
    """The MCAP file the writer's session makes of these pipe frames."""
    f = McapFile(path)
    s = _Session(f, {"chunk_s": 1e9})
    for data in frames:
        s.handle(wire.loads(data), _Reply())
    f.finish()
    return path.read_bytes()


_floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 1e-5, 1e14, 1e16, 123456.789, -2.5e-300, 5e-324])
_ints = st.integers(min_value=-(1 << 63), max_value=(1 << 64) - 1) | st.sampled_from(
    [(1 << 53) + 1, -(1 << 63), (1 << 63) + 1, (1 << 64) - 1, 0])
_text = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12)
_bytes = st.binary(max_size=8)
_VALUE = {"number": _floats | _ints | st.booleans(), "integer": _ints | st.booleans(),
          "boolean": st.booleans(), "string": _text, "hex": _bytes | _bytes.map(bytearray)}
_odd = st.none() | _floats | _text | _bytes | st.booleans()     # a value of another type


@st.composite
def _channel(draw):
    types = draw(st.lists(st.sampled_from(FIELD_TYPES), min_size=1, max_size=6))
    digits = draw(st.sampled_from([14, 17]))

    def row():
        return st.tuples(*(_VALUE[t] | _odd if draw(st.booleans()) else _VALUE[t]
                           for t in types))
    rows = draw(st.lists(row() | st.lists(_floats, max_size=7).map(tuple), max_size=8))
    return types, digits, rows


@settings(deadline=None, max_examples=80)
@given(st.lists(_channel(), min_size=1, max_size=3), st.integers(0, 10**12))
def test_msgpack_batch_writes_the_file_bytes_of_the_pickled_batch(tmp_path_factory, channels,
                                                                   t0):
    decl, rows = [], []
    for cid, (types, digits, values) in enumerate(channels, start=1):
        fields = tuple((f"f{i}", t, "") for i, t in enumerate(types))
        decl.append(wire.frame(("c", cid, f"/c{cid}", fields, f"c{cid}", digits, {})))
        rows += [(cid, t0 + k, v) for k, v in enumerate(values)]
    rows.append((len(channels) + 1, t0, (1.0,)))          # an unknown channel: dropped
    tmp = tmp_path_factory.mktemp("wire")
    packed = wire.batch_frame(rows)
    pickled = pickle.dumps(("m", rows), protocol=pickle.HIGHEST_PROTOCOL)
    assert _file_bytes(tmp / "a.mcap", decl + [packed]) == \
        _file_bytes(tmp / "b.mcap", decl + [pickled])


def test_the_rigs_rows_go_as_msgpack():
    """The values the rig's channels carry (floats, ints, bools, text, CAN data) are
    msgpack's; they come back equal, in tuples, with bytes for the CAN data."""
    rows = [(1, 5, (0.001, 0x101, False, False, 8, bytearray(b"\x01\x02"))),
            (3, 5, (1.5, -0.0, math.inf, math.nan, 7, "RUNNING", None))]
    data = wire.batch_frame(rows)
    assert data[0] == 0x92
    kind, back = wire.loads(data)
    assert kind == "m" and all(type(r) is tuple and type(r[2]) is tuple for r in back)
    assert back[0] == (1, 5, (0.001, 0x101, False, False, 8, b"\x01\x02"))
    assert math.copysign(1.0, back[1][2][1]) == -1.0 and math.isnan(back[1][2][3])


def test_what_msgpack_cannot_carry_exactly_goes_pickled():
    for odd in (np.float64(0.1), np.int64(3), 1 << 70, "lone \ud800", object()):
        rows = [(1, 5, (1.0, odd))]
        data = wire.batch_frame(rows)
        assert data[0] == 0x80, odd                        # a pickle
        if type(odd) is not object:
            assert wire.loads(data) == ("m", rows)


def test_rows_that_are_not_triples_reach_the_writer_as_the_pickle_gives_them():
    rows = [[1, 2.5, [1.0, 2.0]], (1, 3, (1.0,)), [1, 4]]
    assert wire.loads(wire.batch_frame(rows)) == ("m", [(1, 2.5, (1.0, 2.0)), (1, 3, (1.0,)),
                                                        (1, 4)])
