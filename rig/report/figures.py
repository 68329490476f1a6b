"""What a run's report says, read from its log alone (docs/report.md defines each figure).

``run_summary(path)`` returns a JSON-able dict: the run (metadata), its steps, outcome
and reason, faults and warnings, the key figures, the configuration files and the
problems met reading the log; ``series`` beside it holds the columns the Figure 8 and 9
plots are drawn from (rig/commands/plot.py draws them).

Where the numbers come from:
- measured: the rig's sensors and its estimates from them (/rig/sensors: nu from the
  shaft speeds and the ratio estimate, F_s_est from the secondary servo torque),
  the loop's own timing (/rig/timing), the raw frames (/can/rx, through the rig's own
  device layer, rig.can.endpoint.Endpoint, as the run received them);
- simulated: the plant model's state (/plant/truth: nu, F_s, the slip work W_slip), on
  the simulated rig only.
"""
from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["run_summary", "SERIES_TOPICS"]

SERIES_TOPICS = ("/rig/sensors", "/rig/commands", "/rig/setpoints", "/rig/controllers",
                 "/rig/timing", "/rig/events", "/plant/truth")
_FIELDS = {
    "/rig/sensors": {"r_g", "nu", "omega_p", "omega_s", "T_in", "T_ds", "T_mp_act",
                     "T_ms_act", "T_s_est", "F_s_est"},
    "/rig/commands": {"T_mp", "T_ms", "state"},
    "/rig/setpoints": {"r_g", "shift_rate"},
    "/rig/controllers": {"r_g_ref", "r_g_dot_ref"},
    "/rig/timing": {"lateness_us", "compute_us", "overruns", "missed"},
    "/rig/events": {"t", "level", "text"},
    "/plant/truth": {"r_g", "nu", "T_p", "T_s", "S_0", "S_1", "Q_0", "F_p", "F_s", "phi_1",
                     "phi_2", "W_slip"},
}
SHIFT_RATE_MIN = 1e-9          # 1/s: the ratio reference moves (a shift) above this
_STEP_START = re.compile(r"^step (\d+)/(\d+) '(.*)' started$")
_STEP_DONE = re.compile(r"^step (\d+)/(\d+) '(.*)' completed after ([0-9.]+) s$")
_SEQ_DONE = re.compile(r"^sequence '.*' completed in ")
_SEQ_ABORT = re.compile(r"^sequence '.*' aborted in .*?: (.*)$")


def run_summary(path: str) -> tuple[dict, dict]:
    """(summary, series) of the log at ``path``; UserError when it is not a log at all."""
    from rig.commands.plot import load_series
    from rig.log import LogReader

    scan = LogReader(path)                       # UserError: missing, empty, not MCAP
    for _ in scan.messages(topics=()):
        pass
    problems = [str(p) for p in scan.problems]
    found: list = []
    series = load_series(path, topics=SERIES_TOPICS, fields=_FIELDS, problems=found,
                         text=True)
    _add(problems, found)
    meta = scan.metadata.get("run", {})
    cfg, notes = _config(path)
    out = {
        "log": str(path),
        "run": dict(meta),
        "library": scan.library,
        "complete": scan.complete,
        "topics": sorted(scan.channels),
        "attachments": {n: {"media_type": a.media_type, "bytes": len(a.data), "text": a.text}
                        for n, a in scan.attachments.items()},
        "notes": notes,
    }
    events = series.get("/rig/events", {})
    ev = list(zip(events.get("log_t", []), events.get("level", []), events.get("text", [])))
    out["steps"] = _steps(ev, _end_time(series))
    out["events"] = [{"t": _f(t), "level": lv, "text": tx} for t, lv, tx in ev
                     if lv in ("fault", "warning", "inject")]
    out["outcome"] = _outcome(ev, series.get("/rig/commands", {}).get("state", []),
                              "/rig/commands" in scan.channels)
    out["figures"] = _figures(series, cfg)
    frames, frame_problems = _frames(path, cfg)
    out["figures"]["frames"] = frames
    _add(problems, frame_problems)
    out["problems"] = problems
    return out, series


def _add(problems: list, more) -> None:
    for p in more:
        text = str(p)
        if text not in problems:
            problems.append(text)


def _f(x) -> float | None:
    """A finite float for JSON, None otherwise."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _config(path: str):
    """(the run's RigConfig and dt, or None; notes): the log's own rig.yaml."""
    from rig.errors import UserError
    from rig.replay.logfile import ReplayLog
    try:
        log = ReplayLog(path)
        return (log.rig, log.dt), list(log.notes)
    except UserError as exc:
        return None, [f"the log's configuration does not load ({exc}): defaults used"]


def _end_time(series: dict) -> float:
    return max((float(d["log_t"][-1]) for d in series.values() if len(d.get("log_t", ()))),
               default=0.0)


def _steps(events, t_end: float) -> list[dict]:
    """Each step: number, name, start [s of log time], duration [s], status."""
    steps: dict[int, dict] = {}
    t0 = None
    for t, level, text in events:
        if level != "sequence" or not isinstance(text, str):
            continue
        m = _STEP_START.match(text)
        if m:
            k = int(m.group(1))
            steps[k] = {"step": k, "of": int(m.group(2)), "name": m.group(3), "start_s": _f(t),
                        "duration_s": None, "status": "not completed"}
            continue
        m = _STEP_DONE.match(text)
        if m and int(m.group(1)) in steps:
            s = steps[int(m.group(1))]
            s["duration_s"] = float(m.group(4))
            s["status"] = "completed"
    for s in steps.values():
        if s["status"] != "completed" and s["start_s"] is not None:
            s["duration_s"] = max(0.0, _event_end(events, t_end) - s["start_s"])
    return [steps[k] for k in sorted(steps)]


def _event_end(events, t_end: float) -> float:
    ts = [t for t, _, _ in events if _f(t) is not None]
    return max(ts + [t_end]) if ts else t_end


def _outcome(events, states, rig_log: bool = True) -> dict:
    """As the rig's summary judges a run: the sequence completed, the rig ended SAFE, no
    fault; else the first abort reason or fault. ``ok`` None: not a run's log."""
    final = states[-1] if states else None
    if not rig_log:
        return {"ok": None, "reason": "no /rig/commands: not the log of a rig run (rig sim's "
                "own log?): no outcome", "final_state": None, "faults": 0,
                "warnings": sum(1 for _, lv, _ in events if lv == "warning")}
    completed = any(lv == "sequence" and _SEQ_DONE.match(tx or "") for _, lv, tx in events)
    abort = next((m.group(1) for _, lv, tx in events if lv == "sequence"
                  for m in [_SEQ_ABORT.match(tx or "")] if m), None)
    faults = [tx for _, lv, tx in events if lv == "fault"]
    ok = completed and final == "SAFE" and not faults and abort is None
    if ok:
        reason = "sequence completed, rig SAFE"
    elif abort:
        reason = f"sequence aborted: {abort}"
    elif faults:
        reason = faults[0]
    elif final in ("SAFE", "FAULT", "ESTOP"):
        reason = f"run ended in {final}"
    else:
        reason = (f"the log ends with the rig in {final or 'no known state'}: the run's "
                  f"end is not in the log")
    return {"ok": ok, "reason": reason, "final_state": final,
            "faults": len(faults), "warnings": sum(1 for _, lv, _ in events if lv == "warning")}


def _at(t_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index into ``t_ref`` of the last sample at or before each time of ``t`` (-1: none)."""
    return np.searchsorted(t_ref, t, side="right") - 1


def _stats(x: np.ndarray, t: np.ndarray | None = None) -> dict:
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    if t is not None:
        t = np.asarray(t)[ok]
    x = x[ok]
    if not len(x):
        return {"samples": 0, "mean": None, "max": None, "t_max_s": None}
    i = int(np.argmax(x))
    return {"samples": int(len(x)), "mean": float(np.mean(x)), "max": float(x[i]),
            "t_max_s": float(t[i]) if t is not None else None}


def _put(out: dict, key: str, d: dict, field: str, mask, t, f, source: str) -> None:
    """out[key]: the stats of d[field] (through ``f``) where ``mask``, and their source."""
    if field in d:
        x = d[field][mask]
        out[key] = dict(_stats(f(x) if f is not None else x, t[mask]), source=source)


def _figures(series: dict, cfg) -> dict:
    """The key figures (docs/report.md): numbers, their units, what is measured."""
    rc = cfg[0] if cfg else None
    omega_min = rc.limits.nu_omega_min if rc else 10.0
    torque_min = rc.safe_stop.shaft_torque_zero_Nm if rc else 5.0
    sen = series.get("/rig/sensors", {})
    cmd = series.get("/rig/commands", {})
    tru = series.get("/plant/truth")
    ctl = series.get("/rig/controllers", {})
    tim = series.get("/rig/timing", {})
    out: dict = {"loaded_when": {"state": "RUNNING", "omega_p_min_rad_s": omega_min,
                                 "shaft_torque_min_Nm": torque_min}}
    st = np.asarray(cmd.get("state", []), dtype=object)
    t_cmd = np.asarray(cmd.get("log_t", []))

    def running_at(t):
        if not len(t_cmd):
            return np.zeros(len(t), dtype=bool)
        i = _at(t_cmd, t)
        return (i >= 0) & (st[np.clip(i, 0, None)] == "RUNNING")

    ts = np.asarray(sen.get("log_t", []))
    if len(ts):
        run = running_at(ts)
        torque = np.fmax(np.abs(sen.get("T_in", np.full(len(ts), np.nan))),
                         np.abs(sen.get("T_ds", np.full(len(ts), np.nan))))
        loaded = run & (np.abs(sen.get("omega_p", np.zeros(len(ts)))) >= omega_min) & (
            torque >= torque_min)
        out["loaded_s"] = float(np.sum(loaded)) * (cfg[1] if cfg else 1e-3)
        _put(out, "nu_loaded", sen, "nu", loaded, ts, np.abs,
             "measured (estimate from the shaft speeds and r_g)")
        _put(out, "F_s_running", sen, "F_s_est", run, ts, None,
             "measured (estimate from the secondary servo torque)")
    else:
        loaded = run = np.zeros(0, dtype=bool)
    if tru is not None and len(tru.get("log_t", ())):
        tt = tru["log_t"]
        if len(ts):
            j = _at(ts, tt)
            ok = j >= 0
            tl = np.zeros(len(tt), dtype=bool)
            tr = np.zeros(len(tt), dtype=bool)
            tl[ok] = loaded[j[ok]]
            tr[ok] = run[j[ok]]
        else:
            tl = tr = np.zeros(len(tt), dtype=bool)
        _put(out, "nu_loaded_sim", tru, "nu", tl, tt, np.abs, "simulated (/plant/truth)")
        _put(out, "F_s_running_sim", tru, "F_s", tr, tt, None, "simulated (/plant/truth)")
        if "W_slip" in tru:
            w = tru["W_slip"]
            fin = np.isfinite(w)
            dw = np.diff(w, prepend=w[0] if len(w) else 0.0)
            out["slip_work"] = {
                "run_J": float(w[fin][-1] - w[fin][0]) if fin.any() else None,
                "running_J": float(np.nansum(dw[tr])) if len(w) else None,
                "source": "simulated (/plant/truth W_slip; a real rig does not measure it)"}
    tc = np.asarray(ctl.get("log_t", []))
    if len(tc) and len(ts) and "r_g_ref" in ctl and "r_g" in sen:
        j = _at(ts, tc)
        same = (j >= 0) & (ts[np.clip(j, 0, None)] == tc)
        shift = same & running_at(tc) & (np.abs(ctl.get("r_g_dot_ref", np.zeros(len(tc))))
                                         > SHIFT_RATE_MIN)
        e = ctl["r_g_ref"][shift] - sen["r_g"][j[shift]]
        e = e[np.isfinite(e)]
        out["r_g_tracking"] = {
            "samples": int(len(e)),
            "shift_s": float(len(e)) * (cfg[1] if cfg else 1e-3),
            "rms": float(np.sqrt(np.mean(e * e))) if len(e) else None,
            "max_abs": float(np.max(np.abs(e))) if len(e) else None,
            "source": "measured: r_g estimate (/rig/sensors) against the ratio reference "
                      "(/rig/controllers r_g_ref) while it moves"}
    if len(tim.get("log_t", ())):
        def pct(x):
            x = x[np.isfinite(x)]
            if not len(x):
                return {"p50": None, "p99": None, "max": None}
            return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
                    "max": float(np.max(x))}
        out["loop"] = {"cycles": int(len(tim["log_t"])),
                       "lateness_us": pct(tim.get("lateness_us", np.zeros(0))),
                       "compute_us": pct(tim.get("compute_us", np.zeros(0))),
                       "overruns": _last_int(tim.get("overruns")),
                       "missed": _last_int(tim.get("missed"))}
    return out


def _last_int(x) -> int | None:
    if x is None or not len(x):
        return None
    v = x[np.isfinite(x)]
    return int(v[-1]) if len(v) else None


def _frames(path: str, cfg) -> tuple[dict, list]:
    """The received frames through the rig's device layer (the run's rig.yaml and DBC):
    accepted, lost (alive-counter gaps), rejected (length, checksum, counter, decode)."""
    from rig.can.endpoint import Endpoint
    from rig.log import LogReader
    from rig.replay.logfile import CAN_CHECKS, frame_of
    if cfg is None:
        return {"computed": False, "why": "the log's configuration does not load"}, []
    rc, dt = cfg
    reader = LogReader(path, checks=CAN_CHECKS)
    ep = Endpoint.rig(rc.can, dt)
    batch: list = []
    t_cycle = None
    n = 0
    for _, t, m in reader.messages(["/can/rx"]):
        if t != t_cycle and batch:
            ep.ingest(batch, t_cycle * 1e-9)
            batch = []
        t_cycle = t
        batch.append(frame_of(m))
        n += 1
    if batch:
        ep.ingest(batch, t_cycle * 1e-9)
    s = ep.stats
    rejected = {k: int(s.get(k, 0)) for k in ("length", "checksum", "counter", "decode")}
    return {"computed": True, "received": n, "accepted": int(s.get("accepted", 0)),
            "lost": int(s.get("lost", 0)), "rejected": rejected,
            "rejected_total": sum(rejected.values()),
            "unknown_id": int(s.get("unknown_id", 0))}, reader.problems
