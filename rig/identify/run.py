"""The whole identification (`rig identify`): logs read, parameters fitted, the overlay and
the report written (docs/identification.md).

How the model is driven. The fit's residual is the model driven by each log's commands
through `rig replay --plant`'s path (rig.replay.plant: the simulated devices, the plant
at the log's start, noise off, the rig's Estimator), against the logged measurements.
Driven by the commands alone, the model's servos integrate every difference of the
actuation: a 1 % change of a traction curve lets the near-self-locking worm slide on for
half a second at the end of a shift where the rig's stuck, the ratio then stays 5 % off
and the shaft speeds run away, and the residual jumps with the parameters instead of
following them. So by default the model's servos follow the logged servo motion: a PD
loop of ``follow`` Hz on each servo (rig.identify.residual.follow_gains) adds the
torque that keeps them on the logged angles (beyond the angle sensors' resolution, so
the log's own parameters reproduce the log exactly); what the model then needs is its
error. A traction fit follows tightly (FOLLOW_HZ: the slip carries the traction and the
geometry must be the log's), a friction fit loosely (the friction shows in how the
servos lag the logged motion and in the torque the loop adds; a tight loop would turn it
into corrections at the torque signal's resolution), the drives' lags are fitted on
the commands alone (their torque feedback is the commands through the lag). ``--follow
0`` fits on the commands alone for any group.
"""
from __future__ import annotations

import datetime as _dt
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant.config import ConfigError
from plant.identify import GROUPS, catalogue, fit, resolve, values_of
from plant.params import default_path, entries, load_params, overlay_text
from rig.errors import UserError
from rig.identify.recording import GROUP_CHANNELS, read_recording, select
from rig.identify.residual import Evaluator, Problem, cpus, follow_gains, simulate
from rig.identify.traction import traction_points
from rig.replay.plant import CHANNELS

__all__ = ["Options", "identify", "FOLLOW_HZ", "STEP", "catalogue_rows", "text_report"]

# how tightly the model's servos follow the logged motion, per group [Hz] (0: not at all)
FOLLOW_HZ = {"traction": 20.0, "traction-scale": 20.0, "traction-shape": 20.0,
             "friction": 5.0, "friction-static": 5.0, "drives": 0.0}
# the step of the Jacobian's differences in ln(factor), per group: where the residual has
# kinks at the scale of a few 0.1 % (the friction's stick-slip at the ends of a shift)
# a longer step measures the trend, not the kinks
STEP = {"traction": 0.02, "traction-scale": 0.02, "traction-shape": 0.02, "friction": 0.05,
        "friction-static": 0.05, "drives": 0.02}
_SENSOR_KEY = {name: key for name, key, _ in CHANNELS}


@dataclass
class Options:
    """What `rig identify` was asked (rig/commands/identify.py)."""
    logs: list
    fit: str
    out: str
    params: str | None = None
    plot: str | None = None
    t_from: float | None = None
    t_to: float | None = None
    steady: bool = False
    jobs: int | None = None
    follow: float | None = None          # Hz; None: per group (FOLLOW_HZ)
    channels: list | None = None
    weights: dict = field(default_factory=dict)
    max_nfev: int = 30
    step: float | None = None            # ln(factor); None: per group (STEP)


def _say(progress, text: str) -> None:
    if progress is not None:
        progress(text)


def identify(opt: Options, progress=None) -> tuple[dict, int]:
    """Run the identification; returns (report, exit status 0 fitted / 1 nothing could
    be). UserError (one line) for bad input: an unknown group, a log that lacks what a
    group needs, logs of different rigs, an empty window."""
    wall0 = time.perf_counter()
    prior_path = Path(opt.params) if opt.params else default_path()
    prior = load_params(prior_path)
    try:
        specs = resolve(opt.fit, prior)
    except ValueError as exc:
        raise UserError(f"--fit {opt.fit}: {exc}") from None
    groups = list(dict.fromkeys(s.group for s in specs))
    if opt.t_from is not None and opt.t_to is not None and not opt.t_to > opt.t_from:
        raise UserError(f"--from {opt.t_from:g} --to {opt.t_to:g}: the window is empty")
    recs = []
    for path in opt.logs:
        _say(progress, f"reading {path}")
        recs.append(read_recording(path))
    _same_rig(recs)
    channels = list(opt.channels) if opt.channels else list(dict.fromkeys(
        c for g in groups for c in GROUP_CHANNELS[g][0]))
    unknown = [c for c in channels if c not in _SENSOR_KEY]
    if unknown:
        raise UserError(f"--channels: unknown channel '{unknown[0]}'; known: "
                        f"{', '.join(_SENSOR_KEY)}")
    for rec in recs:
        for g in groups:
            for c in GROUP_CHANNELS[g][1]:
                if len(rec.samples[c][0]) < 2:
                    raise UserError(f"{rec.path}: no {_SENSOR_KEY[c]} in its /rig/sensors: the "
                                    f"group '{g}' needs {', '.join(_SENSOR_KEY[x] for x in GROUP_CHANNELS[g][1])}")
    hz = opt.follow if opt.follow is not None else min(
        (FOLLOW_HZ[g] for g in groups if FOLLOW_HZ[g] > 0), default=0.0)
    follow = follow_gains(prior, hz) if hz > 0 else None
    if follow is not None:
        for rec in recs:
            missing = [k for k in ("theta_mp", "omega_mp", "theta_ms", "omega_ms")
                       if not np.isfinite(rec.logged[k]).any()]
            if missing:
                raise UserError(f"{rec.path}: no {missing[0]} in its /rig/sensors: the model's "
                                "servos cannot follow the logged motion (--follow 0 fits on "
                                "the commands alone)")
    sels = [select(rec, opt.t_from, opt.t_to, opt.steady, sliding=follow is not None)
            for rec in recs]
    problem = Problem(recs, sels, channels=channels, weights=opt.weights, follow=follow)
    if not problem.rows:
        raise UserError("no sample to compare: the window (--from, --to, --steady) holds none "
                        f"of {', '.join(channels)}")
    for g in groups:
        need = [c for c in GROUP_CHANNELS[g][1] if c in channels]
        if need and not any(c in problem.channels for c in need):
            raise UserError(f"no sample of {' or '.join(need)} in the window: the group "
                            f"'{g}' has nothing to be fitted on")
    step = opt.step if opt.step is not None else max(STEP[g] for g in groups)
    from plant.model import Plant
    Plant(prior)                   # the compiled step loaded here, before the workers fork
    jobs = opt.jobs or min(cpus(), 1 + len(specs))
    _say(progress, f"fitting {len(specs)} parameters of {', '.join(groups)} on "
                   f"{problem.rows} samples of {', '.join(problem.channels)} in {jobs} "
                   f"process{'es' if jobs > 1 else ''}"
                   + (f", servos following the log at {hz:g} Hz" if follow else
                      ", driven by the commands alone"))
    fit_wall0 = time.perf_counter()
    with Evaluator(problem, prior, specs, jobs) as ev:
        res = fit(specs, ev, problem.slices, h=step, max_nfev=opt.max_nfev,
                  on_round=lambda t: _say(progress, t))
    fit_wall = time.perf_counter() - fit_wall0
    fitted = [i for i, s in enumerate(res.status) if s == "fitted"]
    date = _dt.datetime.now(_dt.timezone.utc).date().isoformat()
    names = ", ".join(Path(p).name for p in opt.logs)
    params_rows = _parameter_rows(res, prior, fitted)
    items = _overlay_items(res, prior, fitted, params_rows, names, date)
    base = "default" if prior_path.resolve() == default_path().resolve() else str(
        prior_path.resolve())
    note = (f"rig identify --fit {opt.fit} on {names} ({date}): residual {res.cost0:.6g} -> "
            f"{res.cost:.6g}; {len(fitted)} of {len(specs)} parameters fitted")
    text = overlay_text(base, items, note=note, header=[
        "Plant parameters fitted by rig identify (docs/identification.md): an overlay of",
        f"{base if base != 'default' else 'configs/plant/empact.yaml'}; use it with "
        "`rig run --params` or `rig replay --params`."])
    out = Path(opt.out)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    fitted_params = load_params(out)          # the overlay as the simulator will read it
    warnings = [f"{row['name']} is {row['status']}: left at its prior {row['prior']:.6g}"
                + ("" if row["unit"] == "1" else f" {row['unit']}")
                for row in params_rows if row["status"] != "fitted"]
    warnings += [f"{name} ended at a bound of its physical range" for name in res.at_bound]
    report = {
        "logs": [{"path": r.path, "seconds": r.seconds, "cycles": len(r.t),
                  "start": {"r_g": r.r_g0, "omega_p": r.omega_p0, "from": r.start_from}}
                 for r in recs],
        "groups": groups, "fit": opt.fit, "prior": str(prior_path), "output": str(out),
        "date": date,
        "window": {"from": opt.t_from, "to": opt.t_to, "steady": opt.steady},
        "follow_hz": hz, "step": step, "channels_compared": problem.channels,
        "parameters": params_rows,
        "channels": _channel_rows(problem, res),
        "cost": {"before": res.cost0, "after": res.cost},
        "iterations": res.iterations, "rounds": res.rounds, "evaluations": res.evaluations,
        "processes": jobs, "fit_wall_seconds": fit_wall,
        "warnings": warnings,
        "notes": [n for r in recs for n in r.notes],
        "problems": [p for r in recs for p in r.problems],
    }
    report["replay"] = _replays(recs, prior, fitted_params, opt)
    points = [dict(pt, log=k) for k, r in enumerate(recs)
              for pt in traction_points(r, load_params(r.est_label, text=r.est_text),
                                        opt.t_from, opt.t_to)]
    for pt in points:
        pt["mu_prior"] = _mu(prior, pt)
        pt["mu_fitted"] = _mu(fitted_params, pt)
    report["traction_points"] = points
    if opt.plot:
        from rig.identify.plots import plot_all
        report["plots"] = plot_all(Path(opt.plot), recs, problem, prior, fitted_params,
                                   follow, points, hz)
    report["wall_seconds"] = time.perf_counter() - wall0
    return report, 0 if fitted else 1


def _same_rig(recs: list) -> None:
    """One line when the logs were recorded on different rig configurations."""
    first = recs[0]
    for rec in recs[1:]:
        what = [w for w, a, b in zip(("rig.yaml", "DBC", "loop step dt"), first.rig_key,
                                     rec.rig_key) if a != b]
        if what:
            raise UserError(f"{rec.path}: recorded with another rig configuration than "
                            f"{first.path} (its {what[0]} differs): identify on logs of "
                            "one rig configuration")


def _parameter_rows(res, prior, fitted: list) -> list[dict]:
    """One row per parameter: its entry's value (the prior times every fitted factor that
    scales the entry), the value's standard error, the strongest correlation of the
    parameter's own factor, its status."""
    values = values_of([res.specs[i] for i in fitted], res.x[fitted], prior) if fitted else {}
    before = entries(prior, list(values))
    rows = []
    for i, s in enumerate(res.specs):
        ok = res.status[i] == "fitted"
        # the spec's prior times its entry's whole factor (traction.scale: a factor itself)
        value = s.prior * values[s.key] / before[s.key]["value"] if s.key in values else s.prior
        rel = _entry_se(res, s.key, fitted) if ok else float(res.se_x[i])
        other, c = res.strongest(i) if ok else (None, 0.0)
        rows.append({"name": s.name, "group": s.group, "entry": ".".join(s.key),
                     "unit": s.unit, "prior": s.prior, "value": value,
                     "factor": value / s.prior,
                     "se": value * rel if math.isfinite(rel) else None,
                     "se_relative": rel if math.isfinite(rel) else None,
                     "strongest_correlation": {"with": other, "corr": c} if other else None,
                     "status": res.status[i], "identifiable": ok,
                     "bounds": [s.prior * s.f_lo, s.prior * s.f_hi], "what": s.what})
    return rows


def _entry_se(res, key: tuple, fitted: list) -> float:
    """Relative standard error of an entry's value: the fitted factors that scale it."""
    g = np.array([1.0 if (i in fitted and key in res.specs[i].targets) else 0.0
                  for i in range(len(res.specs))])
    se = np.where(np.isfinite(res.se_x), res.se_x, 0.0)
    cov = res.corr * np.outer(se, se)
    return float(math.sqrt(max(g @ cov @ g, 0.0)))


def _overlay_items(res, prior, fitted: list, rows: list, names: str, date: str) -> dict:
    """{entry key: entry} of every entry a fitted parameter scales, with its note."""
    specs = [res.specs[i] for i in fitted]
    if not specs:
        return {}
    values = values_of(specs, res.x[fitted], prior)
    old = entries(prior, list(values))
    items = {}
    for key, value in values.items():
        owner = next(i for i in fitted if res.specs[i].key == key) if any(
            res.specs[i].key == key for i in fitted) else None
        rel = _entry_se(res, key, fitted)
        head = f"rig identify on {names} ({date}): residual {res.cost0:.4g} -> {res.cost:.4g}"
        if owner is None:
            lead = next(res.specs[i].name for i in fitted if key in res.specs[i].targets)
            why = f"follows {lead} (its ratio to it kept)"
        else:
            other = rows[owner]["strongest_correlation"]
            why = (f"strongest correlation {other['corr']:+.2f} with {other['with']}"
                   if other else "the only parameter fitted")
        unit = "" if old[key]["unit"] == "1" else f" {old[key]['unit']}"
        note = (f"{head}; standard error {value * rel:.3g}{unit} "
                f"({100 * rel:.2g} %); {why}; prior {old[key]['value']:.6g} "
                f"({old[key]['source']})")
        items[key] = {"value": float(value), "unit": old[key]["unit"], "source": "fitted",
                      "note": note}
    return items


def _channel_rows(problem, res) -> dict:
    before, after = problem.stats(res.r0), problem.stats(res.r)
    return {c: {"before": before[c], "after": after[c]} for c in problem.channels}


def _replays(recs: list, prior, fitted, opt) -> list[dict]:
    """`rig replay --plant --params PRIOR` and `--params FITTED` of each log (the model on
    the commands alone): nrms per channel before and after."""
    from rig.replay.plant import replay_plant
    out = []
    for rec in recs:
        a = replay_plant(rec.path, params=prior, params_label="prior")
        b = replay_plant(rec.path, params=fitted, params_label=opt.out)
        out.append({"log": rec.path, "channels": {
            c: {"before": a["channels"][c]["nrms"], "after": b["channels"][c]["nrms"]}
            for c in a["channels"]}})
    return out


def _mu(params, pt: dict) -> float | None:
    from plant.traction import mu
    if params.traction is None:
        return None
    return float(mu(pt["nu"], pt["r_g"], params.traction))


def catalogue_rows(params_path: str | None = None) -> list[dict]:
    """`rig identify --list`: every group's parameters with prior and bounds."""
    p = load_params(params_path)
    rows = []
    for g, specs in catalogue(p).items():
        for s in specs:
            rows.append({"group": g, "name": s.name, "entry": ".".join(s.key), "unit": s.unit,
                         "prior": s.prior, "bounds": [s.prior * s.f_lo, s.prior * s.f_hi],
                         "what": s.what, "group_what": GROUPS[g]})
    return rows


def text_report(rep: dict, out=sys.stdout) -> None:
    """The human form of the report."""
    w = out.write
    logs = ", ".join(f"{Path(l['path']).name} ({l['seconds']:.1f} s)" for l in rep["logs"])
    w(f"rig identify --fit {rep['fit']}: {logs}; prior {rep['prior']}; "
      + (f"servos following the log at {rep['follow_hz']:g} Hz" if rep["follow_hz"] else
         "driven by the commands alone") + "\n")
    w(f"  {'parameter':20} {'prior':>11} {'fitted':>11} {'std err':>10} {'rel':>7}  "
      f"{'strongest correlation':26} status\n")
    for r in rep["parameters"]:
        sc = r["strongest_correlation"]
        corr = f"{sc['corr']:+.2f} {sc['with']}" if sc else "-"
        se = "-" if r["se"] is None else f"{r['se']:.3g}"
        rel = "-" if r["se_relative"] is None else f"{100 * r['se_relative']:.2g} %"
        w(f"  {r['name']:20} {r['prior']:11.5g} {r['value']:11.5g} {se:>10} {rel:>7}  "
          f"{corr:26} {r['status']}\n")
    w(f"  {'channel':8} {'nrms before':>12} {'nrms after':>11} {'max before':>11} "
      f"{'max after':>11} {'samples':>8}\n")
    for c, v in rep["channels"].items():
        b, a = v["before"], v["after"]
        w(f"  {c:8} {_g(b['nrms']):>12} {_g(a['nrms']):>11} {_g(b['max_abs']):>11} "
          f"{_g(a['max_abs']):>11} {a['samples']:>8}\n")
    for r in rep["replay"]:
        ch = r["channels"]
        w(f"  rig replay --plant {Path(r['log']).name}: nrms before -> after: "
          + ", ".join(f"{c} {_g(v['before'])} -> {_g(v['after'])}" for c, v in ch.items()
                      if c in ("r_g", "nu", "omega_p", "T_in")) + "\n")
    if rep["traction_points"]:
        pts = rep["traction_points"]
        w(f"  traction from {len(pts)} steady blocks (mu = T_p cos(beta) / (2 R_p F_s)): "
          + "; ".join(f"r_g {p['r_g']:.2f} nu {100 * p['nu']:.2f} % mu {p['mu']:.4f} "
                      f"(model {_g(p['mu_prior'])} -> {_g(p['mu_fitted'])})"
                      for p in pts[::max(1, len(pts) // 4)]) + "\n")
    w(f"  residual {rep['cost']['before']:.6g} -> {rep['cost']['after']:.6g}; "
      f"{rep['iterations']} steps in {rep['rounds']} rounds, {rep['evaluations']} model "
      f"evaluations in {rep['processes']} processes, {rep['fit_wall_seconds']:.1f} s "
      f"({rep['wall_seconds']:.1f} s in all)\n")
    w(f"  wrote {rep['output']}\n")
    for p in rep.get("plots", ()):
        w(f"  wrote {p}\n")


def _g(x, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}g}"
