"""CRC-8 SAE J1850 of the frame checksums (configs/empact.dbc, docs/protocol.md).

Polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection (check value of
b"123456789" is 0x4B). A frame's checksum runs over its 11-bit ID as two bytes (low,
high), which salts it so that a payload valid for one ID is not valid for another, then
over the payload with the checksum byte set to 0. The table form is what the compiled
codecs inline; ``crc8`` is the plain reference.
"""
from __future__ import annotations

__all__ = ["POLY", "INIT", "XOR_OUT", "TABLE", "crc8", "id_salt", "frame_crc"]

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table()


def crc8(data: bytes, state: int = INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` starting from ``state`` (INIT for a fresh CRC)."""
    for b in data:
        state = TABLE[state ^ b]
    return state ^ XOR_OUT


def id_salt(frame_id: int) -> int:
    """The CRC state after the frame ID bytes (low, high): each frame's starting state."""
    state = TABLE[INIT ^ (frame_id & 0xFF)]
    return TABLE[state ^ ((frame_id >> 8) & 0xFF)]


def frame_crc(frame_id: int, payload: bytes, crc_byte: int) -> int:
    """The checksum a frame must carry: over ID and payload with byte ``crc_byte`` zeroed."""
    state = id_salt(frame_id)
    for i, b in enumerate(payload):
        state = TABLE[state ^ (0 if i == crc_byte else b)]
    return state ^ XOR_OUT
