"""Shared helpers of the replay and export tests (no tests here): one short log of the
simulated rig per test session, and damaged copies of it."""
from __future__ import annotations

import shutil
import struct
from pathlib import Path

# About 4 s of rig time: clamp, spin-up, load, a short shift, load off, spin-down; every
# controller is active and the commands move.
SEQUENCE = """\
name: replay_test
initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}
steps:
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.3}}
  - {name: spin up, ramp: {omega_p: 40, rate: 50}}
  - {name: load on, ramp: {T_load: 10, duration: 0.3}}
  - {name: shift, shift: {r_g: 0.6, rate: 0.002, timeout: 3}}
  - {name: load off, ramp: {T_load: 0, rate: 100}}
  - {name: spin down, ramp: {omega_p: 0, rate: 50}}
  - {name: standstill, wait: {until: "abs(omega_p) < 0.2", timeout: 1.0}}
"""


def sim_log(tmp_path_factory, name: str = "sim", inject=(), ok: bool = True) -> Path:
    """The session's log of the simulated rig (made once, reused by every test file);
    ``inject``: faults to inject (rig run --inject NAME@SECONDS) into a log of that name;
    ``ok``: the run must complete (False: it must not, e.g. an e-stop injected)."""
    base = tmp_path_factory.getbasetemp() / "replay-log"
    log = base / f"{name}.mcap"
    if not log.exists():
        from rig.session import Session
        base.mkdir(exist_ok=True)
        seq = base / "replay_test.yaml"
        seq.write_text(SEQUENCE, encoding="utf-8")
        part = base / f"{name}.mcap.part"
        res = Session(str(seq), fast=True, log=part, inject=list(inject)).run()
        assert res.ok == ok, res.reason
        part.rename(log)
    return log


def truncated_copy(log: Path, out: Path, fraction: float = 0.5) -> Path:
    """The first ``fraction`` of the file: a writer killed in the middle of the run."""
    data = log.read_bytes()
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


def chunk_offsets(log: Path) -> list[int]:
    """Byte offsets of the top-level chunk records (opcode 0x06) in file order."""
    data = log.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append(pos)
        if op == 0x02:          # footer
            break
        pos += 9 + length
    return out


def corrupted_copy(log: Path, out: Path, which: float = 0.5) -> tuple[Path, int]:
    """A copy with bytes of one chunk's compressed data overwritten (a bad disk sector):
    the chunk at ``which`` of the run; returns (path, its offset)."""
    shutil.copyfile(log, out)
    offsets = chunk_offsets(log)
    at = offsets[int(len(offsets) * which)]
    with open(out, "r+b") as f:
        f.seek(at + 9 + 60)          # inside the chunk: past its header fields
        f.write(b"\xde\xad\xbe\xef" * 16)
    return out, at
