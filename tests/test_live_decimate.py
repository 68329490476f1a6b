"""The live view's decimation (rig/log/decimate.py) against its definition, message by
message: the first message of every window of 1/rate s of log time and every state
change as they are, and per window the extremes of every number over all its messages,
however the stream is cut into batches."""
from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st

from rig.log.decimate import ChannelDecimator, decimated, minmax_fields
from rig.log.schema import CAN_SCHEMA_NAME, Field

FIELDS = (Field("x", "number"), Field("n", "integer"), Field("state", "string"),
          Field("on", "boolean"), Field("y", "number"))
NUM = (0, 1, 4)
STATE = (2, 3)


def reference(rows, rate_hz):
    """The definition (the module docstring), one message at a time."""
    period = round(1e9 / rate_hz)
    out, win, w_open, last_state = [], [], None, None
    for t, v in rows:
        w = t // period
        state = tuple(v[i] for i in STATE)
        if w != w_open:
            if win:
                out.append(("minmax", win[-1][0], extremes(win)))
            win, w_open = [], w
            out.append(("sample", t, v))
        elif state != last_state:
            out.append(("sample", t, v))
        last_state = state
        win.append((t, v))
    if win:
        out.append(("minmax", win[-1][0], extremes(win)))
    return out


def extremes(win):
    vals = []
    for i in NUM:
        xs = [float(v[i]) for _, v in win
              if v[i] is not None and math.isfinite(float(v[i]))]
        vals += [min(xs) if xs else None, max(xs) if xs else None]
    return tuple(vals) + (len(win),)


def run(rows, rate_hz, cuts):
    dec = ChannelDecimator(FIELDS, rate_hz)
    out, k = [], 0
    for c in sorted(set(cuts)) + [len(rows)]:
        out += dec.add([(7, t, v) for t, v in rows[k:c]])
        k = max(k, c)
    return out + dec.flush()


def same(a, b) -> bool:
    """Outputs equal, NaN (the decimator's 'no finite value') taken as None."""
    def norm(x):
        kind, t, v = x
        return kind, t, tuple(None if isinstance(y, float) and math.isnan(y) else y for y in v)
    return [norm(x) for x in a] == [norm(x) for x in b]


number = st.one_of(st.floats(-1e6, 1e6), st.just(math.nan), st.just(math.inf), st.none())
rows_st = st.lists(st.tuples(st.integers(0, 5_000_000), number, st.integers(-10, 10),
                             st.sampled_from(["IDLE", "RUNNING", "SAFE"]), st.booleans(),
                             number), max_size=300)


@settings(deadline=None, max_examples=150)
@given(rows_st, st.sampled_from([50.0, 1000.0, 333.0, 7.0]),
       st.lists(st.integers(0, 300), max_size=6))
def test_decimation_matches_its_definition_however_batched(raw, rate, cuts):
    ts = sorted(r[0] for r in raw)
    rows = [(t, r[1:]) for t, r in zip(ts, raw)]
    assert same(run(rows, rate, cuts), reference(rows, rate))


def test_a_one_sample_spike_is_in_its_windows_max_and_the_rate_is_the_windows():
    """1 kHz for 1 s with a 1 ms spike: 50 samples (the windows' first messages), 50
    minmax messages, the spike's value the max of its window only."""
    rows = [(k * 1_000_000, (10.0 if k == 437 else 1.0, k, "RUNNING", True, -k * 0.5))
            for k in range(1000)]
    out = run(rows, 50.0, [123, 600])
    samples = [o for o in out if o[0] == "sample"]
    mm = [o for o in out if o[0] == "minmax"]
    assert [t for _, t, _ in samples] == [k * 20_000_000 for k in range(50)]
    assert len(mm) == 50 and all(v[-1] == 20 for _, _, v in mm)
    spiked = [v for _, t, v in mm if v[1] == 10.0]
    assert len(spiked) == 1 and spiked[0][0] == 1.0
    assert mm[21][2][1] == 10.0 and mm[21][1] == 439_000_000     # window 420..439 ms
    assert all(v[1] == 1.0 for i, (_, _, v) in enumerate(mm) if i != 21)


def test_a_state_change_inside_a_window_is_sent_at_once():
    rows = [(k * 1_000_000, (0.0, 0, "RUNNING" if k < 33 else "STOPPING", True, 0.0))
            for k in range(60)]
    samples = [t for kind, t, _ in run(rows, 50.0, []) if kind == "sample"]
    assert samples == [0, 20_000_000, 33_000_000, 40_000_000]


def test_event_and_can_channels_are_not_decimated():
    assert not decimated("/rig/events", "rig.events") and not decimated("/sim/events", "x")
    assert not decimated("/can/rx", CAN_SCHEMA_NAME)
    assert decimated("/rig/sensors", "rig.sensors")
    dec = ChannelDecimator(FIELDS, 50.0, every=True)
    items = [(3, k, (0.0, 0, "a", False, 0.0)) for k in range(100)]
    assert [t for _, t, _ in dec.add(items)] == list(range(100)) and dec.flush() == []


def test_minmax_fields_name_every_number_and_integer():
    names = [f.name for f in minmax_fields(FIELDS)]
    assert names == ["x_min", "x_max", "n_min", "n_max", "y_min", "y_max", "samples"]
