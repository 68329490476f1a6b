"""The fault suite: every catalogue fault injected into one short loaded run, measured.

Why: a rig is trusted only for the faults that have been injected and watched. For each
fault of ``rig.faults.catalogue.catalogue()`` the suite runs the simulated rig (lockstep,
deterministic) through configs/sequences/faults.yaml with ``--inject NAME@AT`` and
measures, from the run and its MCAP log:

  detection_ms   time of the first rig event of level "fault" minus the injection time
                 [ms]; for a stuck sensor the bound runs from the later of the injection
                 and condition_s, the moment the catalogue's condition first holds (the
                 encoder speed has left the frozen value by more than the plausibility
                 tolerance); warning_ms: the same for the first warning (what counts a
                 'tolerate' fault)
  max_nu         max |nu| of the plant truth while omega_p > 20 rad/s, from the
                 injection to the end of the run [-]
  W_slip_stop    slip work the plant gained from the detection to the end (the stop) [J]
  W_slip_fault   the same from the injection (includes what devices did on their own
                 before the rig noticed, e.g. a device watchdog) [J]
  max_nu_clamped max_nu counted only while F_s > CLAMPED_N: the belt-protection figure.
                 A belt the devices have unclamped (their own 20 ms watchdog when the
                 rig's frames stop: heartbeat loss, bus-off, a long stall) carries no
                 torque, and its slip does no work on it (W_slip stays at or below a
                 normal stop's); slip while clamping force still acts is what wears it

and judges: a 'stop' fault is detected within bound_ms, the run ends non-zero in FAULT
with its safe stop done and every amplifier disabled (rig command and simulated device),
and max_nu_clamped < NU_MAX unless the fault is itself a loss of traction (gross slip); a
'tolerate' fault leaves the run completing (SAFE), with a warning within its bound and a
watchdog counter raised when it has a bound. ``problems`` lists every failed check.

    recs = run_suite(jobs=2)          # list of dicts (JSON-ready), catalogue order
    print(markdown_table(recs))       # the table of docs/faults.md
"""
from __future__ import annotations

import math
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from rig.faults.actions import Freeze, Other

REPO = Path(__file__).resolve().parents[2]
SEQUENCE = REPO / "configs" / "sequences" / "faults.yaml"
INJECT_AT_S = 4.7       # s after the start: in the sequence's "loaded" hold (shift done)
NU_MAX = 0.05           # -, the slip the safe stop must keep under
NU_WARN = 0.02          # -, slip beyond the micro-slip a loaded belt works in: timed
GROSS_SLIP_MARGIN = 0.01   # -, gross slip may exceed the slip floor by this much at most
CLAMPED_N = 1000.0      # N, F_s above this counts as clamped (max_nu_clamped is judged)
OMEGA_P_MIN = 20.0      # rad/s, nu is judged only while the primary shaft turns faster
AMP_KEYS = ("en_mp", "en_ms", "en_d", "en_l")


def _faults(config: str | None):
    from rig.rigconfig import load_rig_config
    from rig.faults.catalogue import rig_catalogue
    rc = load_rig_config(config)
    return rc, rig_catalogue(rc)


def is_gross_slip(fault, db) -> bool:
    """The fault itself takes traction away (the plant's mu scaled below 1): nu must
    exceed its limit, the check is the detection and the stop, not nu < 5 %."""
    return any(isinstance(a, Other) and a.kind == "plant"
               and a.what.get("traction_scale", 1.0) < 1.0 for a in fault.make(db))


def _frozen_signal(fault, db) -> str | None:
    """The signal a stuck-sensor fault freezes, or None."""
    for a in fault.make(db):
        if isinstance(a, Freeze):
            return a.signal
    return None


def run_fault(name: str, *, at: float = INJECT_AT_S, sequence: str | Path = SEQUENCE,
              log_dir: str | Path | None = None, config: str | None = None) -> dict:
    """One run with fault ``name`` injected ``at`` s after the start; the record (JSON)."""
    from rig.session import Session

    rc, faults = _faults(config)
    fault = next((f for f in faults if f.name == name), None)
    if fault is None:
        from rig.errors import UserError
        raise UserError(f"unknown fault {name!r} (list: rig faults)")
    tmp = None
    if log_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="faultsuite-")
        log_dir = tmp.name
    log = Path(log_dir) / f"{name}.mcap"
    try:
        ses = Session(str(sequence), bus="sim", fast=True, log=log, config=config,
                      inject=[f"{name}@{at!r}"])
        res = ses.run()
        rec = _measure(fault, at, res, log, rc)
    finally:
        if tmp is not None:
            tmp.cleanup()
    rec["log"] = None if tmp is not None else str(log)
    rec["problems"] = judge(rec) + device_problems(rec)
    return rec


def _measure(fault, at: float, res, log: Path, rc) -> dict:
    """The figures of one run (see the module docstring)."""
    from rig.log import read_log

    rig, sim, db = res.rig, res.sim, rc.can.db
    after = at - 1e-9
    faults_ev = [(t, text) for t, lvl, text in rig.events if lvl == "fault" and t >= after]
    early = [text for t, lvl, text in rig.events if lvl == "fault" and t < after]
    warn_ev = [(t, text) for t, lvl, text in rig.events if lvl == "warning" and t >= after]
    t_det = faults_ev[0][0] if faults_ev else None
    injected = any(lvl == "inject" for _, lvl, _ in rig.events)

    nu_max = nu_clamped = F_s_max = 0.0
    over2 = over5 = 0.0
    gross = is_gross_slip(fault, db)
    floor = rc.watchdogs.slip_floor
    t_slip = None                  # when the true slip first exceeded the slip floor
    w_inj = w_at = w_end = None
    point = {"r_g": None, "omega_p": None, "T_load": None, "F_s": None}
    t_prev = None
    frozen = _frozen_signal(fault, db)
    sensors = []
    for topic, t_ns, m in read_log(log, topics=("/plant/truth", "/rig/sensors",
                                                "/rig/setpoints")):
        t = t_ns * 1e-9
        if topic == "/rig/setpoints":
            if t < after or point["T_load"] is None:
                point["T_load"] = m.get("T_load")
            continue
        if t < after:
            continue
        if topic == "/plant/truth":
            wp, nu, F_s = m.get("omega_p"), m.get("nu"), m.get("F_s")
            if point["r_g"] is None:
                point.update(r_g=m.get("r_g"), omega_p=wp, F_s=F_s)
            span = 0.0 if t_prev is None else t - t_prev
            t_prev = t
            if F_s is not None and F_s > F_s_max:
                F_s_max = F_s
            if wp is not None and nu is not None and abs(wp) > OMEGA_P_MIN:
                nu_max = max(nu_max, abs(nu))
                if gross and t_slip is None and abs(nu) > floor:
                    t_slip = t
                if abs(nu) > NU_WARN:
                    over2 += span
                if abs(nu) > NU_MAX:
                    over5 += span
                if F_s is not None and F_s > CLAMPED_N:
                    nu_clamped = max(nu_clamped, abs(nu))
            if w_inj is None:
                w_inj = m.get("W_slip")
            if t_det is not None and w_at is None and t >= t_det - 1e-9:
                w_at = m.get("W_slip")
            w_end = m.get("W_slip")
        elif frozen is not None:
            sensors.append((t, m))
    t_cond = (_condition_time(rig.sup.watchdogs, frozen, sensors, rc.watchdogs)
              if frozen is not None else t_slip if gross else None)
    d = rig.decision
    stop = rig.sup.stop
    enabled = sorted(dev.name for dev in (sim.devices.devices.values() if sim else ())
                     if dev.enabled)
    return {
        "name": fault.name, "what": fault.description, "outcome": fault.outcome,
        "bound_ms": fault.bound_ms, "condition": fault.condition, "inject_s": at,
        "condition_s": t_cond, "stuck_signal": frozen,
        "gross_slip": gross, "slip_floor": floor if gross else None,
        "F_s_max": F_s_max, "F_s_hard": rc.limits.bands["F_s"].hard,
        "ok": bool(res.ok), "exit": 0 if res.ok else 1, "reason": res.reason,
        "injected": injected,
        "final_state": d.state.name if d is not None else None,
        "stop_reason": stop.reason if stop is not None else None,
        "stop_done": bool(d is not None and d.finished and (stop is None or stop.done)),
        "rig_disabled": all(not rig.commands.get(k) for k in AMP_KEYS),
        "devices_enabled": enabled,
        "first_fault": _fault_text(faults_ev[0][1]) if faults_ev else None,
        "detected_s": t_det,
        "detection_ms": None if t_det is None else 1000.0 * (t_det - at),
        "faults_before_injection": early,
        "first_warning": warn_ev[0][1].removeprefix("warning: ") if warn_ev else None,
        "warning_ms": 1000.0 * (warn_ev[0][0] - at) if warn_ev else None,
        "counts": dict(rig.sup.watchdogs.counts),
        "max_nu": nu_max, "max_nu_clamped": nu_clamped,
        "t_nu_over_2pct_s": over2, "t_nu_over_5pct_s": over5, "point": point,
        "W_slip_stop": None if w_at is None or w_end is None else w_end - w_at,
        "W_slip_fault": None if w_inj is None or w_end is None else w_end - w_inj,
        "sim_events": [e for e in (sim.events if sim is not None else [])
                       if "watchdog" in e or "tripped" in e][:4],
        "sim_time_s": res.sim_time, "wall_s": res.wall_time,
    }


def _fault_text(text: str) -> str:
    """'RUNNING -> FAULT: fault: X' -> 'X' (what detected it)."""
    return text.split("fault: ", 1)[1] if "fault: " in text else text


def _condition_time(watchdogs, signal: str, sensors: list, wcfg) -> float | None:
    """When a frozen ``signal`` first disagrees with its encoder beyond the plausibility
    tolerance (the catalogue's condition of a stuck sensor), from the rig's own sensor
    log; None if it never does in the run."""
    pair = next(((enc, ratio) for shaft, enc, ratio in watchdogs.plausibility if shaft == signal),
                None)
    if pair is None or not sensors:
        return None
    enc, ratio = pair
    frozen = sensors[0][1].get(signal)
    for t, m in sensors:
        e = m.get(enc)
        if frozen is None or e is None:
            continue
        e = e / ratio
        tol = wcfg.plausibility_tol_rad_s + wcfg.plausibility_frac * max(abs(frozen), abs(e))
        if abs(frozen - e) > tol:
            return t
    return None


def deadline_s(rec: dict) -> float | None:
    """Latest detection time the bound allows [s]: injection + bound, or for a stuck
    sensor the later of the injection and the condition's onset + bound."""
    if rec["bound_ms"] is None:
        return None
    ref = rec["inject_s"]
    if rec["stuck_signal"] is not None or rec.get("gross_slip"):
        if rec["condition_s"] is None:
            return math.inf        # the condition never held: any detection is early
        ref = max(ref, rec["condition_s"])
    return ref + rec["bound_ms"] / 1000.0


def judge(rec: dict) -> list[str]:
    """Every check of the issue the record fails, one line each (empty: handled)."""
    p = []
    bound = rec["bound_ms"]
    if not rec.get("injected", True):
        return [f"not injected: the run ended at {rec['sim_time_s']:.2f} s, before "
                f"{rec['inject_s']:g} s"]
    if rec["faults_before_injection"]:
        p.append(f"fault before the injection: {rec['faults_before_injection'][0]}")
    if rec.get("F_s_max") is not None and rec["F_s_max"] > rec["F_s_hard"]:
        p.append(f"clamping force {rec['F_s_max'] / 1e3:.1f} kN over the F_s hard limit "
                 f"{rec['F_s_hard'] / 1e3:g} kN (the sheaves' protection)")
    harmless = (rec["outcome"] == "stop" and rec.get("gross_slip")
                and rec["condition_s"] is None and rec["detected_s"] is None)
    if harmless:            # the clamping still sufficed: no slip, nothing to detect
        if not rec["ok"]:
            p.append(f"the run stopped though the belt never slipped: {rec['reason']}")
        if not rec["max_nu"] < NU_MAX:
            p.append(f"max |nu| {100 * rec['max_nu']:.1f} % >= {100 * NU_MAX:g} %")
    elif rec["outcome"] == "stop":
        if rec["detected_s"] is None:
            p.append(f"not detected (run {'completed' if rec['ok'] else 'ended'}: {rec['reason']})")
        elif rec["detected_s"] > deadline_s(rec) + 1e-6:
            p.append(f"detected after {rec['detection_ms']:.1f} ms > bound {bound:g} ms")
        if rec["ok"] or rec["exit"] == 0:
            p.append("run ended with exit 0")
        if rec["final_state"] != "FAULT":
            p.append(f"final state {rec['final_state']}, not FAULT")
        if rec["detected_s"] is not None and rec["stop_reason"] != rec["first_fault"]:
            p.append(f"the safe stop did not start on the fault (stop: {rec['stop_reason']})")
        if not rec["stop_done"]:
            p.append("safe stop not done at the end of the run")
        if not rec["rig_disabled"]:
            p.append("the rig's last commands leave amplifiers enabled")
        if not rec["gross_slip"] and not rec["max_nu"] < NU_MAX:
            p.append(f"max |nu| {100 * rec['max_nu']:.1f} % >= {100 * NU_MAX:g} % after the "
                     "injection")
        if rec["gross_slip"]:
            cap = min(rec["slip_floor"] + GROSS_SLIP_MARGIN, NU_MAX)
            if not rec["max_nu"] < cap + 1e-12:
                p.append(f"max |nu| {100 * rec['max_nu']:.2f} % over {100 * cap:.2g} % (the "
                         f"slip floor {100 * rec['slip_floor']:g} % + "
                         f"{100 * GROSS_SLIP_MARGIN:g} point, under {100 * NU_MAX:g} %)")
    else:
        if not rec["ok"]:
            p.append(f"tolerated fault stopped the run: {rec['reason']}")
        if rec["detected_s"] is not None:
            p.append(f"fault event for a tolerated fault: {rec['first_fault']}")
        if bound is not None:
            if rec["first_warning"] is None or rec["warning_ms"] > bound + 1e-6:
                p.append(f"not counted: no warning within {bound:g} ms of the injection")
            if sum(rec["counts"].values()) == 0:
                p.append("not counted: no watchdog counter raised")
        if not rec["max_nu"] < NU_MAX:
            p.append(f"max |nu| {100 * rec['max_nu']:.1f} % >= {100 * NU_MAX:g} % after the injection")
    return p


def device_problems(rec: dict) -> list[str]:
    """What the simulated devices show at the end of a 'stop' run: a device still enabled
    did not receive a disabling command (it is left to its own watchdog)."""
    if rec["outcome"] != "stop" or not rec["devices_enabled"]:
        return []
    return [f"devices still enabled at the end: {', '.join(rec['devices_enabled'])}"]


def _one(args) -> dict:
    name, kw = args
    return run_fault(name, **kw)


def run_suite(names: list[str] | None = None, *, jobs: int = 1, at: float = INJECT_AT_S,
              sequence: str | Path = SEQUENCE, log_dir: str | Path | None = None,
              config: str | None = None) -> list[dict]:
    """Every catalogue fault (or ``names``), one run each, ``jobs`` runs at a time
    (separate processes: the runs are deterministic and independent). Catalogue order."""
    _, faults = _faults(config)
    names = [f.name for f in faults] if names is None else list(names)
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    kw = {"at": at, "sequence": str(sequence), "log_dir": None if log_dir is None else str(log_dir),
          "config": config}
    return _pool([(n, kw) for n in names], jobs)


def default_jobs() -> int:
    """One run per CPU this process may use (a run is one busy process plus its logger)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:      # pragma: no cover
        return max(1, os.cpu_count() or 1)


def _detection_cell(r: dict) -> str:
    if r["outcome"] == "stop":
        if r["detection_ms"] is None:
            return "not detected"
        cell = f"{r['detection_ms']:.0f}"
        if r["stuck_signal"] is not None:
            if r["condition_s"] is None or r["condition_s"] > r["detected_s"]:
                held = ("never held in the run" if r["condition_s"] is None else
                        f"held only at +{1000 * (r['condition_s'] - r['inject_s']):.0f} ms")
                cell += f" (before the bound's condition, which {held})"
            else:
                cell += f" ({1000 * (r['detected_s'] - r['condition_s']):.0f} after the condition held)"
        return cell
    if r["bound_ms"] is None:
        return "-"
    return "-" if r["warning_ms"] is None else f"{r['warning_ms']:.0f}"


def _nu_cell(r: dict) -> str:
    cell = f"{100 * r['max_nu']:.2f} %"
    if r["gross_slip"]:
        cell += " (the fault is gross slip)"
    elif r["max_nu"] >= NU_MAX:
        cell += f" ({100 * r['max_nu_clamped']:.2f} % while F_s > {CLAMPED_N / 1000:g} kN)"
    if r["outcome"] == "stop" and r.get("W_slip_stop") is not None:
        cell += f", W_slip {r['W_slip_stop']:.2f} J"
    return cell


def markdown_table(records: list[dict]) -> str:
    """The table of docs/faults.md: name | what | outcome | bound ms | measured detection ms | max nu
    during the stop (max |nu| from the injection to the end; the slip work W_slip_stop).
    A failed check shows as **FAILS: ...**; one that every 'stop' row fails is written
    once under the table."""
    stops = [set(r["problems"]) for r in records if r["outcome"] == "stop"]
    common = set.intersection(*stops) if len(stops) > 1 else set()
    lines = ["| name | what | outcome | bound ms | measured detection ms | max nu during the stop |",
             "|---|---|---|---|---|---|"]
    for r in records:
        if r["outcome"] == "stop":
            outcome = (f"stop: detected by {r['first_fault']}; exit {r['exit']}, "
                       f"{r['final_state']}, safe stop {'done' if r['stop_done'] else 'NOT done'}"
                       if r["first_fault"] else "stop")
        elif r["bound_ms"] is None:
            outcome = "tolerate: run completed (nothing has to detect it)"
        else:
            outcome = f"tolerate: run completed; counted: {r['first_warning']}"
        own = [p for p in r["problems"] if p not in common]
        if own:
            outcome += " **FAILS: " + "; ".join(own) + "**"
        bound = "-" if r["bound_ms"] is None else f"{r['bound_ms']:g}"
        cells = [f"`{r['name']}`", r["what"], outcome, bound, _detection_cell(r), _nu_cell(r)]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    for p in sorted(common):
        lines.append("")
        lines.append(f"**Every 'stop' fault FAILS: {p}.**")
    return "\n".join(lines)


# -- the sweep: every fault at points spread over a run ----------------------------------
def reference_duration(sequence, config: str | None = None) -> float:
    """The rig time [s] a fault-free lockstep run of ``sequence`` takes to its end (the
    sweep's points lie inside the run as run, not the sequence's nominal schedule: a
    wait for standstill or a shift ends when the rig gets there)."""
    from rig.session import Session
    from rig.errors import UserError
    res = Session(str(sequence), bus="sim", fast=True, config=config, no_log=True).run()
    if not res.ok:
        raise UserError(f"{sequence}: the fault-free reference run did not complete "
                        f"({res.reason}); a sweep needs a run that completes")
    return float(res.sim_time)


def sweep_points(sequence, points: int | None = None, every: float | None = None,
                 config: str | None = None, duration: float | None = None) -> list[float]:
    """Injection times [s] over the fault-free run's duration (``duration``, else
    reference_duration): ``points`` evenly spread, each in the middle of its share of
    the run, or one ``every`` seconds from every/2 on. Deterministic."""
    from rig.errors import UserError
    if points is not None and points < 1:
        raise UserError("--points must be at least 1")
    if points is None and (every is None or not math.isfinite(every) or every <= 0):
        raise UserError("--every must be a number of seconds > 0")
    total = reference_duration(sequence, config) if duration is None else duration
    if points is not None:
        return [round(total * (k + 0.5) / points, 3) for k in range(points)]
    out, t = [], every / 2
    while t < total:
        out.append(round(t, 3))
        t += every
    return out


def run_sweep(sequence, times: list[float], names: list[str] | None = None, *,
              jobs: int = 1, log_dir=None, config: str | None = None) -> list[dict]:
    """Every catalogue fault (or ``names``) injected at each of ``times`` into its own
    run of ``sequence``: one record per (fault, time), in catalogue order then time."""
    _, faults = _faults(config)
    names = [f.name for f in faults] if names is None else list(names)
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    work = []
    for n in names:
        for at in times:
            sub = None if log_dir is None else str(Path(log_dir) / f"{n}@{at:g}")
            if sub is not None:
                Path(sub).mkdir(parents=True, exist_ok=True)
            work.append((n, {"at": at, "sequence": str(sequence), "log_dir": sub,
                             "config": config}))
    return _pool(work, jobs)


def _pool(work: list, jobs: int) -> list[dict]:
    if jobs <= 1 or len(work) <= 1:
        return [_one(w) for w in work]
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")     # no inherited threads, loggers, buses
    with ProcessPoolExecutor(max_workers=min(jobs, len(work)), mp_context=ctx) as pool:
        return list(pool.map(_one, work))


def sweep_summary(records: list[dict]) -> list[dict]:
    """Per fault (catalogue order): points run, points failed, and the worst point (the
    first failing one, else the one of the largest max |nu|) with its figures."""
    out: dict[str, dict] = {}
    for r in records:
        row = out.setdefault(r["name"], {"name": r["name"], "points": 0, "failed": 0,
                                         "worst": None})
        row["points"] += 1
        row["failed"] += bool(r["problems"])
        w = row["worst"]
        if (w is None or (bool(r["problems"]), r["max_nu"]) > (bool(w["problems"]),
                                                                 w["max_nu"])):
            row["worst"] = r
    return list(out.values())


def _pt(r: dict) -> str:
    p = r.get("point") or {}
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)
    return (f"t {r['inject_s']:g} s: r_g {f(p.get('r_g'), '.2f')}, omega_p "
            f"{f(p.get('omega_p'), '.0f')} rad/s, T_load {f(p.get('T_load'), '.0f')} N m, "
            f"F_s {f(None if p.get('F_s') is None else p['F_s'] / 1e3, '.1f')} kN")


def sweep_markdown(records: list[dict]) -> str:
    """The sweep's table of docs/faults.md: per fault the worst point of the sweep."""
    lines = ["| name | points (failed) | worst point | detection ms | max nu | time over 2 % / 5 % | slip work J | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for row in sweep_summary(records):
        w = row["worst"]
        det = "-" if w["detection_ms"] is None else f"{w['detection_ms']:.0f}"
        work = "-" if w.get("W_slip_fault") is None else f"{w['W_slip_fault']:.2f}"
        verdict = "ok" if not w["problems"] else "FAILS: " + "; ".join(w["problems"])
        cells = [f"`{row['name']}`", f"{row['points']} ({row['failed']})", _pt(w), det,
                 f"{100 * w['max_nu']:.2f} %",
                 f"{w['t_nu_over_2pct_s'] * 1e3:.0f} / {w['t_nu_over_5pct_s'] * 1e3:.0f} ms",
                 work, verdict]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)


def sweep_plot(records: list[dict], path) -> None:
    """Max |nu| [%] against the injection time over the run, one line per fault."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.commands.plot import save_png
    fig, ax = plt.subplots(figsize=(10, 5))
    for row in sweep_summary(records):
        rs = sorted((r for r in records if r["name"] == row["name"]),
                    key=lambda r: r["inject_s"])
        ax.plot([r["inject_s"] for r in rs], [100 * r["max_nu"] for r in rs], marker=".",
                label=row["name"])
    ax.axhline(100 * NU_MAX, color="k", lw=0.8, ls="--")
    ax.set_xlabel("injection time [s]")
    ax.set_ylabel("max |nu| from the injection to the end [%]")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    save_png(plt, fig, path)


__all__ = ["run_fault", "run_suite", "judge", "markdown_table", "is_gross_slip",
           "default_jobs", "SEQUENCE", "INJECT_AT_S", "NU_MAX", "sweep_points", "reference_duration", "run_sweep",
           "sweep_summary", "sweep_markdown", "sweep_plot"]
