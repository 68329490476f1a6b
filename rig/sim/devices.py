"""What the simulated devices do besides physics: enable, limits, watchdogs, sensor noise.

The real amplifiers and inverters switch torque off when their command frame or the
controller heartbeat stops (a rig whose controller died must not keep driving), report
their state in a status nibble (bit 0 enabled, bit 1 fault, bit 2 tripped, bit 3
watchdog: see configs/empact.dbc) and only come back on a fresh enable edge. The sensors
add noise from configs/rig.yaml `sim.noise`; quantisation is the DBC scaling itself.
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
NOISY = ("omega_p", "omega_s", "T_in", "T_ds", "T_lm", "omega_mp", "omega_ms", "omega_d",
         "omega_l", "theta_mp", "theta_ms", "theta_d", "theta_l")


@dataclass(frozen=True)
class SimConfig:
    """configs/rig.yaml `sim:`."""
    device_watchdog_s: float = 0.020
    noise: dict = field(default_factory=dict)
    seed: int = 1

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
        sec.done()
        return cls(device_watchdog_s=wd / 1000.0, noise=noise, seed=seed)


@dataclass
class Device:
    name: str
    enabled: bool = False
    tripped: bool = False
    watchdog: bool = False
    last_enable_cmd: bool = False
    enabled_at: float = 0.0       # a device's watchdog runs from its enable
    torque_ref: float = 0.0

    @property
    def status(self) -> int:
        return ((ENABLED if self.enabled else 0) | (FAULT if self.tripped or self.watchdog else 0)
                | (TRIPPED if self.tripped else 0) | (WATCHDOG if self.watchdog else 0))


class SimDevices:
    """The four drives and the sensors; fed with decoded commands and their arrival times."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.devices = {name: Device(name) for name in DEVICES}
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

    def command(self, frame: str, values: dict, t: float) -> None:
        """A valid (checksum and counter passed) command frame arrived at time t."""
        self.last_valid[frame] = t
        changed = False
        for dev, en_sig, tq_sig in self._obeying.get(frame, ()):
            en = bool(values.get(en_sig, 0))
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
            dev.tripped, dev.enabled, dev.torque_ref = True, False, 0.0
            self.events.append(f"{name}: tripped ({reason}), torque off")
            self._refresh()

    def check_watchdogs(self, t: float) -> None:
        """No valid command or heartbeat for device_watchdog_s: torque off and an event."""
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
            if not dev.enabled:
                continue
            since = dev.enabled_at
            hb_age = t - (hb if hb is not None and hb > since else since)
            cmd = last_valid.get(cmd_frame)
            cmd_age = t - (cmd if cmd is not None and cmd > since else since)
            if cmd_age > limit or hb_age > limit:
                what = cmd_frame if cmd_age > limit else HEARTBEAT
                age = max(cmd_age, hb_age) if cmd_age > limit and hb_age > limit else (
                    cmd_age if cmd_age > limit else hb_age)
                dev.watchdog, dev.enabled, dev.torque_ref = True, False, 0.0
                self.events.append(f"watchdog: {dev.name} no valid {what} for "
                                   f"{age * 1e3:.0f} ms (limit {limit * 1e3:.0f} ms), torque off")
                self._refresh()

    def torques(self) -> tuple[float, float, float, float]:
        d = self.devices
        return (d["AMP_P"].torque_ref, d["AMP_S"].torque_ref, d["INV_D"].torque_ref,
                d["INV_L"].torque_ref)

    def feedback(self, sensors: dict) -> dict:
        """Sensor values as the devices report them: noise added, status nibbles set.
        The noise (normal, sigma from config, seeded: the same sequence every run) is
        drawn NOISE_BLOCK cycles at a time."""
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
