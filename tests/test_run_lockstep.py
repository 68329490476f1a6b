"""The whole rig on the simulated plant in lockstep: smoke sequence, determinism, refusals."""
import hashlib
import subprocess
import sys

import numpy as np
import pytest

from rig.cli import main
from rig.log import read_log
from rig.session import Session

from support.runlog import RunLog

SMOKE = "configs/sequences/smoke.yaml"


def _run(tmp_path, name, **kw):
    log = tmp_path / f"{name}.mcap"
    res = Session(SMOKE, fast=True, log=log, **kw).run()
    return res, log


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("smoke")
    return _run(tmp, "a")


def _final_state(log) -> str:
    return RunLog(log, topics=("/rig/commands",)).final_state


def _stream(log, topics):
    h = hashlib.sha256()
    n = 0
    for topic, t_ns, msg in read_log(log):
        if topic in topics:
            h.update(f"{topic}{t_ns}{sorted(msg.items())}".encode())
            n += 1
    return h.hexdigest(), n


def test_smoke_completes_safely(smoke):
    res, log = smoke
    assert res.ok, res.reason
    assert _final_state(log) == "SAFE"
    r_g, nu, wp = [], [], []
    for topic, t_ns, m in read_log(log):
        if topic == "/plant/truth":
            r_g.append(m["r_g"]); nu.append(m["nu"]); wp.append(m["omega_p"])
    r_g, nu, wp = map(np.asarray, (r_g, nu, wp))
    assert r_g[0] == pytest.approx(0.5, abs=0.01)
    assert r_g.max() == pytest.approx(0.8, abs=0.02)        # the shift of the sequence
    assert np.abs(nu[wp > 20]).max() < 0.05                   # never near gross slip


def test_two_lockstep_runs_log_identical_commands(smoke, tmp_path):
    res_b, log_b = _run(tmp_path, "b")
    _, log_a = smoke
    topics = {"/rig/commands", "/can/tx", "/rig/setpoints"}
    a, na = _stream(log_a, topics)
    b, nb = _stream(log_b, topics)
    assert na > 10000 and na == nb
    assert a == b


def test_log_has_every_topic(smoke):
    _, log = smoke
    seen = {topic for topic, _, _ in read_log(log)}
    for t in ("/can/rx", "/can/tx", "/rig/sensors", "/rig/setpoints", "/rig/commands",
              "/rig/controllers", "/rig/timing", "/rig/events", "/plant/truth"):
        assert t in seen, t


def test_plant_truth_is_logged_whole(smoke):
    """Every field of /plant/truth has a value (none replaced by null): the variator
    regime as its name, the rest numbers."""
    _, log = smoke
    regimes, n = set(), 0
    for topic, _, m in read_log(log, topics=("/plant/truth",)):
        n += 1
        nulls = [k for k, v in m.items() if v is None]
        assert not nulls, (m["t"], nulls)
        regimes.add(m["regime"])
    assert n > 10000 and regimes and regimes <= {"UD", "UR", "OD", "OR"}


def test_a_failing_plant_model_stops_the_rig_without_a_traceback(tmp_path, monkeypatch):
    """The simulated devices go silent when the model fails: the rig's staleness checks
    fault and stop it, the run ends with the reason, the simulator says why. (The model
    is made to fail through its public step, the simulated hardware's, not the rig's.)"""
    import plant.model as pm
    step = pm.Plant.step

    def failing(self, a):
        if self.t > 3.0:
            raise pm.PlantError("the plant model failed at t = 3 s: test")
        return step(self, a)

    monkeypatch.setattr(pm.Plant, "step", failing)
    res, log = _run(tmp_path, "dead")
    assert not res.ok and "stale" in res.reason and "simulator: the plant model failed" in res.reason
    assert _final_state(log) in ("SAFE", "FAULT")
    texts = [m["text"] for _, _, m in read_log(log, topics=("/sim/events",))]
    assert any("plant model failed" in t for t in texts), texts


def test_bad_sequence_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsteps:\n  - name: a\n    hold: -1\n")
    assert main(["run", str(bad), "--fast", "--quiet", "--log", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml:4" in err[0]


def test_socketcan_bus_refused_clearly_here(tmp_path):
    """No kernel CAN on these machines: the production path must say so in one line."""
    import socket
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        pytest.skip("this machine has SocketCAN; the refusal is not exercised")
    except (OSError, AttributeError):
        pass
    p = subprocess.run([sys.executable, "-m", "rig.cli", "run", SMOKE, "--bus", "socketcan:can0",
                        "--quiet", "--log", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "socketcan" in p.stderr and "Traceback" not in p.stderr


def test_plot_draws_figures_8_and_9(smoke, tmp_path, capsys):
    _, log = smoke
    out = tmp_path / "fig.png"
    assert main(["plot", str(log), "-o", str(out)]) == 0
    fig9 = tmp_path / "fig-fig9.png"
    assert out.stat().st_size > 20000 and fig9.stat().st_size > 20000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_of_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main(["plot", str(bad), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.mcap" in err[0]
