"""The rig's logs are standard MCAP: read by the reference TypeScript reader.

rig/log/mcapfile.py writes MCAP itself (records, chunks, indexes, summary); the Python
`mcap` package reads it in the other tests. Here @mcap/core, the reader behind Foxglove
Studio, opens a lockstep run's log both ways (tests/mcap_ts/check.mjs): as a stream,
every record with its CRC, and through the summary, chunk and message indexes and the
statistics record. Both must find every message the Python side finds, per topic.

Needs Node.js and `npm ci --prefix tests/mcap_ts` (.ci/run does it); skips with the
reason otherwise.
"""
import json
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rig.log import read_log
from rig.session import Session

HERE = Path(__file__).resolve().parent
CHECK = HERE / "mcap_ts" / "check.mjs"
ROOT = HERE.parent


def _node_reason():
    if shutil.which("node") is None:
        return "Node.js not found (the TypeScript MCAP reader runs on it)"
    if not (HERE / "mcap_ts" / "node_modules" / "@mcap" / "core").is_dir():
        return "@mcap/core not installed: run `npm ci --prefix tests/mcap_ts` (.ci/run does)"
    return None


_WHY = _node_reason()
pytestmark = pytest.mark.skipif(_WHY is not None, reason=_WHY or "")


def ts_read(path) -> dict:
    res = subprocess.run(["node", str(CHECK), str(path)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("std") / "smoke.mcap"
    res = Session(str(ROOT / "configs/sequences/smoke.yaml"), fast=True, log=path,
                  inject=["amp_trip_INV_L@10"]).run()
    assert res.log == str(path)
    return path


def test_a_run_log_reads_the_same_in_the_typescript_reader_both_ways(run_log):
    py = Counter(topic for topic, _, _ in read_log(run_log))
    ts = ts_read(run_log)
    assert ts["errors"] == []
    stream, ix = ts["stream"], ts["indexed"]
    assert stream["done"] and stream["bytes_left"] == 0
    assert stream["bad_json"] == 0                   # every payload is JSON
    assert stream["messages"] == dict(py)            # every message, file order, CRCs ok
    assert ix["messages"] == dict(py)                # the same through the indexes
    assert ix["out_of_order"] == 0
    st = ix["statistics"]
    assert st["message_count"] == sum(py.values())
    assert {k: v for k, v in st["per_topic"].items() if v} == dict(py)
    assert st["chunk_count"] == ix["chunks"] > 1
    # what a run log carries besides messages: configs, sequence, DBC, run metadata
    for name in ("rig.yaml", "controllers.yaml", "plant.yaml", "sequence.yaml", "empact.dbc"):
        assert name in ix["attachments"] and name in stream["attachments"]
    assert ix["metadata"] == ["run"]
    assert ix["library"].startswith("empact-rig")
    # the fault injected at 10 s is in the log, as the simulator's and the rig's events
    assert py["/sim/events"] >= 1 and py["/rig/events"] >= 1


def test_a_log_cut_short_reads_as_a_stream_up_to_the_cut(run_log, tmp_path):
    """A rig that died mid-run leaves no summary: the stream reader still takes every
    complete record before the cut (the Python reader says the same, see test_log)."""
    data = run_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 5])
    ts = ts_read(cut)
    full = ts_read(run_log)["stream"]["messages"]
    got = ts["stream"]["messages"]
    assert not ts["stream"]["done"]                  # waiting for the rest of the file
    assert 0 < sum(got.values()) < sum(full.values())
    assert all(got[k] <= full[k] for k in got)
    assert ts["stream"]["bad_json"] == 0
    assert any(e.startswith("indexed:") for e in ts["errors"])   # no footer, no summary


def test_the_reader_checks_are_live_a_flipped_byte_is_refused(run_log, tmp_path):
    """(So that the two tests above can fail.) One byte flipped in the middle of the
    second chunk: both ways of reading refuse that chunk (its zstd frame or its CRC)."""
    with open(run_log, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(run_log.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x55
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    errors = ts_read(bad)["errors"]
    assert [e.split(":")[0] for e in errors] == ["stream", "indexed"], errors
    assert all("CRC" in e or "zstd" in e for e in errors), errors
