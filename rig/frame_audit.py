"""Frames sent against frames received, across two processes (rig bench loop, tests).

The device layer's alive counters cannot tell how many frames went missing (a counter
of 4 bits hides a gap of 16) nor why (dropped on the way, or never put on the bus). The
simulator's echo record (``rig sim --report``: every own frame the bus handed back, with
its kernel receive stamp) says exactly what reached the bus; on udp_multicast the kernel
stamps a datagram once, so the same frame carries the same stamp in the rig's log
(/can/rx, written to 0.1 ms). Each frame the rig received is matched to the sent one by
ID, stamp and data; over the rig's run (its first to its last received frame of that
ID) sent - received is the frames lost on the way. Counter jumps in the sent record
itself are frames whose counter was used but that never reached the bus (send refused).

A frame that is late because the sender's loop missed cycles is not lost: frames go by
the sender's cycle count, so it is sent on the next cycle, with the next counter.
"""
from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import defaultdict

__all__ = ["sent_vs_received", "gaps_over"]

STAMP_TOL_S = 6e-5      # s: the log's 0.1 ms rounding of a stamp, and a little


def sent_vs_received(sent, received, db, loop_start: float | None = None) -> dict:
    """``sent``: (ids, stamps, data rows of 8 bytes) in send order (the echo record);
    ``received``: [(id, stamp, data bytes)] in receive order (the rig's /can/rx);
    ``db``: rig.can.dbc.Database (names, alive counters); ``loop_start``: the stamp at
    which the receiver's loop took its first frames (what queued before is its start-up
    backlog). Returns totals and per frame: sent (in the rig's window), received, lost
    (= sent - received), of them lost_before_loop (sent before ``loop_start``: dropped
    while the receiver was still getting ready), unmatched (received frames with no sent
    one: must be 0, else the comparison is void), not_sent (counter values the sender
    used without a frame reaching the bus)."""
    ids, stamps, data = sent
    by_id: dict[int, list] = defaultdict(list)
    for i, t, d in zip(ids, stamps, data):
        by_id[int(i)].append((float(t), bytes(d)))
    rx: dict[int, list] = defaultdict(list)
    for i, t, d in received:
        rx[int(i)].append((float(t), bytes(d)))
    frames = {}
    for fid in sorted(set(by_id) | set(rx)):
        codec = db.by_id.get(fid)
        name = codec.name if codec is not None else hex(fid)
        s = by_id.get(fid, [])
        r = rx.get(fid, [])
        frames[name] = _one(s, r, codec, loop_start)
    tot = {k: sum(f[k] for f in frames.values())
           for k in ("sent", "received", "lost", "lost_before_loop", "unmatched", "not_sent")}
    return {**tot, "by_frame": frames}


def _one(s: list, r: list, codec, loop_start: float | None) -> dict:
    n = codec.length if codec is not None else None
    s_t = [t for t, _ in s]
    first = last = None
    prev = -1
    unmatched = before = 0
    for t, d in r:
        lo = max(bisect_left(s_t, t - STAMP_TOL_S), prev + 1)
        hi = bisect_right(s_t, t + STAMP_TOL_S)
        k = next((j for j in range(lo, hi) if s[j][1][:len(d)] == d), None)
        if k is None:
            unmatched += 1
            continue
        if first is None:
            first = k
        elif loop_start is not None:   # the ones skipped since the previous match
            before += sum(1 for j in range(prev + 1, k) if s_t[j] < loop_start)
        last = prev = k
    sent = 0 if first is None else last - first + 1
    received = len(r) - unmatched
    not_sent = 0
    if codec is not None and sent:
        c_prev = None
        for _, d in s[first:last + 1]:
            c = codec.check(d[:n])
            if c >= 0 and c_prev is not None:
                not_sent += (c - c_prev - 1) & 15
            c_prev = c if c >= 0 else None
    return {"sent": sent, "received": received, "lost": sent - received,
            "lost_before_loop": before, "unmatched": unmatched, "not_sent": not_sent}


def gaps_over(times_by_frame: dict[str, list[float]], limits_s: dict[str, float]) -> dict:
    """Per frame name, how often the time between two consecutive frames exceeded its
    limit [s] (0 or missing: not judged), and the longest gap [ms]."""
    out = {}
    for name, ts in times_by_frame.items():
        limit = limits_s.get(name) or 0.0
        if not limit or len(ts) < 2:
            continue
        over, longest = 0, 0.0
        for a, b in zip(ts, ts[1:]):
            g = b - a
            if g > limit + 1e-9:
                over += 1
            if g > longest:
                longest = g
        out[name] = {"over": over, "limit_ms": round(limit * 1e3, 3),
                     "max_gap_ms": round(longest * 1e3, 1)}
    return out
