"""The MCAP log: round trip, determinism, crash safety (writer or rig killed), NaN,
tolerant reading of truncated and damaged files.

No timing assertions: a test waits for the writer with tap.sync() or for the file's
footer, never for a fixed time.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from rig.errors import UserError
from rig.log import (CAN_FIELDS, LogProblem, LogReader, LogTap, read_attachments, read_log,
                     read_metadata)

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000

# The product's topics, with representative fields (the integrator defines the rest).
TOPICS = {
    "/can/rx": CAN_FIELDS,
    "/can/tx": CAN_FIELDS,
    "/rig/sensors": ("theta_mp", "theta_ms", "theta_d", "theta_l", "omega_p", "omega_s",
                     "T_in", "T_ds", "T_lm", "r_g", "nu"),
    "/rig/setpoints": ("r_g", "shift_rate", "omega_p", "T_load", "T_ms", "nu",
                       "clamp_mode:string"),
    "/rig/commands": ("T_mp", "T_ms", "T_d", "T_l", "en_mp:boolean", "en_ms:boolean",
                      "en_d:boolean", "en_l:boolean"),
    "/rig/controllers": ("ratio_i", "clamp_i", "speed_i"),
    "/rig/timing": ("cycle:integer", "lateness_us", "compute_us", "overruns:integer"),
    "/rig/events": ("kind:string", "text:string"),
    "/plant/truth": ("r_g", "nu", "x_p", "x_s", "F_p", "F_s", "S_0", "S_1", "Q_0", "phi_1",
                     "phi_2", "T_p", "T_s", "omega_p", "omega_s")
                    + tuple(f"q_{i}" for i in range(12)) + tuple(f"qd_{i}" for i in range(12)),
    "/sim/events": ("kind:string", "text:string"),
}


def values_for(topic, fields, k):
    """Deterministic, full-precision values of the right type for cycle k."""
    out = []
    for i, f in enumerate(fields):
        name, _, typ = (f if isinstance(f, str) else f"{f[0]}:{f[1]}").partition(":")
        typ = typ or "number"
        if typ == "number":
            out.append(math.sin(0.001 * k + i) * 10 ** (i % 7 - 3))
        elif typ == "integer":
            out.append(k * 7 + i)
        elif typ == "boolean":
            out.append((k + i) % 3 == 0)
        elif typ == "hex":
            out.append(bytes((k + j) & 0xFF for j in range(8)))
        else:
            out.append(f"{name} {k}: fault \"quoted\" \\ ünïcode" if topic.endswith("events")
                       else "open_loop")
    return tuple(out)


def expected(fields, vals):
    d = {}
    for f, v in zip(fields, vals):
        name, _, typ = (f if isinstance(f, str) else f"{f[0]}:{f[1]}").partition(":")
        d[name] = v.hex() if isinstance(v, bytes) else v
    return d


def write_run(path, cycles=1200, digits=17, blocking=True, chunk_s=0.5):
    tap = LogTap(path, digits=digits, blocking=blocking, chunk_s=chunk_s)
    chans = {t: tap.channel(t, f) for t, f in TOPICS.items()}
    tap.attach("rig.yaml", (ROOT / "configs/rig.yaml").read_text(), "application/yaml")
    tap.attach("empact.dbc", "VERSION \"\"\nBO_ 1 X: 8 Rig\n", "text/plain")
    tap.metadata("run", {"version": "0.1.0", "sequence": "smoke", "dt": 0.001})
    sent = []
    for k in range(cycles):
        t = k * MS
        for topic, ch in chans.items():
            if topic.endswith("events") and k % 100:
                continue
            v = values_for(topic, TOPICS[topic], k)
            ch.put(t, v)
            sent.append((topic, t, v))
        tap.tick()
    summary = tap.close()
    assert tap.problem is None
    return sent, summary


def test_round_trip_every_topic_field_value_time_and_attachment(tmp_path):
    path = tmp_path / "run.mcap"
    sent, summary = write_run(path)
    assert summary["messages"] == len(sent) and summary["dropped_by_tap"] == 0
    problems = []
    got = list(read_log(path, problems=problems))
    assert problems == []
    assert len(got) == len(sent)
    assert {g[0] for g in got} == set(TOPICS)
    # messages of one topic keep their order; compare topic by topic
    for topic in TOPICS:
        a = [(t, expected(TOPICS[topic], v)) for tp, t, v in sent if tp == topic]
        b = [(t, d) for tp, t, d in got if tp == topic]
        assert b == a, topic
    # attachments and metadata: a log alone carries its configuration
    att = read_attachments(path)
    assert att["rig.yaml"].text == (ROOT / "configs/rig.yaml").read_text()
    assert att["rig.yaml"].media_type == "application/yaml"
    assert att["empact.dbc"].text.startswith("VERSION")
    assert read_metadata(path) == {"run": {"version": "0.1.0", "sequence": "smoke",
                                           "dt": "0.001"}}
    # the mcap library reads it through its summary and indexes, CRCs valid
    with open(path, "rb") as fh:
        r = make_reader(fh, validate_crcs=True)
        s = r.get_summary()
        assert s.statistics.message_count == len(sent)
        assert {c.topic for c in s.channels.values()} == set(TOPICS)
        assert {c.message_encoding for c in s.channels.values()} == {"json"}
        assert {sc.encoding for sc in s.schemas.values()} == {"jsonschema"}
        assert len(s.chunk_indexes) >= 2                  # 1.2 s of log, 0.5 s chunks
        assert {ci.compression for ci in s.chunk_indexes} == {"zstd"}
        assert all(ci.message_index_offsets for ci in s.chunk_indexes)
        assert all(ci.message_end_time - ci.message_start_time < 600 * MS
                   for ci in s.chunk_indexes)
        n = sum(1 for _ in r.iter_messages())
        assert n == len(sent)
        assert {a.name for a in r.iter_attachments()} == {"rig.yaml", "empact.dbc"}
    with open(path, "rb") as fh:           # as a stream, every CRC (chunks, data section)
        kinds = {type(rec).__name__ for rec in StreamReader(fh, validate_crcs=True).records}
    assert {"Footer", "DataEnd", "MessageIndex", "Statistics", "SummaryOffset"} <= kinds
    # the schema names every field, the CAN schema is shared by rx and tx
    lr = LogReader(path)
    list(lr.messages(topics=["/rig/timing"]))
    assert lr.complete and lr.channels["/can/rx"] == [f[0] for f in CAN_FIELDS]
    assert lr.channels["/plant/truth"][:3] == ["r_g", "nu", "x_p"]
    can_schemas = {lr._chan[i].schema_id for i in lr._chan
                   if lr._chan[i].topic.startswith("/can/")}
    assert len(can_schemas) == 1


def test_default_digits_are_close_and_non_blocking_mode_loses_nothing(tmp_path):
    path = tmp_path / "rt.mcap"
    sent, _ = write_run(path, cycles=300, digits=14, blocking=False)
    got = list(read_log(path, topics=["/plant/truth"], problems=[]))
    want = [v for tp, t, v in sent if tp == "/plant/truth"]
    assert len(got) == len(want) == 300
    for (_, _, d), v in zip(got, want):
        assert list(d.values()) == pytest.approx(list(v), rel=1e-13, abs=1e-300)


def _raw_messages(path):
    with open(path, "rb") as fh:
        return [(m.channel_id, m.log_time, m.data) for m in StreamReader(fh).records
                if isinstance(m, Message)]


def test_two_identical_runs_log_identical_messages(tmp_path):
    write_run(tmp_path / "a.mcap", cycles=700, digits=14)
    write_run(tmp_path / "b.mcap", cycles=700, digits=14)
    a, b = _raw_messages(tmp_path / "a.mcap"), _raw_messages(tmp_path / "b.mcap")
    assert len(a) == 700 * 8 + 14 and a == b


def test_nan_inf_none_and_bad_values_give_valid_json(tmp_path):
    path = tmp_path / "nan.mcap"
    with LogTap(path) as tap:
        ch = tap.channel("/rig/sensors", ("a", "b", "n:integer", "ok:boolean", "s:string",
                                          "h:hex"))
        ch2 = tap.channel("/plant/truth", ("x", "y"))
        ch.put(0, (math.nan, math.inf, 3, True, "x", b"\x01"))
        ch.put(1, (-math.inf, 1.5, math.nan, None, None, "ab"))
        ch.put(2, ("oops", 2.5, "7", 2, 5, 17))          # wrong types: null, counted
        ch.put(3, (1.0,))                                # wrong arity: nulls, counted
        ch2.put(4, (math.nan, 1e308 * 10))
        ch2.put(5, [1.0, 2.0])                           # a list works too
        ch2.put(6, (True, 2))                            # bool and int into numbers
        ch.put(7, (1.0, 2.0, 3, False, "lone \udc80 surrogate", b""))
        ch2.put(-8, (1.0, 2.0))                          # a negative time is clamped to 0
        ch2.put(None, (1.0, 2.0))                        # no time at all: dropped, counted
    summary = tap.summary
    assert summary["messages"] == 9 and summary["bad_values"] > 0
    assert summary["dropped"] == 1
    got = [d for _, _, d in read_log(path)]
    assert got[0] == {"a": None, "b": None, "n": 3, "ok": True, "s": "x", "h": "01"}
    assert got[1] == {"a": None, "b": 1.5, "n": None, "ok": None, "s": None, "h": "ab"}
    assert got[2]["a"] is None and got[2]["b"] == 2.5 and got[2]["h"] is None
    assert got[3] == {"a": 1.0, "b": None, "n": None, "ok": None, "s": None, "h": None}
    assert got[4] == {"x": None, "y": None}
    assert got[5] == {"x": 1.0, "y": 2.0}
    assert got[6] == {"x": 1, "y": 2}
    assert got[7]["s"] == "lone \udc80 surrogate" and got[7]["h"] == ""
    assert got[8] == {"x": 1.0, "y": 2.0}


def _wait_file_complete(path, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and path.stat().st_size > 16:
            with open(path, "rb") as fh:
                fh.seek(-8, os.SEEK_END)
                if fh.read(8) == b"\x89MCAP0\r\n":
                    return True
        time.sleep(0.05)
    return False


def test_writer_killed_loses_at_most_the_open_chunk_and_reads_as_a_stream(tmp_path):
    path = tmp_path / "killed.mcap"
    tap = LogTap(path, chunk_s=0.5)
    ch = tap.channel("/rig/timing", ("cycle:integer", "lateness_us", "compute_us",
                                     "overruns:integer"))
    for k in range(3000):
        ch.put(k * MS, (k, 1.5, 40.0, 0))
        tap.tick()
    assert tap.sync()                     # 3 s of log: in the file, chunks closed
    for k in range(3000, 3400):           # 0.4 s more: handed over, chunk still open
        ch.put(k * MS, (k, 1.5, 40.0, 0))
        tap.tick()
    tap.flush()
    os.kill(tap.writer_pid, signal.SIGKILL)
    tap._proc.wait(30)
    # the rig side carries on without an exception and learns what happened
    for k in range(3400, 3500):
        ch.put(k * MS, (k, 1.5, 40.0, 0))
        tap.tick()
    tap.close()
    assert tap.problem and "writer" in tap.problem
    problems = []
    got = [d["cycle"] for _, _, d in read_log(path, problems=problems)]
    assert got == list(range(len(got)))              # a prefix, no gap
    assert 3000 <= len(got) <= 3400                  # lost: at most the last 0.4 s
    assert len(problems) == 1 and isinstance(problems[0], LogProblem)
    line = str(problems[0])
    assert line.startswith(f"{path}: offset ") and "truncated" in line and "\n" not in line
    # mcap's own stream reader reads the same messages up to the cut
    n = 0
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                n += isinstance(rec, Message)
        except McapError:
            pass
    assert n == len(got)
    # strict mode: the same problem as one UserError line, after the messages
    with pytest.raises(UserError, match="truncated"):
        for _ in read_log(path, strict=True):
            pass


RIG_SCRIPT = r"""
import os, signal, sys
from rig.log import LogTap
tap = LogTap(sys.argv[1])
ch = tap.channel("/rig/timing", ("cycle:integer", "lateness_us"))
tap.attach("seq.yaml", "steps: []\n", "application/yaml")
for k in range(5000):
    ch.put(k * 1000000, (k, 0.25))
    tap.tick()
tap.flush()                       # handed over; the writer may still be working
print(tap.writer_pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_rig_killed_writer_finishes_the_file(tmp_path):
    path = tmp_path / "orphan.mcap"
    p = subprocess.run([sys.executable, "-c", RIG_SCRIPT, str(path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert _wait_file_complete(path), "the writer did not write its footer"
    problems = []
    got = [d["cycle"] for _, _, d in read_log(path, problems=problems)]
    assert problems == [] and got == list(range(5000))
    assert read_attachments(path)["seq.yaml"].text == "steps: []\n"
    with open(path, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == 5000


def test_ctrl_c_does_not_stop_the_writer(tmp_path):
    path = tmp_path / "sigint.mcap"
    tap = LogTap(path)
    ch = tap.channel("/rig/events", ("kind:string", "text:string"))
    ch.put(0, ("state", "start"))
    assert tap.sync()
    os.kill(tap.writer_pid, signal.SIGINT)        # what Ctrl-C at a terminal would send
    ch.put(MS, ("fault", "fault: stop requested"))
    summary = tap.close()
    assert tap.problem is None and summary["messages"] == 2
    assert [d["text"] for _, _, d in read_log(path)] == ["start", "fault: stop requested"]


def test_truncated_anywhere_reads_a_prefix_with_one_line(tmp_path):
    path = tmp_path / "full.mcap"
    write_run(path, cycles=1500, digits=14)
    data = path.read_bytes()
    full = [(t, tp) for tp, t, _ in read_log(path)]
    cut = tmp_path / "cut.mcap"
    for frac in (0.02, 0.13, 0.37, 0.5, 0.71, 0.93, 0.999):
        at = int(len(data) * frac)
        cut.write_bytes(data[:at])
        problems = []
        got = [(t, tp) for tp, t, _ in read_log(cut, problems=problems)]
        assert got == full[:len(got)]
        assert len(problems) == 1 and "truncated" in str(problems[0])
        assert problems[0].offset <= at
    cut.write_bytes(data[:5])
    with pytest.raises(UserError, match="not an MCAP file"):
        list(read_log(cut))


def test_damaged_chunk_is_skipped_and_reported(tmp_path):
    path = tmp_path / "dmg.mcap"
    write_run(path, cycles=1600, digits=14)
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 3
    c = chunks[1]
    data = bytearray(path.read_bytes())
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid:mid + 64] = bytes(64)
    path.write_bytes(bytes(data))
    problems = []
    got = list(read_log(path, problems=problems))
    assert any(f"offset {c.chunk_start_offset}: damaged chunk" in str(p) for p in problems)
    times = {t for _, t, _ in got}
    assert not any(c.message_start_time <= t <= c.message_end_time for t in times)
    assert min(times) == 0 and max(times) == 1599 * MS     # chunks after it still read
    with pytest.warns(LogProblem):
        list(read_log(path))


def test_refusals_are_one_line(tmp_path):
    with pytest.raises(UserError, match="cannot write log"):
        LogTap(tmp_path)                                   # a directory
    with pytest.raises(UserError, match="cannot open log"):
        list(read_log(tmp_path / "missing.mcap"))
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(UserError, match="empty file"):
        list(read_log(tmp_path / "e.mcap"))
    with LogTap(tmp_path / "f.mcap") as tap:
        with pytest.raises(ValueError, match="declared twice"):
            tap.channel("/x", ("a", "a"))
        with pytest.raises(ValueError, match="type must be one of"):
            tap.channel("/x", ("a:float",))
        ch = tap.channel("/x", ("a",))
        assert tap.channel("/x", ("a",)) is ch
        with pytest.raises(ValueError, match="other fields"):
            tap.channel("/x", ("b",))
        tap.put("/x", 5, (1.0,))                           # by topic name
    assert list(read_log(tmp_path / "f.mcap")) == [("/x", 5, {"a": 1})]


def test_json_schema_of_can_frames(tmp_path):
    path = tmp_path / "can.mcap"
    with LogTap(path) as tap:
        tap.channel("/can/rx", CAN_FIELDS).put(7, (1.25, 0x18FF50E5, True, True, 12,
                                                   bytearray(range(12))))
    with open(path, "rb") as fh:
        s = make_reader(fh).get_summary()
    schema = json.loads(next(iter(s.schemas.values())).data)
    assert list(schema["properties"]) == ["timestamp", "arbitration_id", "is_extended_id",
                                          "is_fd", "dlc", "data"]
    assert schema["properties"]["data"]["type"] == "string"
    assert schema["properties"]["is_fd"]["type"] == "boolean"
    assert list(read_log(path)) == [("/can/rx", 7, {
        "timestamp": 1.25, "arbitration_id": 0x18FF50E5, "is_extended_id": True,
        "is_fd": True, "dlc": 12, "data": "000102030405060708090a0b"})]


def test_an_idle_open_chunk_reaches_the_disk_by_wall_time(tmp_path):
    """Real time: 1 ms of log never fills a chunk; the wall-time rule writes it anyway,
    so a SIGKILL then loses nothing older than about chunk_s."""
    path = tmp_path / "idle.mcap"
    tap = LogTap(path, chunk_s=0.2)
    ch = tap.channel("/rig/timing", ("cycle:integer",))
    for k in range(10):
        ch.put(k * 100_000, (k,))
    tap.flush()
    n, end = 0, time.monotonic() + 30
    while n < 10 and time.monotonic() < end:
        time.sleep(0.05)
        n = len(list(read_log(path, problems=[])))
    os.kill(tap.writer_pid, signal.SIGKILL)
    tap._proc.wait(30)
    tap.close()
    assert n == 10
    assert [d["cycle"] for _, _, d in read_log(path, problems=[])] == list(range(10))


class _Alarm:
    """Fail instead of hanging if the loop side ever blocks."""

    def __enter__(self):
        def boom(*a):
            raise TimeoutError("the tap blocked the loop")
        self.old = signal.signal(signal.SIGALRM, boom)
        signal.alarm(60)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


def test_real_time_mode_never_blocks_on_a_stuck_writer(tmp_path):
    path = tmp_path / "stuck.mcap"
    tap = LogTap(path, blocking=False, max_pending_bytes=2 << 20)
    ch = tap.channel("/plant/truth", tuple(f"x{i}" for i in range(40)))
    vals = [tuple(k + i / 7 for i in range(40)) for k in range(40_000)]
    os.kill(tap.writer_pid, signal.SIGSTOP)
    try:
        with _Alarm():
            for k, v in enumerate(vals):            # ~16 MB of pickles: pipe is 1 MiB
                ch.put(k * MS, v)
                tap.tick()
        assert tap.dropped > 0                     # beyond 2 MiB waiting: dropped, counted
    finally:
        os.kill(tap.writer_pid, signal.SIGCONT)
    summary = tap.close()
    assert summary["dropped_by_tap"] == tap.dropped
    got = [t for _, t, _ in read_log(path, problems=[])]
    assert len(got) == 40_000 - tap.dropped and got == sorted(got)


def test_topic_subsets_read_through_the_indexes_equal_the_full_walk(tmp_path):
    # reading some topics jumps to them through each chunk's message indexes: the same
    # messages in the same order as a walk over every record, also on a log cut anywhere,
    # between two index records included (the cut chunk's indexes are then not trusted)
    path = tmp_path / "full.mcap"
    write_run(path, cycles=1500, digits=14)
    data = path.read_bytes()
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    c = chunks[1]
    ends = sorted(c.message_index_offsets.values())
    cuts = [int(len(data) * f) for f in (0.3, 0.6, 0.9)] + [ends[1], ends[-1]]
    subsets = (["/can/rx", "/rig/commands"], ["/rig/events"], ["/sim/events", "/can/tx"])
    cut = tmp_path / "cut.mcap"
    for at in [len(data)] + cuts:
        cut.write_bytes(data[:at])
        every = list(read_log(cut, problems=[]))
        for topics in subsets:
            problems = []
            got = list(read_log(cut, topics=topics, problems=problems))
            assert got == [m for m in every if m[0] in topics] and got
            assert len(problems) == (at != len(data))


def test_batches_decode_a_chunk_at_once_and_place_a_bad_payload_where_it_was(tmp_path):
    # Batch: a chunk's messages of each topic decoded in one go; a payload that is not a
    # JSON object is left out with a problem at its place: messages() reports it after
    # the messages before it and before those after it, from the indexes or a walk
    from rig.log.mcapfile import McapFile
    path = tmp_path / "bad.mcap"
    f = McapFile(path)
    sid = f.add_schema("x", b'{"type": "object"}')
    f.add_channel(1, "/a", sid)
    f.add_channel(2, "/b", sid)
    sent = []
    for k in range(40):
        for cid, topic in ((1, "/a"), (2, "/b")):
            bad = topic == "/a" and k == 25
            f.add_message(cid, k * MS, b'{"k": 1' if bad else b'{"k": %d}' % k)
            if not bad:
                sent.append((topic, k * MS, {"k": k}))
        if k in (9, 19):
            f.close_chunk()
    f.finish()
    for topics in (None, ["/a", "/b"], ["/a"]):
        want = [m for m in sent if topics is None or m[0] in topics]
        r = LogReader(path)
        got, seen = [], []
        for m in r.messages(topics):
            got.append(m)
            seen.append(len(r.problems))
        assert got == want
        assert len(r.problems) == 1 and "/a: message at log time 25000000" in str(r.problems[0])
        first_after = next(i for i, m in enumerate(got) if m[1] >= 25 * MS)
        assert seen == [0] * first_after + [1] * (len(got) - first_after)
        r = LogReader(path)
        batches = list(r.batches(topics))
        assert len(batches) == 3 and len(r.problems) == 1
        by_topic = [(t, ts, m) for b in batches for t, (_, times, msgs) in b.topics.items()
                    for ts, m in zip(times, msgs)]
        assert sorted(by_topic, key=lambda m: (m[1], m[0])) == want
        (at, p), = batches[2].problems
        offs = batches[2].get("/a")[0]
        assert str(p) == str(r.problems[0]) and offs[4] < at < offs[5]   # /a k = 24, 26
