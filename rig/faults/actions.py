"""What an injected fault does, one small action each: frames dropped, corrupted or
re-encoded with a wrong value (the frame stays valid), and the non-frame actions (a
device trip, the e-stop button, bus-off, a loop stall, a traction loss) that
rig.faults.injector applies at their time."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FrameAction", "Drop", "Corrupt", "Freeze", "Noise", "Other"]


# -- the actions (small and pure) ---------------------------------------------------------
class FrameAction:
    """Changes or drops frames of one ID from time t0 on."""

    def __init__(self, frame_id: int):
        self.frame_id = frame_id

    def __call__(self, data: bytes) -> bytes | None:   # None: drop the frame
        raise NotImplementedError


class Drop(FrameAction):
    """Loss of a frame: nothing of this ID reaches the bus."""

    def __call__(self, data: bytes) -> bytes | None:
        return None


class Corrupt(FrameAction):
    """Flip bits of one payload byte in the next ``count`` frames: the checksum no longer
    matches, the receiver rejects (and counts) each one."""

    def __init__(self, frame_id: int, count: int, byte: int = 0, mask: int = 0x5A):
        super().__init__(frame_id)
        self.left, self.byte, self.mask = count, byte, mask

    def __call__(self, data: bytes) -> bytes | None:
        if self.left <= 0:
            return data
        self.left -= 1
        b = bytearray(data)
        b[self.byte] ^= self.mask
        return bytes(b)


class _Recode(FrameAction):
    """Decode, change one signal, encode again with the frame's own alive counter: the
    frame stays valid (checksum and counter), only the value is wrong."""

    def __init__(self, codec, signal: str):
        super().__init__(codec.frame_id)
        if signal not in codec.keys:
            raise ValueError(f"{codec.label} has no signal {signal}")
        self.codec, self.signal = codec, signal

    def value(self, v: float) -> float:
        raise NotImplementedError

    def __call__(self, data: bytes) -> bytes | None:
        c = self.codec
        if c.check(bytes(data)) < 0:
            return data                       # already broken: leave it for the receiver
        vals = c.decode(data)
        counter = vals[c.alive.name]
        vals = {k: vals[k] for k in c.keys}
        vals[self.signal] = self.value(vals[self.signal])
        return c.encode(vals, counter)


class Freeze(_Recode):
    """Stuck sensor: the value of the first frame after t0, forever."""
    frozen: float | None = None

    def value(self, v: float) -> float:
        if self.frozen is None:
            self.frozen = v
        return self.frozen


class Noise(_Recode):
    """Noisy sensor: adds N(0, std^2) in the signal's unit."""

    def __init__(self, codec, signal: str, std: float, seed: int = 7):
        super().__init__(codec, signal)
        self.std, self.rng = std, np.random.default_rng(seed)

    def value(self, v: float) -> float:
        return float(v) + float(self.rng.normal(0.0, self.std))


@dataclass
class Other:
    """A non-frame action: kind is device | bus | loop | plant; what says what to do."""
    kind: str
    what: dict
    duration_s: float = math.inf
