"""The simulated DBC devices' lost-link reaction (rig/sim/devices.py, rig.yaml
sim.lost_link): per device torque_off, hold (the drive's own position loop) or
keep_torque, the belt-safe defaults, the release by the rig and the status nibbles.
The closed-loop figures (|nu| < 5 % in heartbeat_loss, bus_off, stall_long) are the fault
suite's (tests/test_faults_injected.py)."""
import pytest

from plant.config import ConfigError, Section
from rig.sim.devices import (DEFAULT_LOST_LINK, ENABLED, FAULT, WATCHDOG, HoldConfig,
                             SimConfig, SimDevices, hold_torque)

SENSORS = {"theta_mp": 10.0, "omega_mp": 0.0, "theta_ms": 3.0, "omega_ms": 0.0,
           "theta_d": 1.0, "omega_d": 100.0, "theta_l": 2.0, "omega_l": 90.0}
CMD = {"T_mp": 0.8, "T_ms": 0.4, "en_mp": True, "en_ms": True,
       "T_d": 80.0, "T_l": -60.0, "en_d": True, "en_l": True}


def running(cfg: SimConfig) -> SimDevices:
    """Every device enabled and commanded at t = 0, sensors seen, then silence."""
    devs = SimDevices(cfg)
    devs.feedback(dict(SENSORS))
    for frame in ("SERVO_CMD", "INV_CMD", "RIG_HEARTBEAT"):
        devs.command(frame, CMD, 0.0)
    assert devs.torques() == (0.8, 0.4, 80.0, -60.0)
    return devs


def test_defaults_are_belt_safe_and_shipped():
    assert DEFAULT_LOST_LINK == {"AMP_P": "hold", "AMP_S": "keep_torque",
                                 "INV_D": "torque_off", "INV_L": "torque_off"}
    assert SimConfig.from_section(Section.load("configs/rig.yaml").section("sim")).lost_link \
        == DEFAULT_LOST_LINK


def test_each_device_takes_its_reaction_after_its_watchdog():
    devs = running(SimConfig())
    devs.check_watchdogs(0.020)                 # not over the 20 ms limit yet
    assert not devs.events and devs.torques() == (0.8, 0.4, 80.0, -60.0)
    devs.check_watchdogs(0.021)
    T_mp, T_ms, T_d, T_l = devs.torques()
    assert T_mp == 0.0                          # holding where it is: no error, no speed
    assert T_ms == 0.4                          # keeps clamping
    assert (T_d, T_l) == (0.0, 0.0)             # torque off
    st = devs.status_values
    assert st["mp_status"] == st["ms_status"] == ENABLED | WATCHDOG
    assert st["d_status"] == st["l_status"] == FAULT | WATCHDOG
    text = "\n".join(devs.events)
    assert "AMP_P" in text and "holds theta_mp = 10 rad" in text
    assert "AMP_S" in text and "keeps its last torque 0.4 N m" in text
    assert text.count("torque off") == 2
    # the hold is a position loop on the angle at the loss: pushed away, it pushes back
    devs.feedback(dict(SENSORS, theta_mp=10.2, omega_mp=1.0))
    h = SimConfig().hold
    assert devs.torques()[0] == pytest.approx(-h.kp * 0.2 - h.kd * 1.0)


def test_reacting_devices_ignore_commands_until_the_rig_releases_them():
    devs = running(SimConfig())
    devs.check_watchdogs(0.05)
    devs.command("SERVO_CMD", dict(CMD, T_ms=0.0, T_mp=-2.0), 0.06)   # late commands
    assert devs.torques()[:2] == (0.0, 0.4)
    devs.command("SERVO_CMD", dict(CMD, en_mp=False, en_ms=False), 0.07)   # the release
    assert devs.torques() == (0.0, 0.0, 0.0, 0.0)
    assert devs.status_values["ms_status"] == FAULT | WATCHDOG
    assert not any(d.enabled for d in devs.devices.values())
    # a fresh enable edge re-arms the device, as after a trip
    devs.command("SERVO_CMD", CMD, 0.08)
    devs.command("RIG_HEARTBEAT", CMD, 0.08)
    assert devs.torques()[:2] == (0.8, 0.4)
    assert devs.status_values["ms_status"] == ENABLED


def test_torque_off_for_every_device_when_configured():
    cfg = SimConfig(lost_link=dict.fromkeys(DEFAULT_LOST_LINK, "torque_off"))
    devs = running(cfg)
    devs.check_watchdogs(0.05)
    assert devs.torques() == (0.0, 0.0, 0.0, 0.0)


def test_a_trip_drops_torque_whatever_the_reaction():
    devs = running(SimConfig())
    devs.check_watchdogs(0.05)
    devs.trip("AMP_S", "test")
    assert devs.torques()[1] == 0.0
    assert devs.status_values["ms_status"] & FAULT


def test_hold_torque_is_limited():
    h = HoldConfig(kp=1.0, kd=0.0, T_max=3.5)
    assert hold_torque(h, 0.0, -10.0, 0.0) == 3.5
    assert hold_torque(h, 0.0, 10.0, 0.0) == -3.5
    assert hold_torque(h, 1.0, 0.5, 0.0) == 0.5


@pytest.mark.parametrize("text, key", [
    ("lost_link: {AMP_X: hold}", "sim.lost_link.AMP_X"),
    ("lost_link: {AMP_S: brake}", "sim.lost_link.AMP_S"),
    ("hold: {kp: -1}", "sim.hold.kp"),
    ("hold: {T_max: 0}", "sim.hold.T_max"),
])
def test_bad_reaction_config_is_one_line(text, key):
    with pytest.raises(ConfigError) as e:
        SimConfig.from_section(Section.from_text(f"sim:\n  {text}\n", "rig.yaml").section("sim"))
    assert key in str(e.value) and "\n" not in str(e.value)
