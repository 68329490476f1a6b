"""Compiled encoder and decoder of one frame, built from its DBC definition.

cantools is the source of truth for the layout (rig/can/dbc.py reads the DBC with it);
this module turns each frame's signal list into three small straight-line functions
(bit positions, masks and scales as literals, one ``int.from_bytes`` / ``to_bytes``), so
that a 1 kHz loop spends about a microsecond per frame instead of cantools' 2-9 us. The
property tests (tests/test_can_codec.py) hold them equal to cantools' encode/decode.

Conventions (docs/protocol.md):
- Intel byte order, standard IDs, classic CAN (at most 8 bytes).
- Each frame has one ``<FRAME>_alive`` signal (4-bit counter) and one ``<FRAME>_crc`` byte
  (rig/can/crc.py: CRC-8 SAE J1850 over ID and payload with that byte zeroed).
- ``encode`` saturates a value outside its DBC [min, max] to the nearer end (a torque
  never wraps to the other sign); a signal with DBC attribute ``GenSigWrap = 1`` (motor
  angles) wraps modulo its span instead. NaN or a missing value is an EncodeError naming
  the frame and the signal.
- ``check`` refuses a payload with the wrong length, the wrong checksum or a raw value
  outside its DBC [min, max]; it returns the alive counter (0..15) or a negative reason.
- 1-bit unsigned signals decode to bool, scale-1 signals to int, the others to float.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from rig.can.crc import TABLE, XOR_OUT, id_salt

__all__ = ["SignalSpec", "FrameCodec", "EncodeError", "LENGTH", "CHECKSUM", "RANGE",
           "COUNTER", "REASONS"]

# check() results below zero: why a payload was refused (take() adds COUNTER).
LENGTH, CHECKSUM, RANGE, COUNTER = -1, -2, -3, -4
REASONS = {LENGTH: "length", CHECKSUM: "checksum", RANGE: "decode"}


class EncodeError(ValueError):
    """A value that cannot go into a frame: names the frame and the signal."""


@dataclass(frozen=True)
class SignalSpec:
    """One signal: where it sits and how raw maps to physical (phys = raw*scale + offset)."""
    name: str
    start: int            # bit position of the LSB (Intel order)
    length: int           # bits
    signed: bool
    scale: float
    offset: float
    minimum: float        # physical range from the DBC
    maximum: float
    unit: str = ""
    wrap: bool = False    # GenSigWrap: encode modulo the span, receivers unwrap
    choices: Mapping[int, str] | None = None
    receivers: tuple[str, ...] = ()
    comment: str = ""

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def rep_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def rep_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1

    @property
    def raw_min(self) -> int:
        r = math.ceil((self.minimum - self.offset) / self.scale - 1e-6)
        return max(self.rep_min, min(r, self.rep_max))

    @property
    def raw_max(self) -> int:
        r = math.floor((self.maximum - self.offset) / self.scale + 1e-6)
        return max(self.rep_min, min(r, self.rep_max))

    @property
    def span(self) -> float:
        """Physical period of a wrapping signal (2**length * scale)."""
        return (1 << self.length) * self.scale

    @property
    def resolution(self) -> float:
        return self.scale

    @property
    def is_bool(self) -> bool:
        return (self.length == 1 and not self.signed and self.scale == 1
                and self.offset == 0 and not self.choices)

    @property
    def is_int(self) -> bool:
        return (isinstance(self.scale, int) and isinstance(self.offset, int)
                and self.scale == 1 and self.offset == 0)

    def phys(self, raw: int) -> float:
        return raw * self.scale + self.offset


@dataclass
class FrameCodec:
    """Encoder/decoder of one frame; ``encode``, ``check`` and ``decode_into`` are compiled."""
    frame_id: int
    name: str
    length: int
    sender: str
    receivers: tuple[str, ...]
    signals: tuple[SignalSpec, ...]     # value signals, without alive and crc
    alive: SignalSpec
    crc: SignalSpec
    cycle_time_ms: int = 0
    send_type: str = "Cyclic"           # "Cyclic" or "IfActive" (sent while a value is set)
    comment: str = ""
    source: str = field(default="", repr=False)

    def __post_init__(self) -> None:
        self.keys = tuple(s.name for s in self.signals)
        self.salt = id_salt(self.frame_id)
        self.crc_byte = self.crc.start // 8
        self.label = f"frame 0x{self.frame_id:03X} {self.name}"
        self.source = _generate(self)
        namespace: dict = {"T": TABLE, "round": round}
        exec(compile(self.source, f"<codec {self.name}>", "exec"), namespace)  # noqa: S102
        self._encode = namespace["encode"]
        self.check = namespace["check"]
        self.decode_into = namespace["decode_into"]
        self.take = namespace["take"]

    # -- the hot path ----------------------------------------------------------------
    def encode(self, values: Mapping, counter: int) -> bytes:
        """Payload for ``values`` (a mapping with every key of ``keys``) and alive counter.
        (``_encode``, the compiled form, gives it as the bytearray a can.Message holds.)"""
        try:
            return bytes(self._encode(values, counter))
        except (KeyError, TypeError, ValueError, OverflowError):
            raise EncodeError(self._explain_encode(values)) from None

    # check(data) -> alive counter 0..15, or LENGTH / CHECKSUM / RANGE  (compiled)
    # decode_into(data, out) -> None: writes every value signal into out (compiled;
    #   call only after check(data) >= 0)
    # take(data, out, expect) -> check, then the alive counter judged against ``expect``
    #   (the counter due; -1: any): a repeat of the previous one, (expect - 1) mod 16, is
    #   COUNTER; otherwise decode_into(data, out) and the counter (compiled: the receive
    #   path in one call)

    # -- slow path: tests, logs and messages ------------------------------------------
    def decode(self, data: bytes) -> dict:
        """Every signal, alive and crc included, without checks (like cantools' decode)."""
        out: dict = {}
        self.decode_into(data, out)
        x = int.from_bytes(bytes(data), "little")
        out[self.alive.name] = (x >> self.alive.start) & self.alive.mask
        out[self.crc.name] = (x >> self.crc.start) & self.crc.mask
        return out

    def expected_crc(self, data: bytes) -> int:
        state = self.salt
        for i, b in enumerate(bytes(data)):
            state = TABLE[state ^ (0 if i == self.crc_byte else b)]
        return state ^ XOR_OUT

    def explain(self, data: bytes, reason: int | None = None) -> str:
        """One line saying why ``check(data)`` refused the payload."""
        data = bytes(data)
        if reason is None:
            reason = self.check(data)
        if reason == LENGTH:
            return f"{self.label}: length {len(data)} bytes, expected {self.length}"
        if reason == CHECKSUM:
            return (f"{self.label}: checksum 0x{data[self.crc_byte]:02X}, expected "
                    f"0x{self.expected_crc(data):02X}")
        if reason == RANGE:
            x = int.from_bytes(data, "little")
            for s in self.signals:
                raw = (x >> s.start) & s.mask
                if s.signed and raw > s.rep_max:
                    raw -= 1 << s.length
                if not s.raw_min <= raw <= s.raw_max:
                    unit = f" {s.unit}" if s.unit else ""
                    return (f"{self.label}: signal {s.name} = {s.phys(raw):g}{unit} outside "
                            f"[{s.minimum:g}, {s.maximum:g}]{unit}")
        return f"{self.label}: payload {data.hex()} accepted"

    def _explain_encode(self, values: Mapping) -> str:
        for s in self.signals:
            if s.name not in values:
                return f"{self.label}: missing value '{s.name}'"
            v = values[s.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                if not s.is_bool:
                    return f"{self.label}: {s.name} must be a number, got {v!r}"
            elif math.isnan(v):
                return f"{self.label}: {s.name} is NaN"
            elif math.isinf(v) and s.wrap:
                return f"{self.label}: {s.name} is infinite"
        return f"{self.label}: cannot encode {dict(values)!r}"


def _sext(expr: str, s: SignalSpec) -> str:
    """Source of the raw (sign-extended) value of ``s`` from int ``x``."""
    base = f"((x >> {s.start}) & {s.mask:#x})" if s.start else f"(x & {s.mask:#x})"
    if not s.signed:
        return base
    half = 1 << (s.length - 1)
    return f"(({base} ^ {half:#x}) - {half:#x})"


def _generate(fc: FrameCodec) -> str:
    """Python source of encode(v, counter), check(data), decode_into(data, out)."""
    n, k = fc.length, fc.crc_byte
    enc = ["def encode(v, counter):", "    x = 0"]
    for s in fc.signals:
        if s.is_bool:
            enc.append(f"    if v[{s.name!r}]: x |= {1 << s.start:#x}")
            continue
        enc.append(f"    p = v[{s.name!r}]")
        if not s.wrap:
            lo, hi = s.phys(s.raw_min), s.phys(s.raw_max)
            enc.append(f"    if p > {hi!r}: p = {hi!r}")
            enc.append(f"    elif p < {lo!r}: p = {lo!r}")
        if s.is_int:
            raw = "round(p)"
        else:
            num = f"(p - {s.offset!r})" if s.offset else "p"
            raw = f"round({num} / {s.scale!r})"
        shift = f" << {s.start}" if s.start else ""
        enc.append(f"    x |= ({raw} & {s.mask:#x}){shift}")
    enc.append(f"    x |= (counter & 15) << {fc.alive.start}")
    # the payload with the checksum byte still 0, then the CRC over ID and payload in
    # one expression, written into its byte
    enc.append(f"    d = bytearray(x.to_bytes({n}, 'little'))")
    crc = str(fc.salt)
    for i in range(n):
        crc = f"T[{crc}]" if i == k else f"T[{crc} ^ d[{i}]]"
    enc.append(f"    d[{k}] = {crc} ^ {XOR_OUT}")
    enc.append("    return d")

    chk = ["def check(data):", f"    if len(data) != {n}: return {LENGTH}"]
    for i in range(n):
        src = "c" if i else str(fc.salt)
        chk.append(f"    c = T[{src}]" if i == k else f"    c = T[{src} ^ data[{i}]]")
    chk.append(f"    if (c ^ {XOR_OUT}) != data[{k}]: return {CHECKSUM}")
    chk.append("    x = int.from_bytes(data, 'little')")
    for s in fc.signals:
        if s.raw_min > s.rep_min or s.raw_max < s.rep_max:
            chk.append(f"    r = {_sext('x', s)}")
            chk.append(f"    if r < {s.raw_min} or r > {s.raw_max}: return {RANGE}")
    chk.append(f"    return (x >> {fc.alive.start}) & 15")

    dec = ["def decode_into(data, out):", "    x = int.from_bytes(data, 'little')"]
    # take(): check's lines up to its last, the counter judged, then decode_into's body
    take = ["def take(data, out, expect):"] + chk[1:-1] + [
        f"    a = (x >> {fc.alive.start}) & 15",
        f"    if a != expect and a == ((expect - 1) & 15) and expect >= 0: return {COUNTER}"]
    for s in fc.signals:
        raw = _sext("x", s)
        if s.is_bool:
            val = f"{raw} == 1"
        elif s.is_int:
            val = raw
        else:
            val = f"{raw} * {s.scale!r}" + (f" + {s.offset!r}" if s.offset else "")
        dec.append(f"    out[{s.name!r}] = {val}")
    take += dec[2:] + ["    return a"]
    return "\n".join(enc + [""] + chk + [""] + dec + [""] + take) + "\n"
