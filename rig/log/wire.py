"""The frames of the log pipe (LogTap -> writer process -> live view process).

A message batch ``("m", [(channel_id, log_time_ns, values), ...])`` is encoded as
msgpack by msgspec: about 4x cheaper than pickling it, and the encoding is paid in the
rig's cycle (the handover, every ``batch_cycles`` cycles). Every other frame
(declarations, attachments, metadata, syncs, the live view's control messages) and any
batch msgspec cannot encode exactly is pickled. ``loads`` tells the two apart by the
first byte: a pickle (protocol 2 or later) starts with 0x80, the msgpack batch with 0x92
(an array of two).

What comes out of ``loads`` formats to the same bytes in the writer
(rig.log.schema.make_formatter) as the pickled batch would, for the values a channel
declares: float (NaN, inf, -0.0 included; the 64 bits travel as they are), int, bool,
str, bytes / bytearray / memoryview (hex fields: bytes come back), None. msgspec refuses
what it cannot carry exactly, and such a batch is pickled instead: numpy scalars and
other subclasses of float, ints beyond 64 bits, str with a lone surrogate, any other
object. Two kinds of value do come back otherwise than a pickle would give them, and no
channel of the rig logs them: a list or tuple inside a row comes back as a list (in a
string field its text is ``[...]``, not ``(...)``), and an Enum member comes back as its
value (the text of its value, not ``Class.NAME``). tests/test_log_wire.py holds the
two transports to the same file bytes on generated rows.
"""
from __future__ import annotations

import pickle

import msgspec

__all__ = ["batch_frame", "frame", "loads", "DAMAGED"]

_ENC = msgspec.msgpack.Encoder()
_BATCH = msgspec.msgpack.Decoder(tuple[str, list[tuple[int, int, tuple]]])
_ANY = msgspec.msgpack.Decoder()
_MSGPACK_PAIR = 0x92
_PROTOCOL = pickle.HIGHEST_PROTOCOL
#: what ``loads`` raises for a damaged frame of either encoding (besides EOFError,
#: ValueError and the like a cut pickle gives)
DAMAGED = (pickle.UnpicklingError, msgspec.DecodeError)


def frame(msg) -> bytes:
    """Any frame of the protocol, pickled."""
    return pickle.dumps(msg, protocol=_PROTOCOL)


def batch_frame(rows: list) -> bytes:
    """The frame of one message batch: msgpack, or a pickle where msgpack cannot carry a
    value exactly (see the module docstring)."""
    try:
        return _ENC.encode(("m", rows))
    except (TypeError, ValueError, OverflowError, UnicodeEncodeError):
        return pickle.dumps(("m", rows), protocol=_PROTOCOL)


def loads(data) -> tuple:
    """The message of one frame (either encoding); a damaged frame raises."""
    if data[0] != _MSGPACK_PAIR:
        return pickle.loads(data)
    try:
        return _BATCH.decode(data)
    except msgspec.ValidationError:
        # a batch whose rows are not (int, int, values): as the pickle would give it, for
        # the writer's own checks (bad time, unknown channel) to judge row by row
        kind, rows = _ANY.decode(data)
        return kind, [_row(r) for r in rows]


def _row(r):
    if isinstance(r, list):
        r = tuple(r)
        if len(r) == 3 and isinstance(r[2], list):
            r = (r[0], r[1], tuple(r[2]))
    return r
