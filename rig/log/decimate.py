"""Decimation of a channel for the live view: fewer messages, no spike lost.

A 1 kHz channel is served at ``rate`` messages per second of log time. Log time is cut
into windows of 1/rate s (window k holds the messages with k <= t * rate < k + 1, t the
log time, so the cut does not depend on the wall clock, the batching or the client):

- the first message of each window is served as it is (the log's message: same fields,
  same log time);
- so is every message whose text or boolean fields (a state, an enable, a mode) differ
  from the message before it: a state change is never decimated away;
- when the window is over (the next window's first message has come, or the stream
  ends), one ``<topic>/minmax`` message with ``<f>_min`` and ``<f>_max`` of every number
  and integer field ``f`` over all the window's messages and ``samples``, their count,
  at the log time of the window's last message. A value that is not finite is left out
  of the extremes (null when the window has no finite one).

Event channels (``*/events``) and the raw CAN frames are not decimated: every message.

The work is done per batch with numpy (window starts from the log times, the extremes of
every window of the batch in one reduceat), about 1 us per message on this project's
machines, in the live view's own process.
"""
from __future__ import annotations

from operator import itemgetter

import numpy as np

from rig.log.schema import CAN_SCHEMA_NAME, Field

__all__ = ["ChannelDecimator", "minmax_fields", "decimated", "MINMAX_SUFFIX"]

MINMAX_SUFFIX = "/minmax"
_NUMERIC = ("number", "integer")
_STATE = ("string", "boolean", "hex")


def decimated(topic: str, schema_name: str) -> bool:
    """Whether a channel is decimated (not an event channel, not raw CAN frames)."""
    return not topic.endswith("/events") and schema_name != CAN_SCHEMA_NAME


def minmax_fields(fields: tuple[Field, ...]) -> tuple[Field, ...]:
    """The ``<topic>/minmax`` fields of a channel: f_min, f_max per numeric field, samples."""
    out = []
    for f in fields:
        if f.type in _NUMERIC:
            unit = f" ({f.description})" if f.description else ""
            out.append(Field(f"{f.name}_min", "number", f"least {f.name} in the window{unit}"))
            out.append(Field(f"{f.name}_max", "number", f"greatest {f.name} in the window{unit}"))
    out.append(Field("samples", "integer", "messages of the channel in the window"))
    return tuple(out)


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


class ChannelDecimator:
    """``add(items)`` takes a batch of (channel id, log_time_ns, values) in log-time order
    and returns what to serve, in log-time order: ("sample", t, values) and ("minmax", t,
    minmax_values); ``flush()`` returns the open window's minmax. ``every=True``: every
    item is a sample (no windows)."""

    def __init__(self, fields: tuple[Field, ...], rate_hz: float, every: bool = False):
        self.every = every
        self.period_ns = max(1, round(1e9 / rate_hz))
        num = [i for i, f in enumerate(fields) if f.type in _NUMERIC]
        state = [i for i, f in enumerate(fields) if f.type in _STATE]
        self.n_fields = len(fields)
        self.n_numeric = k = len(num)
        self._all_numeric = num == list(range(len(fields)))
        self._num = (itemgetter(*num) if k > 1 else
                     (lambda v, _i=num[0]: (v[_i],)) if k else None)
        self._state = (itemgetter(*state) if len(state) > 1 else
                       (lambda v, _i=state[0]: v[_i]) if state else None)
        # the open window: index, extremes and count so far, last log time, last state
        self._w: int | None = None
        self._lo = self._hi = None
        self._n = 0
        self._last_t = 0
        self._last_state = None

    def add(self, items) -> list:
        if self.every:
            return [("sample", t, v) for _, t, v in items]
        n = len(items)
        if not n:
            return []
        ts = [it[1] for it in items]
        w = np.array(ts, dtype=np.int64) // self.period_ns
        starts = (np.flatnonzero(w[1:] != w[:-1]) + 1).tolist()
        seg = [0] + starts                       # segments of the batch, one window each
        ends = starts + [n]
        lo = hi = None
        if self.n_numeric:
            a = self._numbers(items)
            a[~np.isfinite(a)] = np.nan          # inf is no extreme the log can show
            lo = np.fmin.reduceat(a, seg, axis=0)    # fmin/fmax skip NaN
            hi = np.fmax.reduceat(a, seg, axis=0)
        changes = self._changes(items)
        out = []
        ci = 0
        for j, (s, e) in enumerate(zip(seg, ends)):
            wj = int(w[s])
            if wj != self._w:                    # a new window: close the open one
                if self._n:
                    out.append(self._close())
                self._w = wj
                out.append(("sample", ts[s], items[s][2]))
                first = s + 1
            else:
                first = s
            while ci < len(changes) and changes[ci] < first:
                ci += 1
            while ci < len(changes) and changes[ci] < e:
                i = changes[ci]
                out.append(("sample", ts[i], items[i][2]))
                ci += 1
            if lo is not None:
                if self._n:
                    self._lo = np.fmin(self._lo, lo[j])
                    self._hi = np.fmax(self._hi, hi[j])
                else:
                    self._lo, self._hi = lo[j], hi[j]
            self._n += e - s
            self._last_t = ts[e - 1]
        return out

    def _numbers(self, items) -> np.ndarray:
        n, k = len(items), self.n_numeric
        try:
            if self._all_numeric:
                a = np.array([it[2] for it in items], dtype=float)
            else:
                get = self._num
                a = np.array([get(it[2]) for it in items], dtype=float)
            if a.shape == (n, k):
                return a
        except (TypeError, ValueError, IndexError):
            pass
        rows = []                                # a value that is not a number: row by row
        for it in items:
            v = it[2]
            try:
                rows.append([_num(x) for x in self._num(v)])
            except (TypeError, IndexError):      # a row of the wrong shape
                rows.append([float("nan")] * k)
        return np.array(rows, dtype=float).reshape(n, k)

    def _changes(self, items) -> list[int]:
        """Indices of the items whose state fields differ from the item before."""
        get = self._state
        if get is None:
            return []
        try:
            st = [get(it[2]) for it in items]
        except (TypeError, IndexError):
            return []
        prev = self._last_state
        out = [i for i, s in enumerate(st) if s != (st[i - 1] if i else prev)]
        self._last_state = st[-1]
        if prev is None and out and out[0] == 0:
            out = out[1:]                         # the very first item: not a change
        return out

    def flush(self) -> list:
        return [self._close()] if self._n else []

    def _close(self):
        n = self._n
        vals: list = [None] * (2 * self.n_numeric)
        if self.n_numeric:
            vals[0::2] = self._lo.tolist()
            vals[1::2] = self._hi.tolist()
        vals.append(n)
        self._n = 0
        self._lo = self._hi = None
        return ("minmax", self._last_t, tuple(vals))
