"""What the simulated devices do besides physics: enable, limits, watchdogs, sensor noise.

The real amplifiers and inverters react when their command frame or the controller
heartbeat stops (a rig whose controller died must not keep driving, and must not unclamp
the belt under torque either): each device takes its configured lost-link reaction
(configs/rig.yaml `sim.lost_link`, LOST_LINK_REACTIONS):

  torque_off    torque off at once (the inverters: the driveline torque goes)
  hold          the device's own position loop holds the motor angle it had (the primary
                servo: the ratio stays where it was); ``hold_torque``, gains in
                `sim.hold`
  keep_torque   the last torque reference stays applied (the secondary servo: the belt
                stays clamped; the paper's friction holds the spindle, 0.4 N m is within
                M_s's 0.6 N m continuous rating)

A reacting device ignores further torque commands; a valid command with its enable signal
0 (the rig's release) ends the reaction (torque off), and only a fresh enable edge
re-enables it, as after a trip. Status nibble (configs/empact.dbc): bit 0 enabled (torque
applied), bit 1 fault, bit 2 tripped, bit 3 watchdog (the lost-link reaction ran); a
device that holds or keeps its torque reports enabled + watchdog (0x9), one that dropped
it fault + watchdog (0xA). The sensors add noise from `sim.noise`; quantisation is the
DBC scaling itself.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plant.config import Section

ENABLED, FAULT, TRIPPED, WATCHDOG = 1, 2, 4, 8

# device -> (command frame it obeys, enable signal, torque signal)
DEVICES = {
    "AMP_P": ("SERVO_CMD", "en_mp", "T_mp"),
    "AMP_S": ("SERVO_CMD", "en_ms", "T_ms"),
    "INV_D": ("INV_CMD", "en_d", "T_d"),
    "INV_L": ("INV_CMD", "en_l", "T_l"),
}
HEARTBEAT = "RIG_HEARTBEAT"
STATUS_SIGNAL = {"AMP_P": "mp_status", "AMP_S": "ms_status", "INV_D": "d_status",
                 "INV_L": "l_status"}
NOISE_BLOCK = 1024   # cycles of sensor noise drawn at once (one numpy call, not one per value)
LOST_LINK_REACTIONS = ("torque_off", "hold", "keep_torque")
# the belt-safe defaults: inverters torque off, primary servo holds the ratio, secondary
# servo keeps clamping
DEFAULT_LOST_LINK = {"AMP_P": "hold", "AMP_S": "keep_torque", "INV_D": "torque_off",
                     "INV_L": "torque_off"}
NOISY = ("omega_p", "omega_s", "T_in", "T_ds", "T_lm", "omega_mp", "omega_ms", "omega_d",
         "omega_l", "theta_mp", "theta_ms", "theta_d", "theta_l")


@dataclass(frozen=True)
class HoldConfig:
    """configs/rig.yaml `sim.hold`: the device's own position loop in the ``hold``
    reaction (a PD on the motor angle; the defaults are the ratio loop's PD of
    configs/controllers.yaml: about 6 Hz, damping 0.9 with J_mp)."""
    kp: float = 0.5            # N m/rad
    kd: float = 0.025          # N m s/rad
    T_max: float = 3.5         # N m, at most this torque (M_p's continuous rating)

    @classmethod
    def from_section(cls, sec: Section) -> "HoldConfig":
        kp = sec.number("kp", unit="N m/rad", min=0.0, default=cls.kp)
        kd = sec.number("kd", unit="N m s/rad", min=0.0, default=cls.kd)
        t_max = sec.number("T_max", unit="N m", positive=True, default=cls.T_max)
        sec.done()
        return cls(kp, kd, t_max)


def hold_torque(cfg: HoldConfig, theta_ref: float, theta: float, omega: float) -> float:
    """The torque of a drive's position hold [N m]: PD on the motor angle towards
    ``theta_ref`` [rad] with the measured speed ``omega`` [rad/s], limited to T_max."""
    T = cfg.kp * (theta_ref - theta) - cfg.kd * omega
    return T if -cfg.T_max <= T <= cfg.T_max else (cfg.T_max if T > 0 else -cfg.T_max)


@dataclass(frozen=True)
class SimConfig:
    """configs/rig.yaml `sim:`."""
    device_watchdog_s: float = 0.020
    noise: dict = field(default_factory=dict)
    seed: int = 1
    lost_link: dict = field(default_factory=lambda: dict(DEFAULT_LOST_LINK))
    hold: HoldConfig = field(default_factory=HoldConfig)

    @classmethod
    def from_section(cls, sec: Section) -> "SimConfig":
        wd = sec.number("device_watchdog_ms", unit="ms", min=1, max=1000, default=20.0)
        noise_sec = sec.section("noise", default_empty=True)
        noise = {}
        for key in noise_sec.keys():
            if key not in NOISY:
                raise noise_sec.error(key, f"no noise model for '{key}' (known: {', '.join(NOISY)})")
            noise[key] = noise_sec.number(key, min=0.0)
        noise_sec.done()
        seed = sec.integer("seed", min=0, default=1)
        lost_link = lost_link_from_section(sec.section("lost_link", default_empty=True))
        hold = HoldConfig.from_section(sec.section("hold", default_empty=True))
        sec.done()
        return cls(device_watchdog_s=wd / 1000.0, noise=noise, seed=seed,
                   lost_link=lost_link, hold=hold)


def lost_link_from_section(sec: Section) -> dict[str, str]:
    """`sim.lost_link`: device -> reaction (LOST_LINK_REACTIONS); a device not named
    keeps its belt-safe default (DEFAULT_LOST_LINK)."""
    out = dict(DEFAULT_LOST_LINK)
    for name in sec.keys():
        if name not in DEVICES:
            raise sec.error(name, f"unknown device '{name}' (devices: {', '.join(DEVICES)})")
        out[name] = sec.string(name, choices=LOST_LINK_REACTIONS)
    sec.done()
    return out


@dataclass
class Device:
    name: str
    enabled: bool = False         # torque applied (commanded, held or kept)
    tripped: bool = False
    watchdog: bool = False        # the lost-link reaction ran (until an enable edge)
    last_enable_cmd: bool = False
    enabled_at: float = 0.0       # a device's watchdog runs from its enable
    torque_ref: float = 0.0
    reaction: str = "torque_off"  # what a lost link does (LOST_LINK_REACTIONS)
    theta_key: str = ""           # its motor angle and speed in the sensor values
    omega_key: str = ""
    holding: bool = False         # in the hold reaction: torque from hold_torque
    theta_hold: float = 0.0       # rad, the angle held

    @property
    def reacting(self) -> bool:
        """Torque still applied by the lost-link reaction (hold or keep_torque)."""
        return self.watchdog and self.enabled

    @property
    def status(self) -> int:
        return ((ENABLED if self.enabled else 0)
                | (FAULT if self.tripped or (self.watchdog and not self.enabled) else 0)
                | (TRIPPED if self.tripped else 0) | (WATCHDOG if self.watchdog else 0))


class SimDevices:
    """The four drives and the sensors; fed with decoded commands and their arrival times."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.devices = {}
        for name in DEVICES:
            prefix = STATUS_SIGNAL[name].removesuffix("_status")
            self.devices[name] = Device(name, reaction=cfg.lost_link.get(name, "torque_off"),
                                        theta_key=f"theta_{prefix}",
                                        omega_key=f"omega_{prefix}")
        self._sensed: dict = {}                      # the last true sensor values (hold)
        self.last_valid: dict[str, float] = {}       # frame name -> time of last valid frame
        self.rng = np.random.Generator(np.random.PCG64(cfg.seed))
        self.events: list[str] = []                  # drained by the node each cycle
        # prepared once for the per-cycle calls (same order as DEVICES and cfg.noise)
        self._obeying = {frame: tuple((self.devices[name], en, tq)
                                      for name, (f, en, tq) in DEVICES.items() if f == frame)
                         for frame, _, _ in DEVICES.values()}
        self._watched = tuple((self.devices[name], frame) for name, (frame, _, _) in DEVICES.items())
        self._watched_frames = tuple(sorted({frame for _, frame in self._watched}))
        self._noise = tuple((key, sigma) for key, sigma in cfg.noise.items() if sigma > 0.0)
        self._sigma = np.array([sigma for _, sigma in self._noise])
        self._draws: list = []                       # rows of noise not used yet (reversed)
        self._status = tuple((sig, self.devices[name]) for name, sig in STATUS_SIGNAL.items())
        self.status_values: dict[str, int] = {}      # status nibbles, kept by _refresh()
        self._refresh()

    def _refresh(self) -> None:
        """The status nibbles after any change of a device's state (feedback reads them
        every cycle, the state changes a few times a run)."""
        for sig, dev in self._status:
            self.status_values[sig] = dev.status
        self._holders = tuple(dev for dev in self.devices.values() if dev.holding)

    def command(self, frame: str, values: dict, t: float) -> None:
        """A valid (checksum and counter passed) command frame arrived at time t."""
        self.last_valid[frame] = t
        changed = False
        for dev, en_sig, tq_sig in self._obeying.get(frame, ()):
            en = bool(values.get(en_sig, 0))
            if dev.reacting:
                # the lost-link reaction ignores commands; the rig's release ends it
                if not en:
                    dev.enabled = dev.holding = False
                    dev.torque_ref = 0.0
                    self.events.append(f"{dev.name}: released by the rig, torque off")
                    changed = True
                dev.last_enable_cmd = en
                continue
            if en and not dev.last_enable_cmd:          # enable edge re-arms a device
                if dev.watchdog or dev.tripped:
                    self.events.append(f"{dev.name}: re-enabled after "
                                       f"{'watchdog' if dev.watchdog else 'trip'}")
                dev.watchdog = dev.tripped = False
                dev.enabled_at = t
                changed = True
            dev.last_enable_cmd = en
            enabled = en and not (dev.watchdog or dev.tripped)
            if enabled != dev.enabled:
                dev.enabled = enabled
                changed = True
            dev.torque_ref = float(values.get(tq_sig, 0.0)) if enabled else 0.0
        if changed:
            self._refresh()

    def trip(self, name: str, reason: str) -> None:
        """Hardware protection fired (fault injection: amplifier trip)."""
        dev = self.devices[name]
        if not dev.tripped:
            dev.tripped, dev.enabled, dev.torque_ref, dev.holding = True, False, 0.0, False
            self.events.append(f"{name}: tripped ({reason}), torque off")
            self._refresh()

    def check_watchdogs(self, t: float) -> None:
        """No valid command or heartbeat for device_watchdog_s: each device's lost-link
        reaction and an event."""
        limit = self.cfg.device_watchdog_s
        last_valid = self.last_valid
        hb = last_valid.get(HEARTBEAT)
        # every frame a device watches is fresh: no device can be over its limit (its
        # ages below run from the later of the frame and its enable)
        fresh = hb is not None and t - hb <= limit
        for frame in self._watched_frames:
            if not fresh:
                break
            stamp = last_valid.get(frame)
            fresh = stamp is not None and t - stamp <= limit
        if fresh:
            return
        for dev, cmd_frame in self._watched:
            if not dev.enabled or dev.watchdog:
                continue
            since = dev.enabled_at
            hb_age = t - (hb if hb is not None and hb > since else since)
            cmd = last_valid.get(cmd_frame)
            cmd_age = t - (cmd if cmd is not None and cmd > since else since)
            if cmd_age > limit or hb_age > limit:
                what = cmd_frame if cmd_age > limit else HEARTBEAT
                age = max(cmd_age, hb_age) if cmd_age > limit and hb_age > limit else (
                    cmd_age if cmd_age > limit else hb_age)
                self.events.append(f"watchdog: {dev.name} no valid {what} for "
                                   f"{age * 1e3:.0f} ms (limit {limit * 1e3:.0f} ms), "
                                   f"{self._react(dev)}")
                self._refresh()

    def _react(self, dev: Device) -> str:
        """Take ``dev``'s lost-link reaction; says what it did."""
        dev.watchdog = True
        if dev.reaction == "keep_torque":
            return f"keeps its last torque {dev.torque_ref:.4g} N m"
        if dev.reaction == "hold" and dev.theta_key in self._sensed:
            dev.holding = True
            dev.theta_hold = self._sensed[dev.theta_key]
            return f"holds {dev.theta_key} = {dev.theta_hold:.4g} rad"
        dev.enabled, dev.torque_ref = False, 0.0
        return "torque off"

    def torques(self) -> tuple[float, float, float, float]:
        d = self.devices
        for dev in self._holders:
            s = self._sensed
            dev.torque_ref = hold_torque(self.cfg.hold, dev.theta_hold, s[dev.theta_key],
                                         s[dev.omega_key])
        return (d["AMP_P"].torque_ref, d["AMP_S"].torque_ref, d["INV_D"].torque_ref,
                d["INV_L"].torque_ref)

    def feedback(self, sensors: dict) -> dict:
        """Sensor values as the devices report them: noise added, status nibbles set.
        The noise (normal, sigma from config, seeded: the same sequence every run) is
        drawn NOISE_BLOCK cycles at a time. The true values are kept for the drives' own
        position loops (the hold reaction)."""
        self._sensed = sensors
        out = dict(sensors)
        if self._noise:
            draws = self._draws
            if not draws:
                block = self.rng.standard_normal((NOISE_BLOCK, len(self._noise))) * self._sigma
                draws.extend(reversed(block.tolist()))
            for (key, _), e in zip(self._noise, draws.pop()):
                if key in out:
                    out[key] += e
        out.update(self.status_values)
        return out
