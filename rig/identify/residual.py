"""The model driven by recorded logs, against their measurements: the residual of a fit,
evaluated in parallel processes.

The model side is `rig replay --plant`'s (rig.replay.plant.PlantDrive: the plant at the
log's start state, stepped with the devices' torques, noise off, its sensors through the
rig's Estimator with the log's parameters), compared on the same samples (each channel on
the cycles a frame carrying it arrived, slip only above limits.nu.omega_min): with the
prior parameters and no window, a channel's nrms here is the one `rig replay --plant
--params PRIOR` reports.

Weights: channel c of the compared set enters as w_c (x - y), w_c = weight_c / (range_c
sqrt(N_c)), range_c the range of its logged values and N_c its samples over all logs: the
cost sum(r^2) is then sum_c weight_c nrms_c^2, each signal counted by its normalised RMS
whatever its rate. A simulated value that is not finite (a model that failed) costs 10
ranges.

Processes: ``Evaluator`` keeps a pool of worker processes (``jobs``, default the CPUs this
process may use), each holding the recordings once; a point x is one task. The pool is
started by fork after the parent has loaded the compiled plant step (numba), so the
workers start with it; where fork is not available they load it from numba's cache
(plant/jit.py: ``cache=True``), never compile it again.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import os
from dataclasses import dataclass

import numpy as np

from plant.identify import values_of
from plant.params import load_params, with_values
from rig.identify.recording import Recording, Selection
from rig.replay.plant import _PLOT_KEYS, CHANNELS, PlantDrive
from rig.replay.stats import Compare

__all__ = ["simulate", "Problem", "Evaluator", "cpus", "FAIL_RANGES", "follow_gains",
           "evaluate_point"]

FAIL_RANGES = 10.0          # the cost of a simulated value that is not finite, in ranges
_KEYS = tuple(key for _, key, _ in CHANNELS)
_NAMES = tuple(name for name, _, _ in CHANNELS)


FOLLOW_ZETA = 0.7           # damping ratio of the servos' following loop


def follow_gains(params, hz: float) -> tuple[float, float, float, float]:
    """(K_p, K_d of M_p, K_p, K_d of M_s) [N m/rad, N m s/rad] of the loop that makes the
    model's servos follow the logged motion (rig.identify.run): a PD of bandwidth ``hz``
    and damping FOLLOW_ZETA on each servo's own rotor inertia (M_s with its planetary
    gearhead), above the 2-4 mm/s shifts and far below the 1 kHz step."""
    w = 2 * math.pi * hz
    J_mp = params.inertia.J_mp
    J_ms = params.inertia.J_ms + params.inertia.J_planetary
    return (J_mp * w * w, 2 * FOLLOW_ZETA * J_mp * w, J_ms * w * w, 2 * FOLLOW_ZETA * J_ms * w)


def cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:          # not Linux
        return os.cpu_count() or 1


def simulate(rec: Recording, params, est_params, n_run: int | None = None,
             stride: int = 0, follow=None) -> tuple[dict, dict | None, str | None]:
    """The model with ``params`` driven by ``rec`` for ``n_run`` cycles (default all):
    ({channel: simulated values aligned with rec.samples[channel]} (NaN past n_run),
    every ``stride``-th cycle's Figure 8 keys {"log_t": ..., key: ...} when stride > 0,
    why the model failed or None)."""
    n = len(rec.t) if n_run is None else n_run
    drive = PlantDrive(params, est_params, rec.dt, rec.r_g0, rec.omega_p0, follow=follow,
                       band=rec.band)
    out = [np.full(len(rec.samples[name][0]), math.nan) for name in _NAMES]
    pos = [0] * len(CHANNELS)
    rows: list = []
    steps, renewed = rec.steps, rec.renewed
    advance, sensors = drive.advance, drive.sensors
    ref = rec.servo_refs if follow is not None else None
    for i in range(n):
        advance(steps[i], ref[i] if ref is not None else None)
        ren = renewed[i]
        keep = stride and not i % stride
        if ren or keep or ref is not None:
            sen = sensors()
            for j in ren:
                out[j][pos[j]] = sen[_KEYS[j]]
                pos[j] += 1
            if keep:
                rows.append((rec.t[i],) + tuple(sen[k] for k in _PLOT_KEYS))
    series = None
    if stride:
        a = np.array(rows, dtype=float).reshape(-1, 1 + len(_PLOT_KEYS))
        series = {"log_t": a[:, 0], **{k: a[:, 1 + j] for j, k in enumerate(_PLOT_KEYS)}}
    return dict(zip(_NAMES, out)), series, drive.failed


@dataclass
class _Block:
    log: int            # index of the recording
    channel: str
    mask: np.ndarray    # over rec.samples[channel]
    y: np.ndarray       # the logged values compared
    t: np.ndarray       # their log times [s]
    w: float            # weight per sample


class Problem:
    """The compared samples of recordings ``recs`` under selections ``sels``: the
    channels (default every one with at least 2 samples and a non-zero range), their
    weights (module docstring; ``weights`` {channel: factor}), the residual vector and its
    row blocks (one per channel of one log, for plant.identify.covariance)."""

    def __init__(self, recs: list, sels: list, channels=None, weights: dict | None = None,
                 follow: tuple | None = None):
        self.recs, self.sels, self.follow = recs, sels, follow
        weights = dict(weights or {})
        names = [c for c in _NAMES if channels is None or c in channels]
        self.channels, self.scale, self.weight = [], {}, {}
        for c in names:
            ys = [rec.samples[c][1][sel.masks[c]] for rec, sel in zip(recs, sels)]
            y = np.concatenate(ys) if ys else np.zeros(0)
            if y.size < 2 or not np.ptp(y) > 0:
                continue
            self.channels.append(c)
            self.scale[c] = float(np.ptp(y))
            self.weight[c] = float(weights.get(c, 1.0)) / (self.scale[c] * math.sqrt(y.size))
        self.blocks: list[_Block] = []
        self.slices: list[slice] = []
        start = 0
        for k, (rec, sel) in enumerate(zip(recs, sels)):
            for c in self.channels:
                mask = sel.masks[c]
                idx, y = rec.samples[c]
                b = _Block(k, c, mask, y[mask], rec.t[idx[mask]], self.weight[c])
                self.blocks.append(b)
                self.slices.append(slice(start, start + b.y.size))
                start += b.y.size
        self.rows = start

    def residual(self, sims: list) -> np.ndarray:
        """The weighted residual of one simulation per recording ({channel: values})."""
        r = np.empty(self.rows)
        for b, s in zip(self.blocks, self.slices):
            x = sims[b.log][b.channel][b.mask]
            e = x - b.y
            bad = ~np.isfinite(e)
            if bad.any():
                e[bad] = FAIL_RANGES * self.scale[b.channel]
            r[s] = b.w * e
        return r

    def stats(self, r: np.ndarray) -> dict:
        """{channel: {rms, max_abs, nrms, samples}} of the model error x - y over every
        log, from a residual vector (rig.replay.stats.Compare's definitions)."""
        out = {}
        for c in self.channels:
            cmp = Compare()
            for b, s in zip(self.blocks, self.slices):
                if b.channel != c:
                    continue
                e = r[s] / b.w
                for ei, yi, ti in zip(e.tolist(), b.y.tolist(), b.t.tolist()):
                    cmp.add(yi + ei, yi, ti)
            res = cmp.result()
            out[c] = {k: res.get(k) for k in ("rms", "max_abs", "nrms", "samples")}
        return out

    def n_run(self, k: int) -> int:
        return self.sels[k].n_run


# -- the worker side ------------------------------------------------------------------------

_STATE: dict = {}


def _init(problem: Problem, prior_text: str, prior_label: str, specs: list) -> None:
    """A worker's state: the problem, the prior, the specs, the logs' own parameters."""
    _STATE.clear()
    _STATE.update(problem=problem, specs=specs,
                  prior=load_params(prior_label, text=prior_text),
                  est=[load_params(r.est_label, text=r.est_text) for r in problem.recs])


def evaluate_point(x) -> np.ndarray:
    """The residual vector at x (ln of the specs' factors) in this process's state."""
    from plant.config import ConfigError
    problem: Problem = _STATE["problem"]
    prior, specs = _STATE["prior"], _STATE["specs"]
    try:
        params = with_values(prior, values_of(specs, x, prior)) if len(specs) else prior
    except ConfigError:          # outside what the reader accepts: as a failed model
        return np.full(problem.rows, FAIL_RANGES)
    sims = [simulate(rec, params, est, problem.n_run(k), follow=problem.follow)[0]
            for k, (rec, est) in enumerate(zip(problem.recs, _STATE["est"]))]
    return problem.residual(sims)


class Evaluator:
    """``Evaluator(problem, prior, specs, jobs)(points)`` -> residual vectors, the points
    spread over ``jobs`` worker processes (1: in this process). A context manager: the
    pool ends with it."""

    def __init__(self, problem: Problem, prior, specs: list, jobs: int | None = None):
        self.jobs = max(1, int(jobs or cpus()))
        args = (problem, prior.source_text, prior.path or "prior parameters", list(specs))
        self.pool = None
        if self.jobs > 1:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            self.pool = mp.get_context(method).Pool(self.jobs, initializer=_init,
                                                    initargs=args)
        else:
            _init(*args)

    def __call__(self, points: list) -> list:
        if self.pool is None:
            return [evaluate_point(x) for x in points]
        return self.pool.map(evaluate_point, points, chunksize=1)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
