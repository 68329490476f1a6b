"""Bad logs for `rig replay`, `rig export`, `rig plot`: truncated, flipped,
foreign (another tool's MCAP, other encodings), frames that are no frames, a channel
missing. The reader and the replay log only ever refuse with one UserError line or
report problems one line each; the CLI never shows a traceback. Hypothesis fuzzes the
file bytes."""
import json
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from mcap.writer import Writer

from rig.cli import main
from rig.errors import ConfigError, UserError
from rig.log import CAN_FIELDS, read_log
from rig.log.mcapfile import McapFile
from rig.log.schema import json_schema, parse_fields
from rig.replay import ReplayLog

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000
FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
FRAME = {"timestamp": 0.001, "arbitration_id": 0x110, "is_extended_id": False,
         "is_fd": False, "dlc": 8, "data": "0011223344556677"}


def rig_log(path: Path, cycles: int = 300, frames=None, dt: str = "0.001") -> Path:
    """A log as rig run writes it (our writer, the run's files attached), small."""
    f = McapFile(path, chunk_bytes=4096)
    can_schema = f.add_schema("rig.CanFrame", json_schema("can", parse_fields(CAN_FIELDS)))
    sen_schema = f.add_schema("rig.Sensors", json.dumps(
        {"type": "object", "properties": {"omega_p": {}, "r_g": {}}}).encode())
    f.add_channel(1, "/can/rx", can_schema)
    f.add_channel(2, "/can/tx", can_schema)
    f.add_channel(3, "/rig/sensors", sen_schema)
    for name, rel in (("rig.yaml", "configs/rig.yaml"), ("controllers.yaml", "configs/controllers.yaml"),
                      ("plant.yaml", "configs/plant/empact.yaml"),
                      ("sequence.yaml", "configs/sequences/smoke.yaml"),
                      ("empact.dbc", "configs/empact.dbc")):
        f.add_attachment(name, "text/plain", (ROOT / rel).read_bytes())
    f.add_metadata("run", {"dt": dt, "sequence": "smoke"})
    frames = frames if frames is not None else [FRAME]
    for k in range(cycles):
        t = k * MS
        for fr in frames:
            f.add_message(1, t, json.dumps(fr).encode())
            f.add_message(2, t, json.dumps(fr).encode())
        f.add_message(3, t, json.dumps({"omega_p": k * 0.1, "r_g": 0.5}).encode())
        if k % 50 == 49:
            f.close_chunk()
    f.finish()
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> bytes:
    return rig_log(tmp_path_factory.mktemp("log") / "good.mcap").read_bytes()


def read_all(path: Path, problems: list | None = None) -> list:
    """Everything a consumer reads; only UserError may come out; problems one line
    (appended to ``problems`` when given)."""
    problems = [] if problems is None else problems
    got = [(tp, t) for tp, t, _ in read_log(path, problems=problems)]
    for p in problems:
        assert "\n" not in str(p) and str(p).startswith(str(path))
    log = ReplayLog(path)
    r = log.reader()
    for b in r.batches(["/can/rx", "/rig/sensors"]):
        pass
    for name in ("rig", "gains", "params", "dt"):
        try:
            getattr(log, name)
        except (UserError, ConfigError) as exc:
            assert "\n" not in str(exc)
    log.sequence()
    return got


@FUZZ
@given(st.data())
def test_truncated_anywhere_reads_a_prefix(tmp_path, good, data):
    full = [(tp, t) for tp, t, _ in read_log_bytes(tmp_path, good)]
    cut = data.draw(st.one_of(st.integers(0, 700), st.integers(0, len(good))))
    path = tmp_path / "cut.mcap"
    path.write_bytes(good[:cut])
    try:
        got = read_all(path)
    except UserError as exc:
        assert cut < 8 and str(exc).startswith(f"{path}: offset 0: ")
        return
    assert got == full[:len(got)]


def read_log_bytes(tmp_path, data: bytes):
    path = tmp_path / "full.mcap"
    path.write_bytes(data)
    return list(read_log(path, problems=[]))


@FUZZ
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=8),
       st.booleans())
def test_damaged_bytes_never_raise_more_than_a_user_error(tmp_path, good, edits, head):
    data = bytearray(good)
    for where, value in edits:
        span = min(len(data), 2000) if head else len(data)   # the head: records, not zstd
        data[int(where * (span - 1))] = value
    path = tmp_path / "dmg.mcap"
    path.write_bytes(bytes(data))
    problems: list = []
    try:
        got = read_all(path, problems)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    # nothing invented, nothing lost without a word: every message read is one of the
    # log's (by its log time: a channel record has no checksum in MCAP, a damaged topic
    # name is read as written), and a log that gives fewer than it holds says where it
    # could not read
    full = Counter(t for _, t, _ in read_log_bytes(tmp_path, good))
    read = Counter(t for _, t in got)
    assert not read - full, read - full
    if read != full:
        assert problems, (sum(full.values()), sum(read.values()))


# -- payloads and schemas of other writers -------------------------------------------------
def other_tool(path: Path, build) -> Path:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="other-tool")
        build(w)
        w.finish()
    return path


def test_deeply_nested_json_payload_is_a_problem_not_a_recursion_error(tmp_path):
    def build(w):
        s = w.register_schema("x", "jsonschema", b"{}")
        c = w.register_channel("/rig/sensors", "json", s)
        w.add_message(c, 0, b"[" * 100_000, 0)
        w.add_message(c, 1, b'{"omega_p": 1}', 1)
    problems: list = []
    got = list(read_log(other_tool(tmp_path / "deep.mcap", build), problems=problems))
    assert got == [("/rig/sensors", 1, {"omega_p": 1})]
    assert len(problems) == 1 and "not a JSON object" in str(problems[0])


@pytest.mark.parametrize("schema", [b'{"properties": 5}', b"[1]", b"[" * 100_000, b"\xff"])
def test_foreign_schema_gives_no_field_names_and_no_crash(tmp_path, schema):
    def build(w):
        s = w.register_schema("x", "jsonschema", schema)
        w.register_channel("/rig/sensors", "json", s)
    path = other_tool(tmp_path / "schema.mcap", build)
    assert ReplayLog(path).channels == {"/rig/sensors": []}


def test_other_encoding_is_one_line_per_channel_not_per_message(tmp_path):
    def build(w):
        s = w.register_schema("std_msgs/String", "ros1msg", b"string data")
        c = w.register_channel("/chatter", "ros1", s)
        p = w.register_schema("foo.Bar", "protobuf", b"\x0a\x03abc")
        q = w.register_channel("/rig/sensors", "protobuf", p)
        for i in range(500):
            w.add_message(c, i, b"\x05\x00\x00\x00hello", i)
            w.add_message(q, i, b"\x08\x01", i)
    problems: list = []
    assert list(read_log(other_tool(tmp_path / "ros.mcap", build), problems=problems)) == []
    text = [str(p) for p in problems]
    assert len(text) == 4, text          # per channel: the first, then the count
    assert "/chatter: message encoding 'ros1' is not JSON" in text[0]
    assert any("and 498 more like it" in t for t in text)


def test_many_bad_payloads_are_counted_not_printed_one_by_one(tmp_path):
    def build(w):
        c = w.register_channel("/rig/sensors", "json", 0)
        for i in range(1000):
            w.add_message(c, i, b"42", i)
    problems: list = []
    list(read_log(other_tool(tmp_path / "scalars.mcap", build), problems=problems))
    assert len(problems) == 11 and str(problems[-1]).endswith("; and 989 more like it")


# -- frames that are no frames ----------------------------------------------------------
BAD_FRAMES = [dict(FRAME, data="zz"), dict(FRAME, arbitration_id="x"), {"timestamp": 0.2},
              dict(FRAME, arbitration_id=-5), dict(FRAME, dlc=99, data="00" * 100),
              dict(FRAME, arbitration_id=1 << 40, is_extended_id=True), {},
              dict(FRAME, is_fd=None), dict(FRAME, data=None)]


@pytest.mark.parametrize("argv", [
    ["export", "{log}", "--format", "csv", "-o", "{out}.csv"],
    ["export", "{log}", "--format", "blf", "-o", "{out}.blf"],
    ["export", "{log}", "--format", "asc", "-o", "{out}.asc"],
    ["replay", "{log}", "--bus", "sim", "--speed", "0", "--all"],
], ids=["csv", "blf", "asc", "bus"])
def test_messages_that_are_no_frames_are_left_out_with_a_line(tmp_path, capsys, argv):
    log = rig_log(tmp_path / "bad.mcap", cycles=3, frames=[FRAME] + BAD_FRAMES)
    argv = [a.format(log=log, out=tmp_path / "out") for a in argv] + ["--quiet"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err
    assert "/can/rx: message at log time 0 left out: not a CAN frame (data 'zz'" in err
    assert "(no 'arbitration_id')" in err or "(no 'timestamp')" in err


def test_run_metadata_dt_that_is_no_loop_step_falls_back_with_a_note(tmp_path):
    for dt in ("0", "-0.001", "nan", "inf", "abc"):
        log = ReplayLog(rig_log(tmp_path / f"dt{dt}.mcap", cycles=2, dt=dt))
        assert log.dt == log.rig.loop.dt
        assert any(f"dt = {dt!r}" in n for n in log.notes)


# -- missing channels, files that are no logs ------------------------------------------
@pytest.mark.parametrize("mode, topic", [("--plant", "/can/tx"), ("--controllers", "/can/rx")])
def test_missing_channel_is_one_line_naming_it(tmp_path, capsys, mode, topic):
    def build(w):
        s = w.register_schema("x", "jsonschema", b"{}")
        c = w.register_channel("/rig/sensors", "json", s)
        w.add_message(c, 0, b'{"omega_p": 1}', 0)
    path = other_tool(tmp_path / "one.mcap", build)
    assert main(["replay", str(path), mode, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"no {topic} in the log" in err


@pytest.mark.parametrize("content, what", [(b"", "empty file"), (b"not mcap at all", "bad magic"),
                                           (None, "Is a directory")])
def test_not_a_log_is_one_line(tmp_path, capsys, content, what):
    path = tmp_path / "x.mcap"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    for argv in (["replay", str(path), "--plant"], ["export", str(path), "--format", "csv",
                                                     "-o", str(tmp_path / "o.csv")],
                 ["plot", str(path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and what in err and str(path) in err


def test_controllers_replay_of_a_log_without_setpoints_is_refused(tmp_path, capsys):
    path = rig_log(tmp_path / "nosp.mcap", cycles=20)
    assert main(["replay", str(path), "--controllers", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no /rig/setpoints in the log" in err


def test_export_of_a_log_without_frames_is_refused_not_an_empty_file(tmp_path, capsys):
    def build(w):
        s = w.register_schema("x", "jsonschema", b"{}")
        c = w.register_channel("/rig/sensors", "json", s)
        w.add_message(c, 0, b'{"omega_p": 1}', 0)
    path = other_tool(tmp_path / "nof.mcap", build)
    out = tmp_path / "x.blf"
    assert main(["export", str(path), "--format", "blf", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no raw frames in the log" in err and not out.exists()
