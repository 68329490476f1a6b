"""The simulated devices' feedback (rig/sim): plant sensors with the seeded noise of
configs/rig.yaml `sim.noise` and the devices' status nibbles, as the rig decoded them
(/rig/sensors) against the plant's truth (/plant/truth) of a lockstep run's log."""
import numpy as np
import pytest

from rig.can.dbc import STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED
from rig.log import read_log
from rig.session import Session

from support.configs import rig_config_with

# the rig armed and standing still for 1.5 s: the true speeds stay near zero
STILL = "name: still\nsteps:\n  - hold: 1.5\n"
NOISE = {"omega_p": 0.5}
OMEGA_RES = 0.02                 # SHAFT_SPEED resolution [rad/s] (configs/empact.dbc)


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    path = tmp_path_factory.mktemp("seq") / "still.yaml"
    path.write_text(STILL)
    return path


def _run(tmp_path, seq, seed=7, inject=(), name="run"):
    cfg = rig_config_with(tmp_path, f"{name}.yaml", sim={"noise": NOISE, "seed": seed})
    log = tmp_path / f"{name}.mcap"
    res = Session(str(seq), fast=True, log=log, config=str(cfg), inject=list(inject)).run()
    rows = {"/rig/sensors": {}, "/plant/truth": {}}
    for topic, t_ns, m in read_log(log, topics=tuple(rows)):
        rows[topic][t_ns] = m
    both = sorted(set(rows["/rig/sensors"]) & set(rows["/plant/truth"]))
    return res, [(t * 1e-9, rows["/rig/sensors"][t], rows["/plant/truth"][t]) for t in both]


def test_sensor_noise_has_its_configured_std_and_is_seeded(tmp_path, still):
    res, rows = _run(tmp_path, still)
    assert res.ok, res.reason
    err = np.array([s["omega_p"] - tr["omega_p"] for _, s, tr in rows[10:]])
    sigma = NOISE["omega_p"]
    assert len(err) > 1000
    assert err.std() == pytest.approx(sigma, rel=0.15)
    assert abs(err.mean()) < 4 * sigma / len(err) ** 0.5
    # a key without noise is the true value to the signal's resolution
    assert all(abs(s["omega_s"] - tr["omega_s"]) <= OMEGA_RES / 2 + 1e-9 for _, s, tr in rows)
    again = _run(tmp_path, still, name="again")[1]
    assert [s["omega_p"] for _, s, _ in again] == [s["omega_p"] for _, s, _ in rows]
    other = _run(tmp_path, still, seed=8, name="other")[1]
    assert [s["omega_p"] for _, s, _ in other] != [s["omega_p"] for _, s, _ in rows]


def test_status_nibbles_follow_the_devices(tmp_path, still):
    """A tripped inverter reports fault + tripped (0x6) in its nibble from its next
    feedback frame on (200 Hz); the other devices report enabled until the rig's stop
    disables them."""
    res, rows = _run(tmp_path, still, inject=["amp_trip_INV_D@0.5"])
    assert not res.ok and "amplifier d tripped" in res.reason
    d = [(t, s["d_status"]) for t, s, _ in rows if t > 0.2]
    before = [v for t, v in d if t < 0.5]
    assert before and set(before) == {STATUS_ENABLED}
    first = next(t for t, v in d if v != STATUS_ENABLED)
    assert 0.5 <= first <= 0.5 + 0.005 + 0.001
    assert {v for t, v in d if t >= first} == {STATUS_FAULT | STATUS_TRIPPED}
    others = next(s for t, s, _ in rows if t >= first)
    assert others["mp_status"] == others["ms_status"] == others["l_status"] == STATUS_ENABLED
    said = [m["text"] for _, _, m in read_log(tmp_path / "run.mcap", topics=("/sim/events",))]
    assert "INV_D: tripped (injected fault), torque off" in said, said
