"""The devices of `rig replay --plant` (rig.replay.plant.command_cycles): the torques the
simulated devices apply to the model come from the log alone, including a device's
lost-link reaction when the rig stalled (no frame, no heartbeat for longer than the
devices' watchdog). The primary servo's 'hold' reaction (configs/rig.yaml sim.lost_link)
is its own position loop on the logged motion, not a dropped torque."""
from __future__ import annotations

import pytest

from rig.replay import ReplayLog
from rig.replay.plant import command_cycles, initial_state
from rig.sim.devices import hold_torque
from support.identify import log_copy
from support.replay import sim_log

STALL = (2.0, 2.06)      # s after the first cycle: 60 ms mid-shift (omega_mp ~ 30 rad/s)


@pytest.fixture(scope="module")
def stalled(tmp_path_factory):
    """The replay tests' log with the rig silent for STALL, its cycles through the devices."""
    out = tmp_path_factory.mktemp("stall") / "stalled.mcap"
    log = ReplayLog(str(log_copy(sim_log(tmp_path_factory), out, drop_between=STALL)))
    r_g0, _, _ = initial_state(log)
    notes: list = []
    cycles = list(command_cycles(log, log.params, r_g0, notes))
    return log, cycles, notes


def test_a_stall_longer_than_the_watchdog_gives_each_device_its_lost_link_reaction(stalled):
    log, cycles, notes = stalled
    sim = log.rig.sim
    assert sim.lost_link["AMP_P"] == "hold" and sim.lost_link["AMP_S"] == "keep_torque"
    i = next(i for i, (_, _, _, steps) in enumerate(cycles) if len(steps) > 1)
    before, after = cycles[i - 1], cycles[i]
    assert STALL[0] <= before[0] + log.dt and after[0] >= STALL[1] - log.dt
    m = before[1]                                 # the last cycle the rig logged
    steps = after[3]
    assert len(steps) >= round((STALL[1] - STALL[0]) / log.dt)
    first, last = steps[0], steps[-1]
    # within the watchdog the last commands still apply (the load motor's torque on);
    # past it the inverters drop their torque, the clamping servo keeps its own, the
    # primary servo holds the angle it had, its loop braking the logged speed
    assert first.T_l != 0.0
    assert last.T_d == 0.0 and last.T_l == 0.0
    assert last.T_ms == first.T_ms != 0.0
    held = hold_torque(sim.hold, m["theta_mp"], m["theta_mp"], m["omega_mp"])
    assert abs(m["omega_mp"]) > 10.0 and abs(held) > 0.1
    assert last.T_mp == pytest.approx(held, rel=1e-12)
    # after the stall the logged motion drives the hold: the device's PD on what it saw
    m_next = after[1]
    nxt = cycles[i + 1][3][0]
    assert nxt.T_mp == pytest.approx(hold_torque(sim.hold, m["theta_mp"], m_next["theta_mp"],
                                                 m_next["omega_mp"]), rel=1e-12)
    assert not notes
