"""The live view (rig/log/live*.py) end to end: `rig run --live` in lockstep with real
WebSocket clients (the websockets package, Foxglove's protocol; rig/log/liveclient.py),
and what they must not change: the MCAP log (compared message by message, with the mcap
package's reader, to the same run without --live) and the run's end.

One live run carries three clients at once: one that reads everything, one that
subscribes and then never reads (its queue fills: live messages dropped for it alone,
counted), one that disconnects mid-run. A second run is stopped from a client. Then the
refusals (a port in use, an address not of this machine, a malformed HOST:PORT), and the
live view of `rig replay --bus` and of `rig sim`.
"""
from __future__ import annotations

import functools
import json
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from rig.log.liveclient import SUBPROTOCOLS, LiveClient

REPO = Path(__file__).resolve().parents[1]
SMOKE = str(REPO / "configs/sequences/smoke.yaml")
WINDOW_NS = 20_000_000                    # the default 50 Hz


def start(argv, timeout=90):
    """A `rig ...` process and the live view's URL from its stderr (None if it has none)."""
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", *argv], cwd=REPO, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines, url, ev = [], [], threading.Event()

    def pump():
        for line in p.stderr:
            lines.append(line)
            m = re.search(r"live view on (ws://\S+)", line)
            if m and not url:
                url.append(m.group(1))
                ev.set()
        ev.set()
    threading.Thread(target=pump, daemon=True).start()
    ev.wait(timeout)
    return p, (url[0] if url else None), lines


@functools.lru_cache(maxsize=4)
def messages(path):
    """(topic, log time, payload) of every message in file order (the mcap package)."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data))
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def schemas(path):
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {ch.topic: s.schemas[ch.schema_id] for ch in s.channels.values()}


class Stalled:
    """A client that subscribes to every served channel and then never reads: a socket
    with a small receive buffer, websockets reading at most one frame ahead."""

    def __init__(self, url):
        from websockets.sync.client import connect
        host, port = url[5:].rsplit(":", 1)
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect((host, int(port)))
        self.peer = "%s:%d" % s.getsockname()[:2]
        self.ws = connect(url, sock=s, subprotocols=list(SUBPROTOCOLS), max_queue=1).__enter__()
        ids = {}
        while "/plant/truth" not in ids.values():
            m = self.ws.recv(timeout=30)
            if isinstance(m, str) and '"advertise"' in m:
                ids.update({c["id"]: c["topic"] for c in json.loads(m)["channels"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c} for i, c in enumerate(ids, 1)]}))

    def close(self):
        self.ws.socket.close()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The smoke run without --live, and with --live and the three clients."""
    d = tmp_path_factory.mktemp("live")
    base = subprocess.run([sys.executable, "-m", "rig.cli", "run", SMOKE, "--fast", "--quiet",
                           "--log", str(d / "base.mcap")], cwd=REPO, capture_output=True,
                          text=True, timeout=180)
    assert base.returncode == 0, base.stderr
    p, url, lines = start(["run", SMOKE, "--fast", "--quiet", "--json", "--log",
                           str(d / "live.mcap"), "--live=127.0.0.1:0", "--live-wait", "30"])
    assert url, "".join(lines)
    reader = LiveClient(url).start()           # connects during --live-wait
    stalled = Stalled(url)
    leaver = LiveClient(url)
    leaver.run(until=lambda: sum(c[0] for c in leaver.counts.values()) >= 300)
    leaver_peer = "%s:%d" % leaver.ws.socket.getsockname()[:2]
    leaver.close()                              # mid-run: the run is 14 s of log, ~9000 messages
    out, _ = p.communicate(timeout=180)
    reader.join(30)
    stalled.close()
    return {"dir": d, "code": p.returncode, "result": json.loads(out.strip().splitlines()[-1]),
            "stderr": "".join(lines), "reader": reader, "stalled": stalled.peer,
            "leaver": leaver_peer, "leaver_got": sum(c[0] for c in leaver.counts.values())}


def test_live_run_logs_the_same_messages_as_without_it(runs):
    """Every message of the MCAP log, byte for byte and in order, as without --live;
    the run completed though one client never read and one left."""
    assert runs["code"] == 0 and runs["result"]["ok"], runs["stderr"]
    assert runs["result"]["log_problem"] is None
    a, b = messages(runs["dir"] / "base.mcap"), messages(runs["dir"] / "live.mcap")
    assert len(a) > 120_000 and a == b                  # the smoke run: 12.5 s of rig time


def test_clients_get_the_logs_channels_with_its_schemas(runs):
    """Every topic of the log but the raw frames, with the log's schema name and JSON
    schema (the very bytes), JSON encoding; a <topic>/minmax beside the decimated."""
    c = runs["reader"]
    assert c.subprotocol in SUBPROTOCOLS
    adv = {ch["topic"]: ch for ch in c.channels.values()}
    logged = schemas(runs["dir"] / "live.mcap")
    served = {t for t in logged if not t.startswith("/can/")}
    assert served <= set(adv) and not {"/can/rx", "/can/tx"} & set(adv)
    for t in served:
        assert adv[t]["encoding"] == "json"
        assert adv[t]["schemaName"] == logged[t].name
        assert adv[t]["schema"].encode() == logged[t].data
    assert {t + "/minmax" for t in served if not t.endswith("/events")} <= set(adv)
    assert "/rig/stop" in c.services


def test_sensors_come_at_the_decimated_rate_as_the_logs_messages(runs):
    """/rig/sensors: one message per 20 ms window of log time, each the first message of
    its window exactly as logged (log time and payload), with the schema's fields; the
    minmax beside holds the window's true extremes."""
    log = {(t, ts): p for t, ts, p in messages(runs["dir"] / "live.mcap")}
    sen = [(t, p) for topic, t, p in runs["reader"].messages if topic == "/rig/sensors"]
    windows = [t // WINDOW_NS for t, _ in sen]
    n_windows = max(t for (topic, t) in log if topic == "/rig/sensors") // WINDOW_NS + 1
    assert windows == sorted(set(windows)) and len(windows) >= 0.99 * n_windows
    assert all(t % WINDOW_NS == 0 for t, _ in sen)           # the window's first cycle
    assert all(log[("/rig/sensors", t)] == p for t, p in sen)
    fields = list(json.loads(schemas(runs["dir"] / "live.mcap")["/rig/sensors"].data)["properties"])
    assert all(list(json.loads(p)) == fields for _, p in sen[:50])
    mm = {t // WINDOW_NS: json.loads(p) for topic, t, p in runs["reader"].messages
          if topic == "/rig/sensors/minmax"}
    t_in = {}
    for (topic, t), p in log.items():
        if topic == "/rig/sensors":
            v = json.loads(p)["T_in"]
            if v is not None:
                t_in.setdefault(t // WINDOW_NS, []).append(v)
    w = max(t_in, key=lambda k: max(t_in[k]))                 # the window of the largest T_in
    assert mm[w]["T_in_max"] == pytest.approx(max(t_in[w]), rel=1e-9)
    assert mm[w]["T_in_min"] == pytest.approx(min(t_in[w]), rel=1e-9) and mm[w]["samples"] == 20


def test_every_event_reaches_the_client(runs):
    log = [p for topic, _, p in messages(runs["dir"] / "live.mcap") if topic == "/rig/events"]
    got = [p for topic, _, p in runs["reader"].messages if topic == "/rig/events"]
    assert got == log and len(log) > 30


def test_a_client_that_does_not_read_loses_live_messages_only_its_own(runs):
    """The run's summary counts what each client lost: the stalled one, not the others."""
    clients = {c["peer"]: c for c in runs["result"]["live"]["clients"]}
    assert clients[runs["stalled"]]["dropped"] > 1000
    reader = [c for p, c in clients.items() if p not in (runs["stalled"], runs["leaver"])]
    assert len(reader) == 1 and reader[0]["dropped"] == 0
    assert reader[0]["sent"] == sum(c[0] for c in runs["reader"].counts.values())
    assert clients[runs["leaver"]]["left"] and runs["leaver_got"] >= 300
    assert not clients[runs["stalled"]]["left"] and not reader[0]["left"]


def test_a_stop_from_the_live_view_is_the_safe_stop_and_is_logged(tmp_path):
    p, url, lines = start(["run", SMOKE, "--fast", "--quiet", "--json", "--log",
                           str(tmp_path / "stop.mcap"), "--live=127.0.0.1:0", "--live-wait", "30"])
    assert url, "".join(lines)
    c = LiveClient(url, topics=["/rig/sensors", "/rig/events"])
    c.run(until=lambda: c.counts.get("/rig/sensors", [0, 0, 0])[2] > 3e9)
    peer = "%s:%d" % c.ws.socket.getsockname()[:2]
    call = c.call("/rig/stop", {"reason": "operator test"})
    c.run()
    out, _ = p.communicate(timeout=120)
    res = json.loads(out.strip().splitlines()[-1])
    assert p.returncode == 1 and not res["ok"]
    who = f"live view: stop requested by {peer} (service /rig/stop: operator test)"
    assert who in res["reason"] and res["live"]["stop"] == who
    assert json.loads(c.responses[call])["ok"] is True
    ev = [json.loads(p)["text"] for topic, _, p in messages(tmp_path / "stop.mcap")
          if topic == "/rig/events"]
    asked = [i for i, e in enumerate(ev) if who in e]
    assert asked and "e-stop requested" in ev[asked[0]]
    after = ev[asked[0]:]
    assert any(e.startswith("safe stop") for e in after)      # the stop profile ran
    assert any("safe stop done" in e for e in after)
    assert not any("completed in" in e for e in ev)            # the sequence did not finish


@pytest.mark.parametrize("address, why", [
    ("in-use", "is in use"),
    ("192.0.2.1:8765", "is not an address of this machine"),
    ("localhost:99999", "is not a number 0..65535"),
    ("nonsense", "not HOST:PORT"),
])
def test_bad_live_address_is_one_line_and_exit_2_before_the_run(tmp_path, capsys, address, why):
    """`rig run` (rig.cli.main, in this process): refused with one line before any file."""
    from rig.cli import main
    holder = None
    if address == "in-use":
        holder = socket.socket()
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        address = "127.0.0.1:%d" % holder.getsockname()[1]
    try:
        code = main(["run", SMOKE, "--fast", "--quiet", "--log", str(tmp_path / "x.mcap"),
                     f"--live={address}"])
    finally:
        if holder is not None:
            holder.close()
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if not ln.startswith("rig run: compiling")]
    assert code == 2 and len(lines) == 1 and why in lines[0], err
    assert lines[0].startswith("rig run: --live ")
    assert not (tmp_path / "x.mcap").exists()                  # nothing ran, nothing written


def test_replay_on_a_bus_serves_the_log_live(runs):
    p, url, lines = start(["replay", str(runs["dir"] / "base.mcap"), "--bus", "virtual:live-test",
                           "--speed", "0", "--json", "--quiet", "--live=127.0.0.1:0",
                           "--live-wait", "30"])
    assert url, "".join(lines)
    c = LiveClient(url, topics=["/rig/sensors"])
    c.run()
    out, _ = p.communicate(timeout=120)
    rep = json.loads(out)
    assert p.returncode == 0 and rep["frames"] > 15_000 and rep["stopped"] is None
    log = {t: json.loads(p) for topic, t, p in messages(runs["dir"] / "base.mcap")
           if topic == "/rig/sensors"}
    got = [(t, json.loads(p)) for topic, t, p in c.messages if topic == "/rig/sensors"]
    assert len(got) >= 0.99 * (max(log) // WINDOW_NS + 1)
    assert all(t % WINDOW_NS == 0 and log[t] == m for t, m in got)
    assert rep["live"]["clients"][0]["dropped"] == 0


def test_sim_serves_its_plant_live_without_a_log_and_warns_off_loopback():
    """rig sim with --live on every address: one warning line says who can connect."""
    p, url, lines = start(["sim", "--bus", "virtual:live-sim-test", "--duration", "1.5",
                           "--no-rt", "--live=0.0.0.0:0", "--live-wait", "30"])
    assert url, "".join(lines)
    c = LiveClient(url.replace("0.0.0.0", "127.0.0.1"), topics=["/plant/truth"])
    c.run()
    p.wait(60)
    n, t0, t1 = c.counts["/plant/truth"]
    assert p.returncode == 0 and n >= 0.9 * (t1 - t0) / WINDOW_NS
    warn = [ln for ln in lines if "warning" in ln]
    assert len(warn) == 1 and "anyone who can reach it on TCP port" in warn[0]
    assert "1 client" in "".join(lines)


def test_loopback_is_the_default_and_gives_no_warning(runs):
    assert "ws://127.0.0.1:" in runs["stderr"] and "warning" not in runs["stderr"]
    from rig.log.live import DEFAULT_ADDRESS, is_loopback, parse_address
    host, port = parse_address(DEFAULT_ADDRESS)
    assert is_loopback(host) and port == 8765 and not is_loopback("0.0.0.0")


def test_the_foxglove_layout_draws_fields_the_channels_have(runs):
    """configs/foxglove/empact.json: every panel placed and configured; every message path
    names a topic the run serves (the log's, or a live /minmax) and a field of its schema;
    the stop button calls the view's stop service."""
    layout = json.loads((REPO / "configs/foxglove/empact.json").read_text())
    placed = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])
    walk(layout["layout"])
    assert sorted(placed) == sorted(layout["configById"])
    adv = {ch["topic"]: json.loads(ch["schema"]) for ch in runs["reader"].channels.values()}
    paths = []
    for pid, cfg in layout["configById"].items():
        paths += [p["value"] for p in cfg.get("paths", [])]
        if "topicPath" in cfg:
            assert cfg["topicPath"] in adv, pid
        if pid.startswith("CallService!"):
            assert cfg["serviceName"] in runs["reader"].services
    kinds = {pid.split("!")[0] for pid in placed}
    assert {"Plot", "StateTransitions", "RawMessages", "CallService"} <= kinds
    assert len([p for p in placed if p.startswith("Plot!")]) == 6           # Figure 8 (a)-(f)
    for path in paths:
        m = re.fullmatch(r"(/[\w/]+)(\{(\w+)==\"\w+\"\})?\.(\w+)", path)
        assert m, path
        topic, _, filt, field = m.groups()
        assert topic in adv, path
        assert field in adv[topic]["properties"], path
        assert filt is None or filt in adv[topic]["properties"], path


def test_without_a_viewer_the_live_process_skips_the_batches_unread():
    """The live view alone (no file), nobody connected: nothing decimated or served,
    every batch skipped; the stop flag reads None until asked."""
    from rig.log import LogTap
    from rig.log.live import LiveOptions
    tap = LogTap(None, live=LiveOptions(port=0))
    ch = tap.channel("/rig/sensors", ("a", "b"))
    for k in range(2000):
        ch.put(k * 1_000_000, (1.0, float(k)))
        tap.tick()
        assert tap.stop_requested() is None
    live = tap.close()["live"]
    assert live["served"] == {"/rig/sensors": 0} and live["batches_unwatched"] == 40
    assert live["clients"] == [] and live["dropped_before_server"] == 0
