"""Replay the plant on a log: the logged actuator commands drive the model, simulated and
logged measurements are compared channel by channel (the paper's Figure 8 validation).

Input: the command frames the rig sent (/can/tx: SERVO_CMD, INV_CMD, RIG_HEARTBEAT, exact
hex), received by the simulator node's device side (rig.sim.node.SimNode on a feed
instead of a bus): the DBC decoding, the enable edges, the hold of a torque between
frames (INV_CMD comes every 5 ms), the device watchdogs and their lost-link reactions
are the simulator's own, so the plant gets the torques the devices applied (a device
that holds its position on a lost link does so on the logged motion). Not the amplifier feedback T_mp_act...:
the model contains the amplifiers (plant/actuators.py), whose input is the reference,
and their feedback is what is validated here. Noise is off (configs/rig.yaml sim.noise
is what the simulated rig added to ITS measurements).

Two parts, so that a fit (rig identify) drives the model many times from one reading:
``command_cycles`` runs the log through the devices (the torques they apply depend on
the frames only, not on the model) and ``PlantDrive`` steps the plant with them and
reads its sensors through the Estimator; replay_plant joins the two cycle by cycle.
``PlantDrive(follow=...)`` can make the servos follow a logged motion (rig identify's
way of keeping an open-loop model on the log's path); replay_plant never does.

Start: plant.model.Plant at rest in equilibrium at the logged ratio and primary speed:
the first /plant/truth (r_g, omega_p) of a simulated-rig log, else the first
/rig/sensors (r_g estimated from theta_mp, omega_p) of a real one.

Timing: the measurements the rig logged at cycle k were taken before its commands of
cycle k (lockstep: the node publishes, the rig runs, the node applies them for one
step), so the model's state after k steps is compared with the cycle logged at
t_0 + k dt; cycles the rig missed (stalls: no log) are steps without new frames, as
the devices saw them.

Compared (simulated vs logged, on each cycle where the frame carrying the signal
arrived: between frames the rig holds the last value, up to 9 ms old for the 100 Hz
torques): r_g and nu through the controllers' Estimator with the log's parameters
(the measured r_g is that estimate from theta_mp, so both sides are the same function
of their sensors), omega_p, omega_s, the servo torques T_mp, T_ms (the amplifiers'
T_mp_act, T_ms_act), T_in, T_ds and the inverter torques T_d, T_l (T_d_act, T_l_act).
Slip only while the logged |omega_p| is at least
limits.nu.omega_min (10 rad/s), as the supervisor judges it: near standstill the
regularised estimate is sensor noise over a vanishing speed.
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

from controllers.estimate import Estimator
from plant.kinematics import Kinematics
from plant.model import Actuation, Plant, PlantError
from rig.can.endpoint import Endpoint
from rig.errors import UserError
from rig.replay.logfile import Frame, ReplayLog, fmt_t as _t
from rig.replay.progress import NoProgress
from rig.replay.stats import Compare, Decimator
from rig.sim.node import SimNode

__all__ = ["replay_plant", "CHANNELS", "initial_state", "command_cycles", "PlantDrive"]

# report name -> (/rig/sensors field, the signal whose frame makes it new)
CHANNELS = (("r_g", "r_g", "theta_mp"), ("nu", "nu", "omega_s"),
            ("omega_p", "omega_p", "omega_p"), ("omega_s", "omega_s", "omega_s"),
            ("T_mp", "T_mp_act", "T_mp_act"), ("T_ms", "T_ms_act", "T_ms_act"),
            ("T_in", "T_in", "T_in"), ("T_ds", "T_ds", "T_ds"),
            ("T_d", "T_d_act", "T_d_act"), ("T_l", "T_l_act", "T_l_act"))
TOPICS = ("/can/rx", "/can/tx", "/rig/sensors")
# Figure 8 panels (rig.commands.plot.figure8): measured /rig/sensors keys
_PLOT_KEYS = ("r_g", "nu", "T_mp_act", "T_ms_act", "T_in", "T_s_est", "omega_p", "omega_s")


class _Feed:
    """Stands in for the node's bus: ``recv_all`` hands over the frames of one cycle."""

    def __init__(self):
        self.frames: list = []
        self.counts = {"rx": 0, "tx": 0}

    def recv_all(self, limit=None):
        out, self.frames = self.frames, []
        return out

    def send_all(self, msgs):
        return []

    def events(self):
        return []


def initial_state(log: ReplayLog) -> tuple[float, float, str]:
    """(r_g, omega_p [rad/s], where from): the first /plant/truth, else the first
    /rig/sensors (its r_g estimate, from theta_mp)."""
    reader = log.reader()
    first = None
    it = reader.messages(("/plant/truth", "/rig/sensors"))
    try:
        for topic, t_ns, m in it:
            if topic == "/plant/truth":
                return _num(m.get("r_g"), "r_g"), _num(m.get("omega_p"), "omega_p"), \
                    "first /plant/truth"
            if first is None:
                first = (t_ns, m)
            elif t_ns != first[0]:
                break           # no truth with the first measurements: a real rig's log
    finally:
        it.close()
    if first is None:
        raise UserError(f"{log.path}: no /rig/sensors or /plant/truth message: nothing to "
                        "start the plant from")
    m = first[1]
    r_g = m.get("r_g")
    if r_g is None and m.get("theta_mp") is not None:
        r_g = Estimator(Kinematics(log.params), log.params).ratio(
            m["theta_mp"], m.get("theta_ms"), m.get("T_mp_act") or 0.0,
            m.get("T_ms_act") or 0.0)
    return _num(r_g, "r_g"), _num(m.get("omega_p") or 0.0, "omega_p"), "first /rig/sensors"


def _renewed_by(rig_ep, can_cfg) -> tuple:
    """((rx frame name, ((CHANNELS index, is slip), ...)), ...): a measurement is compared
    on the cycles the rig accepted a frame carrying it (a 100 Hz torque frame is held for
    10 cycles in between, the held value up to 9 ms old; a rejected frame renews
    nothing)."""
    db = can_cfg.db
    out: dict = {}
    frames = [db.frame(n) for n in rig_ep.rx_frames]
    for i, (name, key, signal) in enumerate(CHANNELS):
        for f in frames:
            if signal in f.keys:
                out.setdefault(f.name, []).append((i, key == "nu"))
                break
    return tuple((name, tuple(v)) for name, v in out.items())


def _num(x, key: str) -> float:
    if x is None or not math.isfinite(float(x)):
        raise UserError(f"initial {key} in the log is not a number: cannot start the plant")
    return float(x)


class _Torques:
    """Stands in for the plant inside the simulator node: keeps the torques its devices
    apply at each step (T_mp, T_ms, T_d, T_l references as plant.model.Actuation), which
    depend on the frames, the enable edges and the watchdogs only, not on the model."""

    def __init__(self):
        self.steps: list = []

    def step(self, a) -> None:
        self.steps.append(a)

    def take(self) -> list:
        out, self.steps = self.steps, []
        return out


class _HeldMotion:
    """The motion a device's own position loop (the lost-link reaction 'hold',
    rig.sim.devices) sees: the logged motor angle and speed of the devices that hold, the
    last finite value of each (a stall of the rig logs none), handed to the devices as
    their sensor feedback. So the torque such a device applies is its loop on the logged
    motion, a function of the log as the other devices' torques are, not of the model."""

    def __init__(self, devices):
        self.devices = devices
        self.keys = tuple(k for d in devices.devices.values() if d.reaction == "hold"
                          for k in (d.theta_key, d.omega_key))
        self.values: dict = {}

    def see(self, m: dict) -> None:
        if not self.keys:
            return
        values = self.values
        for k in self.keys:
            v = m.get(k)
            if v is not None and math.isfinite(v):
                values[k] = v
        self.devices.feedback(values)


def command_cycles(log: ReplayLog, params, r_g0: float, notes: list):
    """The log's cycles as the simulated devices saw them, one per /rig/sensors message:
    yields (t [s], the logged /rig/sensors message, the CHANNELS indices this cycle's
    accepted frames renewed, the Actuations of the steps before this cycle's
    measurement). The devices are the simulator node's own (module docstring: the DBC
    decoding, the enable edges, the hold of a torque between frames, the watchdogs and
    their lost-link reactions, a position hold on the logged motion: _HeldMotion);
    a damaged log ends the cycles with a line in ``notes``; the log's problems go to
    ``log.problems`` when the cycles end."""
    rc, dt = log.rig, log.dt
    feed = _Feed()
    quiet = dataclasses.replace(rc.sim, noise={})     # the log's devices, without noise
    try:
        dev = SimNode(rc.can, quiet, params, feed, dt=dt, r_g0=r_g0)
    except ValueError as exc:
        raise UserError(f"cannot start the plant at r_g = {r_g0:g}: {exc}") from None
    torques = _Torques()
    dev.plant = torques
    held = _HeldMotion(dev.devices)
    rig_ep = Endpoint.rig(rc.can, dt)        # the rig's side: which frames it accepted
    rx_time = rig_ep.rx_time
    renewed_by = _renewed_by(rig_ep, rc.can)
    nu_omega_min = rc.limits.nu_omega_min
    rx: list = []
    reader = log.reader()
    problems = reader.problems
    seen = 0
    tx: list = []
    add_frame = tx.append
    fromhex = bytes.fromhex
    dt_ns = round(dt * 1e9)
    t0 = None
    t = None
    try:
        for topic, t_ns, m in reader.messages(TOPICS):
            if topic == "/can/rx":
                rx.append(Frame(m["timestamp"], m["arbitration_id"], m["is_extended_id"],
                                m["is_fd"], m["dlc"], fromhex(m["data"])))
                continue
            if topic == "/can/tx":
                add_frame(Frame(m["timestamp"], m["arbitration_id"], m["is_extended_id"],
                                m["is_fd"], m["dlc"], fromhex(m["data"])))
                continue
            # /rig/sensors: the cycle's measurements, logged after its commands went out
            if len(problems) != seen:
                seen = len(problems)
                notes.append(f"the log is damaged before t = {_t(t)} s ({problems[-1]}): the "
                             "commands after it are incomplete, the replay ends there")
                break
            if t0 is None:
                t0 = t_ns
            target = (t_ns - t0 + dt_ns // 2) // dt_ns
            frames, tx = tx, []
            add_frame = tx.append
            while dev.k < target:                # cycles the rig missed: no new frames
                dev.receive(dev.t)
                dev.advance()
            t = (t_ns - t0) / 1e9
            rig_ep.ingest(rx, t)
            rx.clear()
            renewed = []
            for frame, rows in renewed_by:       # the channels a frame of this cycle renewed
                if rx_time[frame] != t:
                    continue
                for i, slip in rows:
                    if slip and not abs(m.get("omega_p") or 0.0) >= nu_omega_min:
                        continue                 # slip is not defined near standstill
                    renewed.append(i)
            yield t, m, renewed, torques.take()
            held.see(m)
            feed.frames = frames
            dev.receive(dev.t)
            dev.advance()
    finally:
        log.take_problems(reader)


class PlantDrive:
    """The model as a replay drives it: plant.model.Plant with ``params``, at rest in
    equilibrium at r_g0 and omega_p0 (module docstring: Start), stepped with the devices'
    torques, its true sensor values (noise off) through the rig's Estimator with the log's
    parameters ``est_params`` (r_g, nu, T_s_est as the rig computed them from its
    sensors). A model that fails (plant.model.PlantError) stops where it failed: its
    last state is what is compared from there, ``failed`` says why."""

    def __init__(self, params, est_params, dt: float, r_g0: float, omega_p0: float,
                 follow: tuple | None = None, band: tuple = (0.0, 0.0, 0.0, 0.0)):
        try:
            self.plant = Plant(params, dt=dt, r_g=r_g0, omega_p=omega_p0)
        except ValueError as exc:
            raise UserError(f"cannot start the plant at r_g = {r_g0:g}, omega_p = "
                            f"{omega_p0:g} rad/s: {exc}") from None
        self.est = Estimator(Kinematics(est_params), est_params)
        self.failed: str | None = None
        self.follow = follow
        self.band = band
        self._servo = (0.0, 0.0, 0.0, 0.0)

    def advance(self, steps, ref=None) -> None:
        """One plant step per Actuation of ``steps``. With ``follow`` = (K_p, K_d of M_p,
        K_p, K_d of M_s) [N m/rad, N m s/rad] and ``ref`` = the logged (theta_mp, omega_mp,
        theta_ms, omega_ms) of the cycle the steps start from, each servo torque gets
        K_p e_theta + K_d e_omega on top of the logged one, e the model's lag behind the
        logged motion beyond ``band`` (the sensors' resolution: within it the model
        follows already, and a correction would only add the sensors' rounding): the
        servos follow the logged motion, the added torque is the model's error."""
        if self.failed is not None:
            return
        if ref is not None and self.follow is not None:
            k1, d1, k2, d2 = self.follow
            b = self.band
            e = [r - m for r, m in zip(ref, self._servo)]
            e = [x - q if x > q else (x + q if x < -q else 0.0) for x, q in zip(e, b)]
            u1 = k1 * e[0] + d1 * e[1]
            u2 = k2 * e[2] + d2 * e[3]
            if u1 or u2:
                steps = [Actuation(a.T_mp + u1, a.T_ms + u2, a.T_d, a.T_l) for a in steps]
        step = self.plant.step
        try:
            for a in steps:
                step(a)
        except PlantError as exc:
            self.failed = str(exc)

    def sensors(self) -> dict:
        """The plant's /rig/sensors-like values now, with the estimates r_g, nu, T_s_est."""
        sen = self.plant.sensors
        if self.follow is not None:
            self._servo = (sen["theta_mp"], sen["omega_mp"], sen["theta_ms"], sen["omega_ms"])
        e = self.est.update(sen)
        sen["r_g"], sen["nu"], sen["T_s_est"] = e.r_g, e.nu, e.T_s
        return sen


def replay_plant(log: ReplayLog | str, params=None, params_label: str | None = None,
                 plot: str | Path | None = None, progress=None, max_points: int = 4000) -> dict:
    """Drive the model with the logged commands and compare; returns the report
    (docs/replay.md). ``params``: plant.params.PlantParams to try (default the log's);
    ``plot``: a PNG path for Figure 8 (measurement solid, simulation dashed)."""
    if not isinstance(log, ReplayLog):
        log = ReplayLog(log)
    log.require(("/can/tx", "/rig/sensors"), "drive the plant with the logged commands")
    progress = progress or NoProgress()
    p = params if params is not None else log.params
    r_g0, omega_p0, start_from = initial_state(log)
    notes = list(log.notes)
    cycles_in = command_cycles(log, p, r_g0, notes)
    drive = PlantDrive(p, log.params, log.dt, r_g0, omega_p0)
    stats = [Compare() for _ in CHANNELS]
    compared = tuple((key, s.add) for (_, key, _), s in zip(CHANNELS, stats))
    keep = Decimator(max_points) if plot else None
    cycles = 0
    isfinite = math.isfinite
    wall0 = time.perf_counter()
    for t, m, renewed, steps in cycles_in:
        drive.advance(steps)
        sen = drive.sensors()
        for i in renewed:
            key, add = compared[i]
            y = m.get(key)
            x = sen[key]
            if y is not None and isfinite(x):
                add(x, y, t)
        if keep is not None:
            keep.add((t, tuple(m.get(k) for k in _PLOT_KEYS), tuple(sen[k] for k in _PLOT_KEYS)))
        cycles += 1
        if not cycles & 255:
            progress.update(t)
    wall = time.perf_counter() - wall0
    progress.close()
    if cycles == 0:
        notes.append("no /rig/sensors message: nothing compared")
    if drive.failed is not None:
        notes.append(f"the model failed ({drive.failed}): its last state is compared from "
                     "there on")
    report = {
        "channels": {name: s.result() for (name, _, _), s in zip(CHANNELS, stats)},
        "cycles": cycles,
        "start": {"r_g": r_g0, "omega_p": omega_p0, "from": start_from},
        "params": "log" if params is None else (params_label or "given"),
        "log_seconds": cycles * log.dt,
        "wall_seconds": wall,
        "problems": list(log.problems),
        "notes": notes,
    }
    if plot and keep is not None and keep.rows:
        _figure(keep.rows, Path(plot), log)
        report["plot"] = str(plot)
    return report


def _figure(rows: list, out: Path, log: ReplayLog) -> None:
    """Figure 8 by rig plot's own figure code: the logged measurement in the measured slot
    (solid), the simulation in its simulated slot (dashed: r_g, nu, and in panel (e) the
    simulated T_in and T_ds / final drive as T_p, T_s), and ``sim=`` the simulated
    /rig/sensors keys, dashed on every panel."""
    import numpy as np
    from rig.commands.plot import figure8

    t = np.array([r[0] for r in rows])

    def col(i, j):
        return np.array([np.nan if r[i][j] is None else r[i][j] for r in rows], dtype=float)

    measured = {"log_t": t}
    simulated = {"log_t": t}
    for j, key in enumerate(_PLOT_KEYS):
        measured[key] = col(1, j)
        simulated[key] = col(2, j)
    title = f"{Path(log.path).name}: plant replay (simulation dashed, measurement solid)"
    figure8({"/rig/sensors": measured}, out, title, sim=simulated)
