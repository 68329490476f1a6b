"""rig export: raw frames to BLF and ASC read back by python-can's own readers, CSV of
frames and of decoded topics, refusals, a truncated log."""
from __future__ import annotations

import csv
import json

import can
import pytest

from rig.cli import main
from rig.log import read_log
from rig.replay import ReplayLog, export
from rig.replay.export import RAW_CSV_HEADER
from support.replay import sim_log, truncated_copy


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return sim_log(tmp_path_factory)


@pytest.fixture(scope="module")
def frames(log):
    """(log time [s], direction is_rx, ID, data) of every raw frame, in log order."""
    return [(t * 1e-9, topic == "/can/rx", m["arbitration_id"], bytes.fromhex(m["data"]))
            for topic, t, m in read_log(log, topics=["/can/rx", "/can/tx"])]


def _read_back(reader) -> list:
    return [(m.timestamp, m.is_rx, m.arbitration_id, bytes(m.data), m.is_extended_id,
             m.channel) for m in reader]


@pytest.mark.parametrize("fmt,reader,tol", [("blf", can.BLFReader, 2e-6),
                                            ("asc", can.ASCReader, 2e-6)])
def test_vector_formats_round_trip(log, frames, tmp_path, fmt, reader, tol):
    out = tmp_path / f"run.{fmt}"
    rep = export(log, fmt, out)
    assert rep["messages"] == len(frames) > 1000
    back = _read_back(reader(str(out)))
    assert len(back) == len(frames)
    assert [(rx, i, d) for _, rx, i, d, _, _ in back] == [(rx, i, d) for _, rx, i, d in frames]
    assert all(not ext for *_, ext, _ in back)
    t0, b0 = frames[0][0], back[0][0]
    err = max(abs((b[0] - b0) - (f[0] - t0)) for b, f in zip(back, frames))
    assert err < tol                          # relative times to the microsecond
    if fmt == "blf":                          # absolute: the run's start (metadata)
        import datetime as dt
        start = ReplayLog(log).metadata["run"]["started_utc"]
        assert b0 == pytest.approx(dt.datetime.fromisoformat(start).timestamp(), abs=1e-3)


def test_raw_csv(log, frames, tmp_path):
    out = tmp_path / "frames.csv"
    assert main(["export", str(log), "--format", "csv", "-o", str(out), "--quiet"]) == 0
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == RAW_CSV_HEADER
    assert len(rows) - 1 == len(frames)
    for row, (t, rx, fid, data) in zip(rows[1:200], frames):
        assert int(row[0]) == round(t * 1e9)
        assert row[1] == ("rx" if rx else "tx")
        assert int(row[3], 16) == fid and bytes.fromhex(row[7]) == data
        assert int(row[6]) == len(data)


def test_decoded_topic_csv(log, tmp_path, capsys):
    out = tmp_path / "sensors.csv"
    assert main(["export", str(log), "--format", "csv", "--topic", "/rig/sensors", "-o",
                 str(out), "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    fields = ReplayLog(log).channels["/rig/sensors"]
    assert rows[0] == ["log_time_ns"] + fields and "omega_p" in fields
    logged = [(t, m) for _, t, m in read_log(log, topics=["/rig/sensors"])]
    assert summary["messages"] == len(rows) - 1 == len(logged)
    for row, (t, m) in list(zip(rows[1:], logged))[::97]:
        assert int(row[0]) == t
        for k, cell in zip(fields, row[1:]):
            v = m[k]
            assert (cell == "") if v is None else (float(cell) == float(v))


def test_refusals(log, tmp_path, capsys):
    assert main(["export", str(log), "--format", "blf", "--topic", "/rig/sensors",
                 "-o", str(tmp_path / "x.blf")]) == 2
    assert "raw frames only" in capsys.readouterr().err
    assert main(["export", str(log), "--format", "csv", "--topic", "/nope",
                 "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown topic '/nope'; known: /can/events, /can/rx" in err[0]
    assert main(["export", str(log), "--format", "csv", "-o",
                 str(tmp_path / "missing-dir" / "x.csv")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_truncated_log_exports_what_is_readable(log, frames, tmp_path, capsys):
    cut = truncated_copy(log, tmp_path / "cut.mcap", 0.5)
    out = tmp_path / "cut.asc"
    assert main(["export", str(cut), "--format", "asc", "-o", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truncated" in err[0]
    back = _read_back(can.ASCReader(str(out)))
    assert 0 < len(back) < len(frames)
    assert [(rx, i, d) for _, rx, i, d, _, _ in back] == \
           [(rx, i, d) for _, rx, i, d in frames[:len(back)]]
