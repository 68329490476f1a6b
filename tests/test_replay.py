"""rig replay: controllers (identity on the log's own gains, differences with others),
plant (a simulated-rig log reproduces itself to noise and DBC resolution), frames back
on a virtual bus (order and timing from the receiver's side), damaged logs."""
from __future__ import annotations

import dataclasses
import json
import math
import statistics
import threading
import time
import tracemalloc

import pytest

from rig.can.bus import parse_bus_spec
from rig.can.lockstep_bus import LockstepBus
from rig.cli import main
from rig.log import read_log
from rig.replay import ReplayLog, replay_bus, replay_controllers, replay_plant
from rig.replay.stats import Compare, Decimator, Diff
from support.replay import corrupted_copy, sim_log, truncated_copy


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return sim_log(tmp_path_factory)


@pytest.fixture(scope="module")
def own(log):
    return replay_controllers(log)


def _cycles(path) -> int:
    return sum(1 for _ in read_log(path, topics=["/rig/commands"]))


# -- controllers ---------------------------------------------------------------------------

def test_controllers_reproduce_the_log_bit_for_bit(log, own):
    assert own["identical"] is True
    assert own["setpoints"] == "sequence" and own["gains"] == "log"
    # every cycle, in every state (IDLE, ARMED, RUNNING, the safe stop): the whole run
    assert own["cycles_compared"] == own["cycles"] == _cycles(log) > 1000
    for name in ("T_mp", "T_ms", "T_d", "T_l"):
        c = own["channels"][name]
        assert c["max_abs"] == 0.0 and c["rms"] == 0.0 and c["mismatches"] == 0
    assert own["problems"] == [] and own["notes"] == []


def test_logged_setpoints_are_exact_so_the_log_alone_reproduces(log, own):
    """/rig/setpoints is logged with 17 digits: replaying from the logged setpoints,
    without re-running the sequence, reproduces the commands bit for bit too."""
    rep = replay_controllers(log, use_sequence=False)
    assert rep["setpoints"] == "log"
    assert rep["identical"] is True
    assert sum(c["mismatches"] for c in rep["channels"].values()) == 0


def test_other_gains_show_where_and_how_much(log, own):
    g = ReplayLog(log).gains
    stiffer = dataclasses.replace(g, ratio=dataclasses.replace(g.ratio, kp=2.0 * g.ratio.kp))
    rep = replay_controllers(log, gains=stiffer, gains_label="kp x2")
    assert rep["identical"] is False and rep["gains"] == "kp x2"
    ch = rep["channels"]
    assert ch["T_mp"]["mismatches"] > 0 and ch["T_mp"]["max_abs"] > 1e-3
    assert ch["T_mp"]["rms"] > 0 and ch["T_mp"]["first_mismatch_t"] >= own["t_running"][0]
    # the ratio gain moves the ratio loop only: the load and speed loops stay identical
    assert ch["T_l"]["mismatches"] == 0 and ch["T_d"]["mismatches"] == 0


def test_cli_json_and_exit_codes(log, tmp_path, capsys):
    assert main(["replay", str(log), "--controllers", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identical"] is True and out["processes"] in (1, 2)   # by the machine's load
    assert set(out["channels"]) == {"T_mp", "T_ms", "T_d", "T_l"}
    assert main(["replay", str(log), "--controllers", "--json", "--quiet",
                 "--one-process"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert one["processes"] == 1 and one["channels"] == out["channels"]
    assert all({"max_abs", "rms"} <= set(c) for c in out["channels"].values())
    # other gains: a report, exit 0; the log's gains not reproducing would be exit 1
    text = ReplayLog(log).attachments["controllers.yaml"].text
    gains = tmp_path / "gains.yaml"
    gains.write_text(text, encoding="utf-8")
    assert main(["replay", str(log), "--controllers", "--gains", str(gains), "--quiet"]) == 0
    assert "IDENTICAL" in capsys.readouterr().out


def test_refusals_are_one_line(tmp_path, capsys, log):
    bad = tmp_path / "not.mcap"
    bad.write_text("hello")
    assert main(["replay", str(bad), "--controllers"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an MCAP file" in err[0]
    assert main(["replay", str(log), "--plant", "--gains", "x.yaml"]) == 2
    assert "--gains does not apply" in capsys.readouterr().err


def test_missed_cycles_and_rejected_frames_replay_exactly(tmp_path_factory):
    # a 9 ms loop stall (the rig misses cycles, the plant runs on) and a frame with a bad
    # checksum (the rig refuses it): the replay sees both exactly as the rig did
    log = sim_log(tmp_path_factory, "faults", ("stall_short@2.0", "corrupt_single@2.5"))
    times = [t for _, t, _ in read_log(log, topics=["/rig/commands"])]
    assert max(b - a for a, b in zip(times, times[1:])) > 5_000_000      # ns: cycles missed
    events = [m["text"] for _, _, m in read_log(log, topics=["/rig/events"])]
    assert any("rejected frame" in e for e in events)
    rep = replay_controllers(log)
    assert rep["identical"] is True and rep["cycles_compared"] > 1000
    plant = replay_plant(log)
    assert plant["channels"]["r_g"]["rms"] < 1e-4
    assert plant["channels"]["T_mp"]["max_abs"] <= 0.004 / 2 + 1e-9
    assert plant["channels"]["omega_p"]["samples"] == plant["cycles"] - 1   # refused SHAFT_SPEED


# -- damaged logs --------------------------------------------------------------------------

def test_truncated_log_replays_what_is_there(log, own, tmp_path, capsys):
    cut = truncated_copy(log, tmp_path / "cut.mcap", 0.5)
    rep = replay_controllers(cut)
    assert rep["identical"] is True
    assert 0 < rep["cycles_compared"] < own["cycles_compared"]
    assert len(rep["problems"]) == 1 and "truncated" in rep["problems"][0]
    assert rep["problems"][0].startswith(str(cut) + ": offset ")
    assert main(["replay", str(cut), "--controllers", "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "warning" in err[0] and "truncated" in err[0]


def test_corrupted_chunk_ends_the_comparison_there(log, own, tmp_path):
    bad, at = corrupted_copy(log, tmp_path / "bad.mcap", 0.5)
    rep = replay_controllers(bad)
    assert any(f"offset {at}: damaged chunk skipped" in p for p in rep["problems"])
    assert any("damaged" in n and "comparison ends there" in n for n in rep["notes"])
    assert rep["identical"] is True           # everything before the damage is exact
    assert 0 < rep["cycles_compared"] < own["cycles_compared"]
    plant = replay_plant(bad)
    assert 0 < plant["cycles"] < own["cycles"]
    assert any("damaged" in n for n in plant["notes"])


@pytest.mark.parametrize("damage", ["none", "truncated", "corrupted"])
def test_reading_ahead_in_a_second_process_gives_the_same_report(log, tmp_path, damage):
    # rig.replay.feed: the log read and the frames through the device layer in a child
    # process, or in this one: the same cycles, so the same report, damaged logs included
    path = {"none": lambda: log,
            "truncated": lambda: truncated_copy(log, tmp_path / "cut.mcap", 0.5),
            "corrupted": lambda: corrupted_copy(log, tmp_path / "bad.mcap", 0.5)[0]}[damage]()
    one = replay_controllers(path, parallel=False)
    two = replay_controllers(path, parallel=True)
    assert (one.pop("processes"), two.pop("processes")) == (1, 2)
    for rep in (one, two):
        del rep["wall_seconds"], rep["rt_factor"]
    assert one == two
    assert one["cycles_compared"] > 500 and one["identical"] is True
    assert bool(one["problems"]) == (damage != "none")


def test_a_log_entry_that_is_no_can_frame_ends_the_cycles_with_a_line():
    from rig.replay.feed import _frames
    rx: list = []
    good = {"timestamp": 0.5, "arbitration_id": 272, "is_extended_id": False,
            "is_fd": False, "dlc": 2, "data": "0a0b"}
    assert _frames(rx, [good, good]) is None and len(rx) == 2
    assert rx[1] == (0.5, 272, False, False, 2, b"\x0a\x0b")
    rx.clear()
    why = _frames(rx, [good, dict(good, data="zz"), good])
    assert len(rx) == 1 and why.startswith("/can/rx: a message is not a CAN frame")


def test_memory_stays_bounded(log, tmp_path):
    # the first 55 % of the log (tracemalloc is slow); the peak is one chunk's worth
    part = ReplayLog(truncated_copy(log, tmp_path / "part.mcap", 0.55))
    part.rig, part.gains, part.params, part.sequence()      # configuration loaded first
    n_msgs = sum(1 for _ in read_log(part.path, topics=["/can/rx", "/rig/setpoints",
                                                        "/rig/commands"], problems=[]))
    tracemalloc.start()
    try:
        rep = replay_controllers(part, parallel=False)   # all of the work in this process
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rep["cycles_compared"] > 500 and n_msgs > 10000
    assert peak < 6e6     # a list of those messages alone would take several times this


# -- plant ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def plant_rep(log, tmp_path_factory):
    png = tmp_path_factory.mktemp("plot") / "fig8.png"
    return replay_plant(log, plot=png)


def test_plant_replay_reproduces_a_simulated_log(log, plant_rep):
    rep = plant_rep
    ch = rep["channels"]
    assert {"r_g", "nu", "omega_p", "omega_s", "T_mp", "T_ms"} <= set(ch)
    for c in ch.values():
        assert {"rms", "max_abs", "nrms", "corr"} <= set(c)
    assert rep["start"]["from"] == "first /plant/truth"
    noise = ReplayLog(log).rig.sim.noise
    # the same commands through the same model: what is left is the simulator's sensor
    # noise (rig.yaml sim.noise) and the DBC resolution of each signal
    assert ch["r_g"]["rms"] < 1e-4 and ch["r_g"]["corr"] > 0.9999
    for w in ("omega_p", "omega_s"):
        assert ch[w]["rms"] < 1.5 * math.hypot(noise.get(w, 0.0), 0.02 / math.sqrt(12)) + 1e-3
        assert ch[w]["corr"] > 0.9999
    assert ch["T_mp"]["max_abs"] <= 0.004 / 2 + 1e-9      # T_mp_act resolution 0.004 N m
    assert ch["T_ms"]["max_abs"] <= 0.0006 / 2 + 1e-9     # T_ms_act resolution 0.0006 N m
    assert 0.5 * noise["T_in"] < ch["T_in"]["rms"] < 1.5 * noise["T_in"]
    assert ch["T_in"]["samples"] < ch["omega_p"]["samples"] / 5   # 100 Hz frame, fresh only
    assert rep["plot"] and open(rep["plot"], "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_plant_replay_sees_a_model_change(log, plant_rep):
    p = ReplayLog(log).params
    heavier = dataclasses.replace(p, inertia=dataclasses.replace(
        p.inertia, J_d=1.5 * p.inertia.J_d))
    rep = replay_plant(log, params=heavier, params_label="J_d x1.5")
    assert rep["params"] == "J_d x1.5"
    assert rep["channels"]["omega_p"]["rms"] > 3 * plant_rep["channels"]["omega_p"]["rms"]


def test_plant_cli_json(log, capsys):
    assert main(["replay", str(log), "--plant", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["channels"]["omega_p"]["corr"] > 0.999


# -- bus -------------------------------------------------------------------------------------

def test_frames_go_back_on_a_bus_in_order_and_on_time(log):
    spec = parse_bus_spec("sim")
    rx = LockstepBus(channel=spec.channel)         # a plain python-can bus on that channel
    got: list = []
    done = threading.Event()

    def receive():
        while not done.is_set():
            msg = rx.recv(0.05)
            if msg is not None:
                got.append((time.monotonic_ns(), msg))

    th = threading.Thread(target=receive, daemon=True)
    th.start()
    speed = 4.0
    try:
        rep = replay_bus(log, spec, speed=speed)
        time.sleep(0.1)
    finally:
        done.set()
        th.join(2)
        rx.shutdown()
    want = [(t, m) for _, t, m in read_log(log, topics=["/can/tx"])]
    assert rep["frames"] == len(want) == len(got) > 1000
    assert [(m.arbitration_id, bytes(m.data)) for _, m in got] == \
           [(m["arbitration_id"], bytes.fromhex(m["data"])) for _, m in want]
    t0 = want[0][0]
    due = [rep["start_ns"] + (t - t0) / speed for t, _ in want]
    late = [(arr - d) / 1e6 for (arr, _), d in zip(got, due)]
    assert min(late) >= 0.0                 # absolute deadlines: never early
    assert statistics.median(late) < 50.0   # and on time (ms), loosely: a noisy machine


def test_bus_cli_and_a_log_without_frames(log, tmp_path, capsys):
    assert main(["replay", str(log), "--bus", "sim", "--speed", "0", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == sum(1 for _ in read_log(log, topics=["/can/tx"])) > 0
    assert out["failed"] == 0 and out["topics"] == ["/can/tx"]
    from rig.log import LogTap
    bare = tmp_path / "bare.mcap"
    with LogTap(bare) as tap:
        tap.channel("/rig/commands", ("T_mp",)).put(0, (0.0,))
    for mode in (["--controllers"], ["--plant"], ["--bus", "sim"]):
        assert main(["replay", str(bare), *mode, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no /can/" in err[0] and "cannot" in err[0]


def test_progress_is_plain_lines_without_a_terminal():
    import io
    from rig.replay.progress import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    plain, tty = io.StringIO(), Tty()
    for stream in (plain, tty):
        p = Progress("replay", 10.0, stream=stream, period_s=0.0, plain_period_s=0.0)
        for k in range(1, 4):
            p.update(2.5 * k)
        p.close()
    lines = plain.getvalue().splitlines()
    assert len(lines) == 4 and all(line.startswith("replay [") for line in lines)
    assert "7.5/10.0 s of log" in lines[-1] and "\r" not in plain.getvalue()
    assert tty.getvalue().count("\r") == 4 and tty.getvalue().endswith("\n")


# -- online statistics --------------------------------------------------------------------

def test_statistics_match_the_definitions():
    import numpy as np
    rng = np.random.default_rng(3)
    y = np.cumsum(rng.normal(size=5000))
    x = y + rng.normal(scale=0.5, size=5000) + 0.1
    c = Compare()
    for i in range(len(x)):
        c.add(float(x[i]), float(y[i]), i * 1e-3)
    r = c.result()
    e = x - y
    assert r["rms"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)
    assert r["max_abs"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
    assert r["nrms"] == pytest.approx(r["rms"] / np.ptp(y), rel=1e-12)
    assert r["corr"] == pytest.approx(np.corrcoef(x, y)[0, 1], rel=1e-10)
    d = Diff()
    for v in (0.0, 0.0, 3.0, -4.0):
        d.add(v, 1.0)
    assert d.result()["rms"] == pytest.approx(2.5) and d.result()["max_abs"] == 4.0
    dec = Decimator(100)
    for i in range(1_000_000):
        dec.add(i)
    assert 100 <= len(dec.rows) < 200 and dec.rows[0] == 0
    assert len(set(b - a for a, b in zip(dec.rows, dec.rows[1:]))) == 1   # evenly spaced


def test_bus_replay_with_frames_refused_exits_1(log, capsys, monkeypatch):
    """A frame the bus refused means the device under test did not see the whole log."""
    from rig.can.bus import CanBus
    send, n = CanBus.send, [0]

    def refusing(self, msg):
        n[0] += 1
        return False if n[0] % 100 == 0 else send(self, msg)   # every 100th refused

    monkeypatch.setattr(CanBus, "send", refusing)
    code = main(["replay", str(log), "--bus", "sim", "--speed", "0", "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert (code, out["failed"] > 0) == (1, True), out["failed"]
