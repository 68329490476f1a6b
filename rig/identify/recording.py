"""A rig log read once for identification: what the model needs to be driven again and
again, and the measurements to compare it with, held in memory.

Why: a fit evaluates the model a few hundred times on the same log. Reading the log,
decoding its frames and running the simulated devices (rig.replay.plant.command_cycles:
the same path as `rig replay --plant`) gives the same torques each time, since the
devices' torques depend on the frames, not on the model; so that is done once and each
evaluation only steps the plant (rig.identify.residual).

Windows: ``--from`` / ``--to`` [s of log time, from the first cycle] and ``--steady`` (only
cycles inside steady segments, :func:`steady_mask`) choose the samples compared; the model
always runs from the start of the log (its state has no other origin) up to the last
sample compared.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from rig.errors import UserError
from rig.replay import ReplayLog
from rig.replay.plant import CHANNELS, command_cycles, initial_state

__all__ = ["Recording", "read_recording", "steady_mask", "LOGGED", "GROUP_CHANNELS", "Selection",
           "select", "STEADY", "SLIDING", "SLIDE_OMEGA", "SLIDE_TRIM"]

# /rig/sensors fields kept per cycle (steady windows, the traction estimate, plots)
LOGGED = ("r_g", "nu", "omega_p", "omega_s", "T_mp_act", "T_ms_act", "T_in", "T_ds",
          "T_d_act", "T_l_act", "T_s_est", "F_s_est", "theta_mp", "omega_mp", "theta_ms",
          "omega_ms")

# the servos' logged motion the model follows (rig.replay.plant.PlantDrive ``follow``)
SERVO_MOTION = ("theta_mp", "omega_mp", "theta_ms", "omega_ms")

# group -> (the compared channels (rig.replay.plant.CHANNELS names) its residual uses,
# those of them it cannot do without). With the servos following the logged motion
# (rig.identify.run) the slip carries the traction; the actuation's friction shows in the
# servo torques the loop adds and in how far the ratio lags; the drives' lags in the
# servo torques. The servo torques and the ratio are left out of a traction fit (their
# stick-slip jumps with any parameter), the slip out of a friction fit (the servos
# following the log, it hardly sees the actuation's friction, it only adds its noise).
_TRACTION = (("nu",), ("nu",))
_FRICTION = (("T_mp", "T_ms", "r_g"), ("T_mp", "T_ms"))
GROUP_CHANNELS = {"traction": _TRACTION, "traction-scale": _TRACTION,
                  "traction-shape": _TRACTION, "friction": _FRICTION,
                  "friction-static": _FRICTION,
                  "drives": (("T_mp", "T_ms", "T_d", "T_l"), ("T_mp", "T_ms"))}

# steady segments: over a centred window of WINDOW_S, each signal's range stays within
# its limit (absolute, or relative to its mean where a second number is given)
STEADY = {"window_s": 0.3, "min_s": 0.3, "r_g": (0.004, 0.0), "omega_p": (1.0, 0.01),
          "T_ms_act": (0.01, 0.0), "T_in": (2.0, 0.05)}


@dataclass
class Recording:
    """One log, read: ``steps[i]`` the Actuations applied before cycle i's measurement,
    ``renewed[i]`` the CHANNELS indices compared at cycle i (a logged value there),
    ``t`` the cycles' log times [s], ``logged`` per-cycle LOGGED arrays (NaN: not logged),
    ``samples`` {channel: (cycle indices, logged values)}, ``rig_key`` what must agree
    between logs fitted together (rig.yaml, DBC, dt), ``est_text`` the log's plant
    parameters (its estimator's)."""
    path: str
    dt: float
    r_g0: float
    omega_p0: float
    start_from: str
    est_text: str
    est_label: str
    steps: list
    renewed: list
    t: np.ndarray
    logged: dict
    samples: dict
    rig_key: tuple
    nu_omega_min: float
    band: tuple = (0.0, 0.0, 0.0, 0.0)
    notes: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    _refs: list | None = field(default=None, repr=False)

    @property
    def servo_refs(self) -> list:
        """Per cycle i: the logged servo motion (theta_mp, omega_mp, theta_ms, omega_ms) of
        cycle i - 1, where the steps before cycle i start (None for the first)."""
        if self._refs is None:
            cols = [np.nan_to_num(self.logged[k]).tolist() for k in SERVO_MOTION]
            self._refs = [None] + list(zip(*cols))[:-1]
        return self._refs

    @property
    def seconds(self) -> float:
        return len(self.t) * self.dt


def read_recording(path: str) -> Recording:
    """Read ``path`` (UserError, one line: not a log, no commands, no measurements)."""
    log = ReplayLog(path)
    log.require(("/can/tx", "/rig/sensors"), "drive the model with the logged commands")
    r_g0, omega_p0, start_from = initial_state(log)
    notes = list(log.notes)
    est = log.params
    keys = [key for _, key, _ in CHANNELS]
    steps, renewed, times = [], [], []
    cols = {k: [] for k in LOGGED}
    idx = [[] for _ in CHANNELS]
    val = [[] for _ in CHANNELS]
    nan = math.nan
    for i, (t, m, ren, st) in enumerate(command_cycles(log, est, r_g0, notes)):
        steps.append(st)
        times.append(t)
        kept = []
        for j in ren:
            y = m.get(keys[j])
            if y is not None:
                kept.append(j)
                idx[j].append(i)
                val[j].append(y)
        renewed.append(tuple(kept))
        for k, c in cols.items():
            v = m.get(k)
            c.append(nan if v is None else v)
    if not times:
        raise UserError(f"{path}: no /rig/sensors message: nothing to fit")
    rc = log.rig
    rig_text = log.attachments.get("rig.yaml")
    dbc = log._dbc_text()
    rig_key = (_canonical(rig_text.text) if rig_text is not None else None, dbc, log.dt)
    band = tuple(_resolution(rc.can.db, k) for k in SERVO_MOTION)
    samples = {name: (np.asarray(idx[j], dtype=np.int64), np.asarray(val[j], dtype=float))
               for j, (name, _, _) in enumerate(CHANNELS)}
    return Recording(path=str(path), dt=log.dt, r_g0=r_g0, omega_p0=omega_p0,
                     start_from=start_from, est_text=est.source_text,
                     est_label=est.path or f"{path}:plant.yaml", steps=steps,
                     renewed=renewed, t=np.asarray(times), logged={k: np.asarray(v, dtype=float)
                                                               for k, v in cols.items()},
                     samples=samples, rig_key=rig_key, nu_omega_min=rc.limits.nu_omega_min,
                     band=band,
                     notes=notes, problems=list(log.problems))


def _resolution(db, signal: str) -> float:
    """The DBC resolution (scale) of ``signal`` in the log's database, 0 if it has none."""
    frame = db.signal_frame.get(signal)
    if frame is None:
        return 0.0
    return next(abs(s.scale) for s in db.frame(frame).signals if s.name == signal)


def _canonical(text: str) -> str:
    """rig.yaml's content as data (comments and layout do not make another rig)."""
    from plant.config import loads_yaml
    return json.dumps(loads_yaml(text, "rig.yaml"), sort_keys=True, default=str)


def _runs(ok: np.ndarray, head: int, tail: int, min_n: int = 1) -> np.ndarray:
    """``ok`` with each run of True cut by ``head`` samples at its start and ``tail`` at
    its end; runs shorter than ``min_n`` (before the cut) dropped."""
    out = np.zeros(len(ok), dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= min_n and b - tail > a + head:
            out[a + head:b - tail] = True
    return out


def steady_mask(rec: Recording) -> np.ndarray:
    """Per cycle: inside a steady segment (``STEADY``): not shifting, speed, clamping torque
    and input torque held over the window, the primary turning (slip defined), and the
    segment at least ``min_s`` long."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    n = len(rec.t)
    w = max(3, int(round(STEADY["window_s"] / rec.dt)) | 1)
    ok = np.abs(np.nan_to_num(rec.logged["omega_p"])) >= rec.nu_omega_min
    for key in ("r_g", "omega_p", "T_ms_act", "T_in"):
        y = rec.logged[key]
        if not np.isfinite(y).any():
            continue
        y = np.where(np.isfinite(y), y, np.nanmean(y))
        span = maximum_filter1d(y, w, mode="nearest") - minimum_filter1d(y, w, mode="nearest")
        a, rel = STEADY[key]
        ok &= span <= a + rel * np.abs(y)
    return _runs(ok, 0, 0, int(round(STEADY["min_s"] / rec.dt)))


# a servo torque is compared while its servo turns (the logged speed above SLIDE_OMEGA),
# not in the first SLIDE_TRIM[0] s and the last SLIDE_TRIM[1] s of such a run: where it
# stands, friction holds it with any torque up to the static level, and the torque a
# model that follows the logged motion needs there, and while it breaks away or comes
# to rest, turns on the sensors' last bit (stick or slip), not on the parameters
SLIDING = {"T_mp": "omega_mp", "T_ms": "omega_ms"}
SLIDE_OMEGA = 5.0            # rad/s at the servo
SLIDE_TRIM = (0.3, 0.1)      # s


@dataclass
class Selection:
    """The samples compared of one recording: {channel: boolean mask over
    ``rec.samples[channel]``}, and ``n_run`` the cycles the model must run."""
    masks: dict
    n_run: int
    t_from: float
    t_to: float
    steady: bool


def select(rec: Recording, t_from: float | None, t_to: float | None, steady: bool,
           sliding: bool = False) -> Selection:
    """The samples of ``rec`` within [t_from, t_to] [s] (and in steady segments); with
    ``sliding`` the servo torques only while their servo turns (``SLIDING``)."""
    lo = -math.inf if t_from is None else t_from
    hi = math.inf if t_to is None else t_to
    keep = (rec.t >= lo) & (rec.t <= hi)
    if steady:
        keep &= steady_mask(rec)
    masks = {name: keep[idx] for name, (idx, _) in rec.samples.items()}
    if sliding:
        for name, speed in SLIDING.items():
            turning = _runs(np.abs(np.nan_to_num(rec.logged[speed])) > SLIDE_OMEGA,
                            *(int(round(s / rec.dt)) for s in SLIDE_TRIM))
            masks[name] &= turning[rec.samples[name][0]]
    cycles = np.flatnonzero(keep)
    n_run = int(cycles[-1]) + 1 if cycles.size else 0
    return Selection(masks=masks, n_run=n_run, t_from=lo, t_to=hi, steady=steady)
