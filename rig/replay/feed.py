"""The controllers' inputs of a log, cycle by cycle, read ahead on the second core.

Why a feed: reading a log (decompression, CRC, JSON of three topics) costs about as
much as the controllers themselves, and none of it depends on them. So a child
process (fork) reads the log while the parent runs the device layer, estimates,
sequence, controllers and supervisor (rig/replay/controllers.py); batches of cycles
(one chunk of the log each) go through a pipe, which blocks when full: memory stays
bounded. The same code runs in-process with ``parallel=False`` (and where fork is not
available): the two give the same cycles, bit for bit (float64 through pickle).

A cycle is ``(t, frames, setpoints, state, logged, timing)``: the loop time t [s] of
the /rig/commands message that closes it (rig/loop.py's formula), the cycle's /can/rx
frames as ``Frame`` argument tuples in the logged order (``Frame(*f)``), the
/rig/setpoints message in force if it is a new one (else None), the logged state, the
logged commands (COMMAND_KEYS order) and the cycle's /rig/timing message (``(overruns,
stall_us)``; None for a cycle that logged none, the emergency stop's).

Damage: the feed ends at the first /rig/commands message that a log problem precedes
(the inputs after it are incomplete); ``damaged`` is then the last problem before it
and ``problems`` those met until there, else every problem of the pass.
"""
from __future__ import annotations

import gc
import multiprocessing
import os
import pickle
import sys
import traceback
from bisect import bisect_left

from controllers.rig_controllers import COMMAND_KEYS

__all__ = ["Feed", "TOPICS"]

TOPICS = ("/can/rx", "/rig/setpoints", "/rig/commands", "/rig/timing")
_MAX_SEND = 2048                   # cycles per pipe message (a foreign log's big chunk)
_PARALLEL_MIN_BYTES = 2 << 20      # smaller logs: in-process (a fork costs more)
_SWITCH_S = 5e-4                   # the child's GIL hand-over: its decompression thread
                                   # gets the GIL back within 0.5 ms, not 5


class Feed:
    """``Feed(log, parallel=None)``: iterate for lists of cycles; after the end
    ``problems`` (texts) and ``damaged``; ``close()`` stops it early. ``parallel``:
    True a child process, False this one, None by the log's size and the machine's
    load (``_core_free``); this one anyway
    where fork is not available or this is a daemonic process (it may have none)."""

    def __init__(self, log, parallel: bool | None = None):
        self.log = log
        if parallel is None:
            parallel = os.path.getsize(log.path) >= _PARALLEL_MIN_BYTES and _core_free()
        self.parallel = (bool(parallel) and not multiprocessing.current_process().daemon
                         and "fork" in multiprocessing.get_all_start_methods())
        self.problems: list[str] = []
        self.damaged: str | None = None
        self._proc = self._conn = None
        self._gen = None
        if self.parallel:
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe(duplex=False)
            self._proc = ctx.Process(target=_child, args=(child, log),
                                     name="rig-replay-feed", daemon=True)
            self._proc.start()
            child.close()
        else:
            self._state = _State()
            self._gen = _produce(log, self._state)

    def __iter__(self):
        if not self.parallel:
            yield from self._gen
            self.problems, self.damaged = self._state.problems, self._state.damaged
            return
        recv, loads = self._conn.recv_bytes, pickle.loads
        while True:
            try:
                kind, a, b = loads(recv())
            except EOFError:
                code = self._proc.exitcode if self._proc is not None else None
                raise RuntimeError(f"the replay's reader process ended early (exit code "
                                   f"{code})") from None
            if kind == "cycles":
                yield a
            elif kind == "end":
                self.problems, self.damaged = a, b
                return
            else:
                raise RuntimeError(f"the replay's reader process failed:\n{a}")

    def close(self) -> None:
        """Stop reading (a finished feed: free the process)."""
        if self._gen is not None:
            self._gen.close()
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        p, self._proc = self._proc, None
        if p is not None:
            p.join(timeout=1.0)
            if p.is_alive():
                p.terminate()
                p.join()
            p.close()


def _core_free() -> bool:
    """A second process pays only on a core nobody else is using: the last minute's
    load average (this process included) is below the number of cores (on a machine
    as busy as that, measured here, the pipe's hand-overs make two slower than one)."""
    try:
        return os.getloadavg()[0] < (os.cpu_count() or 1)
    except OSError:
        return False


class _State:
    __slots__ = ("problems", "damaged")

    def __init__(self):
        self.problems: list[str] = []
        self.damaged: str | None = None


def _child(conn, log) -> None:
    """The reader process: cycles down the pipe, then ("end", problems, damaged)."""
    state = _State()
    send, dumps = conn.send_bytes, pickle.dumps
    sys.setswitchinterval(_SWITCH_S)
    gc.freeze()          # the parent's objects: never walked (nor copied) by this GC
    try:
        for cycles in _produce(log, state):
            for i in range(0, len(cycles), _MAX_SEND):
                send(dumps(("cycles", cycles[i:i + _MAX_SEND], None), 5))
        send(dumps(("end", state.problems, state.damaged), 5))
    except (BrokenPipeError, KeyboardInterrupt):     # the parent stopped early / Ctrl-C
        pass
    except BaseException:                             # noqa: BLE001 - reported, not lost
        try:
            send(dumps(("error", traceback.format_exc(), None), 5))
        except OSError:
            pass
    finally:
        conn.close()


def _produce(log, state: _State):
    """Lists of cycles, one per chunk of the log (see the module docstring). A cycle's
    /rig/timing message follows its /rig/commands one (the same log time), possibly in
    the next chunk: the last cycle of a chunk waits for the next."""
    reader = log.reader()
    problems = reader.problems
    rx: list = []                  # the frames of the open cycle
    tail_bad = None                # a bad frame among them
    lsp = sent = None
    t0 = None
    carry = None                   # the last cycle of the previous chunk, waiting
    try:
        for b in reader.batches(TOPICS):
            rx_off, _, rx_msgs = b.get("/can/rx")
            sp_off, _, sp_msgs = b.get("/rig/setpoints")
            c_off, c_times, c_msgs = b.get("/rig/commands")
            tm_off, tm_times, tm_msgs = b.get("/rig/timing")
            found = b.problems
            before = len(problems) - len(found)   # problems of earlier records
            stop = None
            if tail_bad:
                _stop(state, problems[:before], tail_bad)
                if carry is not None:
                    yield [carry]
                return
            if before:
                stop = 0
            elif found:
                stop = bisect_left(c_off, found[0][0])
            out = [] if carry is None else [carry]
            await_ = carry                         # the cycle whose timing comes next
            carry = None
            ri = si = ti = 0
            n_rx, n_sp, n_tm = len(rx_off), len(sp_off), len(tm_off)
            for j, (co, t_ns, m) in enumerate(zip(c_off, c_times, c_msgs)):
                bad = None
                if ti < n_tm:                      # timing of the cycle before this one
                    e = bisect_left(tm_off, co, ti)
                    if e > ti and await_ is not None:
                        _timing(await_, tm_times, tm_msgs, ti, e)
                    ti = e
                if ri < n_rx:
                    e = bisect_left(rx_off, co, ri)
                    if e > ri and j != stop:
                        bad = _frames(rx, rx_msgs[ri:e])
                        ri = e
                if j == stop or bad:
                    _stop(state, problems[:before + sum(1 for o, _ in found if o <= co)], bad)
                    if out:
                        yield out
                    return
                if si < n_sp:
                    e = bisect_left(sp_off, co, si)
                    if e > si:
                        lsp = sp_msgs[e - 1]
                        si = e
                if t0 is None:
                    t0 = t_ns
                t = (t_ns - t0) / 1e9            # the loop's own formula (rig/loop.py)
                frames, rx = rx, []
                if lsp is not sent:              # a new /rig/setpoints message
                    sent = new = lsp
                else:
                    new = None
                # (m: a dict, the reader's promise)
                await_ = [t, frames, new, m.get("state"), tuple(map(m.get, COMMAND_KEYS)),
                          None, t_ns]
                out.append(await_)
            if ti < n_tm and await_ is not None:
                _timing(await_, tm_times, tm_msgs, ti, n_tm)
            if ri < n_rx:                         # frames after the last commands
                tail_bad = _frames(rx, rx_msgs[ri:])
            if si < n_sp:
                lsp = sp_msgs[-1]
            if out and n_tm and await_ is out[-1] and await_[5] is None:
                carry = out.pop()                 # its timing may be in the next chunk
            if out:
                yield out
        if carry is not None:
            yield [carry]
        state.problems = [str(p) for p in problems]
        if tail_bad:
            state.problems.append(tail_bad)
    finally:
        reader.close()


def _timing(cycle: list, times, msgs, a: int, b: int) -> None:
    """The /rig/timing message of ``cycle`` among ``msgs[a:b]`` (the one at its log time):
    (overruns, stall_us)."""
    t_ns = cycle[6]
    for k in range(a, b):
        if times[k] == t_ns:
            m = msgs[k]
            cycle[5] = (m.get("overruns") or 0, m.get("stall_us") or 0.0)
            return


def _stop(state: _State, problems, extra: str | None = None) -> None:
    """The feed ends on damage: ``problems`` met before it (and ``extra``), the last
    one the reason."""
    state.problems = [str(p) for p in problems]
    if extra:
        state.problems.append(extra)
    state.damaged = state.problems[-1]


def _frames(rx: list, msgs) -> str | None:
    """Append the /can/rx messages ``msgs`` to ``rx`` as Frame argument tuples; the
    first one that is not a CAN frame (rig.log.CAN_FIELDS) ends it with a line."""
    fromhex = bytes.fromhex
    try:
        rx.extend([(f["timestamp"], f["arbitration_id"], f["is_extended_id"], f["is_fd"],
                    f["dlc"], fromhex(f["data"])) for f in msgs])
        return None
    except (KeyError, TypeError, ValueError):
        for f in msgs:
            try:
                rx.append((f["timestamp"], f["arbitration_id"], f["is_extended_id"],
                           f["is_fd"], f["dlc"], fromhex(f["data"])))
            except (KeyError, TypeError, ValueError) as exc:
                return (f"/can/rx: a message is not a CAN frame ({type(exc).__name__}: "
                        f"{exc}): the frames after it are not used")
        return None
