"""The simulator node's feedback (rig/sim): plant sensors with the seeded noise of
configs/rig.yaml `sim.noise` and the devices' status nibbles, as the rig decodes them."""
import statistics

import pytest

from plant.params import load_params
from rig.can.bus import open_bus, parse_bus_spec
from rig.can.endpoint import Endpoint
from rig.rigconfig import load_rig_config
from rig.sim.devices import SimConfig
from rig.sim.node import SimNode

RC = load_rig_config()
DT = 1e-3


def run_node(sim_cfg, cycles=400):
    """The node's frames as the rig decodes them, per cycle (no rig commands: the
    devices stay disabled and the plant at rest, so the true values stay put)."""
    spec = parse_bus_spec("sim")          # one private bus for both ends
    sim_bus = open_bus(spec, RC.can.bus, own_ids=Endpoint.devices(RC.can, DT).tx_ids)
    rig_bus = open_bus(spec, RC.can.bus, own_ids=Endpoint.rig(RC.can, DT).tx_ids)
    try:
        node = SimNode(RC.can, sim_cfg, load_params(), sim_bus, dt=DT, r_g0=0.5)
        rig = Endpoint.rig(RC.can, DT)
        rows = []
        for k in range(cycles):
            node.publish()
            rig.ingest(rig_bus.recv_all(), k * DT)
            rows.append(dict(rig.values))
            node.receive(node.t)
            node.advance()
        return node, rows
    finally:
        sim_bus.close()
        rig_bus.close()


def test_sensor_noise_has_its_configured_std_and_is_seeded():
    cfg = SimConfig(noise={"omega_p": 0.5, "T_ds": 2.0}, seed=7)
    node, rows = run_node(cfg)
    true = node.plant.sensors
    for key, sigma in cfg.noise.items():
        err = [r[key] - true[key] for r in rows[10:]]
        assert statistics.pstdev(err) == pytest.approx(sigma, rel=0.15), key
        assert abs(statistics.mean(err)) < 4 * sigma / len(err) ** 0.5, key
    # a key without noise is the true value to the signal's resolution
    assert all(r["omega_s"] == pytest.approx(true["omega_s"], abs=0.01) for r in rows[10:])
    again = run_node(cfg)[1]
    assert [r["omega_p"] for r in again] == [r["omega_p"] for r in rows]
    other = run_node(SimConfig(noise=cfg.noise, seed=8))[1]
    assert [r["omega_p"] for r in other] != [r["omega_p"] for r in rows]


def test_status_nibbles_follow_the_devices():
    """A tripped amplifier reports fault + tripped (0x6) in its nibble; the others 0."""
    spec = parse_bus_spec("sim")
    sim_bus = open_bus(spec, RC.can.bus, own_ids=Endpoint.devices(RC.can, DT).tx_ids)
    rig_bus = open_bus(spec, RC.can.bus, own_ids=Endpoint.rig(RC.can, DT).tx_ids)
    try:
        node = SimNode(RC.can, SimConfig(), load_params(), sim_bus, dt=DT, r_g0=0.5)
        rig = Endpoint.rig(RC.can, DT)
        states = []
        for k in range(20):
            if k == 10:
                node.devices.trip("AMP_P", "test")
            node.publish()
            rig.ingest(rig_bus.recv_all(), k * DT)
            states.append((rig.values["mp_status"], rig.values["ms_status"]))
            node.receive(node.t)
            node.advance()
    finally:
        sim_bus.close()
        rig_bus.close()
    assert states[:10] == [(0, 0)] * 10 and states[10:] == [(0x6, 0)] * 10
    assert any("AMP_P: tripped (test), torque off" in e for e in node.events)
