"""`rig analyze`: a run's log reduced to tables and plots (docs/procedures.md).

Measurement windows (the `record` steps' events, rig.sequence.model.parse_record_event)
become one row each of the window table, from /rig/sensors (every cycle) and
/rig/setpoints:

    name, r_g_set, omega_p_set [rad/s], T_load_set, T_ms_set [N m]  the point as commanded
    t_start, t_end, duration [s] (sequence time), samples
    r_g, omega_p, omega_s, T_in, T_ds, nu, F_s_est: mean and std (_std) [SI]
    P_in = mean(T_in omega_p), P_out = mean(T_ds omega_s / i_fd) [W]: T_ds is measured
        after the rig's final drive (i_fd, plant parameters of the log), so the driveshaft
        turns at omega_s / i_fd
    efficiency = P_out / P_in [-], P_loss = P_in - P_out [W]
    P_mp = mean(T_mp_act omega_mp), P_ms = mean(T_ms_act omega_ms), P_act = P_mp + P_ms
        (the servos' mechanical power, signed), P_act_abs = mean(|.| + |.|) [W]
    P_el_mp, P_el_ms [W]: mean(U I) where the amplifiers report voltage and current
        (I_mp, U_mp / I_ms, U_ms in /rig/sensors); empty when they do not (this rig's DBC)
    steady (true/false/empty), flags, valid

A window is flagged, never averaged silently: 'not steady' (its steady step timed out),
'no steady step' (none before it, --map), 'cut short' (no end event, ended by an abort,
or shorter than planned), 'fault' (a fault event inside it, or the rig not RUNNING);
``valid`` is false then, and the plots leave it out (drawn as an x).

A drive-cycle log (drive_mode driver) also gets the cycle table: speed tracking error
(RMS, max), energy in and out, average efficiency, time per regime, slip statistics and
the clamping-force histogram.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import UserError
from rig.sequence.model import parse_record_event

__all__ = ["read_columns", "windows", "window_table", "cycle_table", "analyze",
           "WINDOW_COLUMNS"]

SENSORS = ("omega_p", "omega_s", "T_in", "T_ds", "r_g", "nu", "F_s_est", "T_mp_act",
           "omega_mp", "T_ms_act", "omega_ms")
WINDOW_COLUMNS = (
    ("name", ""), ("r_g_set", "-"), ("omega_p_set", "rad/s"), ("T_load_set", "N m"),
    ("T_ms_set", "N m"), ("t_start", "s"), ("t_end", "s"), ("duration", "s"),
    ("samples", ""),
    ("r_g", "-"), ("r_g_std", "-"), ("omega_p", "rad/s"), ("omega_p_std", "rad/s"),
    ("omega_s", "rad/s"), ("omega_s_std", "rad/s"), ("T_in", "N m"), ("T_in_std", "N m"),
    ("T_ds", "N m"), ("T_ds_std", "N m"), ("P_in", "W"), ("P_out", "W"),
    ("efficiency", "-"), ("P_loss", "W"), ("nu", "-"), ("nu_std", "-"),
    ("F_s_est", "N"), ("F_s_est_std", "N"), ("P_mp", "W"), ("P_ms", "W"), ("P_act", "W"),
    ("P_act_abs", "W"), ("P_el_mp", "W"), ("P_el_ms", "W"), ("steady", ""), ("flags", ""),
    ("valid", ""))
NU_OMEGA_MIN = 10.0   # rad/s: slip statistics while omega_p is at least this


def read_columns(path, topics, fields: dict | None = None) -> dict:
    """{topic: {"t_ns": int64 array, field: array}} (numbers as float, None -> NaN; text
    as object arrays) of the topics asked for, only ``fields[topic]`` where given; the
    log's problems are one line each in ``["_problems"]``."""
    from rig.log import read_log
    rows: dict = {t: {"t_ns": []} for t in topics}
    keep = {t: (set(fields[t]) if fields and t in fields else None) for t in topics}
    problems: list = []
    for topic, t_ns, msg in read_log(path, topics=topics, problems=problems):
        d = rows[topic]
        d["t_ns"].append(t_ns)
        k_only = keep[topic]
        for k, v in msg.items():
            if k_only is None or k in k_only:
                d.setdefault(k, []).append(v)
    out = {}
    for topic, d in rows.items():
        cols = {"t_ns": np.asarray(d.pop("t_ns"), dtype=np.int64)}
        n = len(cols["t_ns"])
        for k, v in d.items():
            if len(v) != n:
                continue                      # a field some messages lack: not a column
            try:
                cols[k] = np.array(v, dtype=float)      # None -> NaN
            except (TypeError, ValueError):
                cols[k] = np.array(v, dtype=object)
        out[topic] = cols
    out["_problems"] = [str(p) for p in problems]
    return out


@dataclass
class Window:
    name: str
    t0_ns: int
    t1_ns: int | None
    start: dict
    end: dict | None
    faults: list


def windows(events: dict) -> list[Window]:
    """The record windows of /rig/events columns, in order; a start without an end runs
    to the end of the log (t1_ns None)."""
    out: list[Window] = []
    open_: dict[str, Window] = {}
    texts = events.get("text", [])
    levels = events.get("level", [])
    times = events.get("t_ns", [])
    for t_ns, level, text in zip(times, levels, texts):
        if level == "fault" or (isinstance(text, str) and text.startswith("fault")):
            for w in open_.values():
                w.faults.append(str(text))
        if level != "sequence" or not isinstance(text, str):
            continue
        rec = parse_record_event(text)
        if rec is None:
            continue
        which, payload = rec
        name = str(payload.get("name", ""))
        if which == "start":
            w = Window(name, int(t_ns), None, payload, None, [])
            open_[name] = w
            out.append(w)
        elif name in open_:
            w = open_.pop(name)
            w.t1_ns, w.end = int(t_ns), payload
    return out


def _stats(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if not len(x):
        return math.nan, math.nan
    return float(np.mean(x)), float(np.std(x))


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else math.nan


def window_table(cols: dict, i_fd: float, dt: float, map_mode: bool = False) -> list[dict]:
    """One row per record window (module docstring)."""
    sen, sp, cmd = cols["/rig/sensors"], cols.get("/rig/setpoints", {}), cols.get("/rig/commands", {})
    end_ns = int(sen["t_ns"][-1]) + 1 if len(sen["t_ns"]) else 0
    rows = []
    for w in windows(cols.get("/rig/events", {})):
        t1 = w.t1_ns if w.t1_ns is not None else end_ns
        m = (sen["t_ns"] >= w.t0_ns) & (sen["t_ns"] < t1)
        row = {"name": w.name, "samples": int(m.sum())}
        flags = []
        if w.end is None:
            flags.append("cut short (no end: the run ended inside the window)")
        elif "cut" in w.end:
            flags.append(f"cut short ({w.end['cut']})")
        elif w.end.get("duration", 0.0) < w.start.get("planned", 0.0) - dt:
            flags.append(f"cut short ({w.end.get('duration'):g} of "
                         f"{w.start.get('planned'):g} s)")
        steady = w.start.get("steady")
        if steady is False:
            flags.append("not steady (its steady step timed out)")
        elif steady is None and map_mode:
            flags.append("no steady step before it")
        if w.faults:
            flags.append(f"fault: {w.faults[0]}")
        if len(cmd.get("t_ns", ())) and "state" in cmd:
            mc = (cmd["t_ns"] >= w.t0_ns) & (cmd["t_ns"] < t1)
            states = set(cmd["state"][mc])
            if states - {"RUNNING"}:
                flags.append(f"fault: rig {', '.join(sorted(map(str, states - {'RUNNING'})))} "
                             "during the window")
        row["t_start"] = w.start.get("start", math.nan)
        row["t_end"] = w.end.get("end", math.nan) if w.end else math.nan
        row["duration"] = w.end.get("duration", math.nan) if w.end else math.nan
        if len(sp.get("t_ns", ())):
            ms = (sp["t_ns"] >= w.t0_ns) & (sp["t_ns"] < t1)
            for key in ("r_g", "omega_p", "T_load", "T_ms"):
                v = sp[key][ms] if key in sp else np.array([])
                row[f"{key}_set"] = float(v[0]) if len(v) else math.nan
        for key in ("r_g", "omega_p", "omega_s", "T_in", "T_ds", "nu", "F_s_est"):
            row[key], row[f"{key}_std"] = _stats(sen[key][m]) if key in sen else (math.nan,
                                                                                 math.nan)
        wp, ws, Ti, Td = (sen[k][m] for k in ("omega_p", "omega_s", "T_in", "T_ds"))
        row["P_in"] = _mean(Ti * wp)
        row["P_out"] = _mean(Td * ws / i_fd)
        row["efficiency"] = row["P_out"] / row["P_in"] if row["P_in"] > 0 else math.nan
        row["P_loss"] = row["P_in"] - row["P_out"]
        pmp = sen["T_mp_act"][m] * sen["omega_mp"][m]
        pms = sen["T_ms_act"][m] * sen["omega_ms"][m]
        row["P_mp"], row["P_ms"] = _mean(pmp), _mean(pms)
        row["P_act"] = row["P_mp"] + row["P_ms"]
        row["P_act_abs"] = _mean(np.abs(pmp) + np.abs(pms))
        for servo in ("mp", "ms"):
            I, U = sen.get(f"I_{servo}"), sen.get(f"U_{servo}")
            row[f"P_el_{servo}"] = _mean(I[m] * U[m]) if I is not None and U is not None \
                else None
        if row["samples"] == 0:
            flags.append("no samples")
        row["steady"] = steady
        row["flags"] = "; ".join(flags)
        row["valid"] = not flags
        rows.append(row)
    return rows


def _aligned(a: dict, b: dict, keys_b) -> dict:
    """b's columns at a's log times (both logged every cycle at the cycle's time)."""
    idx = np.searchsorted(b["t_ns"], a["t_ns"])
    idx = np.clip(idx, 0, len(b["t_ns"]) - 1)
    return {k: b[k][idx] for k in keys_b if k in b}


def cycle_table(cols: dict, i_fd: float, dt: float, F_bin: float = 1000.0):
    """(summary rows [{quantity, value, unit}], histogram rows, series for plots) of the
    drive-cycle part of a log (setpoint drive_mode 'driver'); None if it has none."""
    sp = cols.get("/rig/setpoints", {})
    if "drive_mode" not in sp or not np.any(sp["drive_mode"] == "driver"):
        return None
    sen = cols["/rig/sensors"]
    spa = _aligned(sen, sp, ("drive_mode", "v_vehicle", "a_vehicle", "r_wheel", "i_final",
                             "r_g"))
    cmd = cols.get("/rig/commands", {})
    running = np.ones(len(sen["t_ns"]), dtype=bool)
    if len(cmd.get("t_ns", ())) and "state" in cmd:
        running = _aligned(sen, cmd, ("state",))["state"] == "RUNNING"
    m = (spa["drive_mode"] == "driver") & running
    if not m.any():
        return None
    t = sen["t_ns"][m] * 1e-9
    v_ref = spa["v_vehicle"][m]
    v = sen["omega_s"][m] * spa["r_wheel"][m] / spa["i_final"][m]
    err = (v - v_ref) * 3.6
    P_in = sen["T_in"][m] * sen["omega_p"][m]
    P_out = sen["T_ds"][m] * sen["omega_s"][m] / i_fd
    E = lambda p: float(np.nansum(p) * dt)          # noqa: E731 - every cycle is dt
    E_in_pos, E_out_pos = E(np.clip(P_in, 0, None)), E(np.clip(P_out, 0, None))
    a_ref = spa["a_vehicle"][m]
    standing = v_ref <= 0
    accel = ~standing & (a_ref > 0.05)
    decel = ~standing & (a_ref < -0.05)
    cruise = ~standing & ~accel & ~decel
    wp = sen["omega_p"][m]
    turning = np.abs(wp) >= NU_OMEGA_MIN
    r_g, T_in, nu = sen["r_g"][m], sen["T_in"][m], sen["nu"][m]
    under = r_g <= 1.0
    drive = T_in >= 0
    anu = np.abs(nu[turning & np.isfinite(nu)])
    rows = [
        ("duration", float(t[-1] - t[0] + dt), "s"),
        ("distance", E(v) / 1000.0, "km"),
        ("distance_ref", E(v_ref) / 1000.0, "km"),
        ("v_max", float(np.nanmax(v)) * 3.6, "km/h"),
        ("v_mean", float(np.nanmean(v)) * 3.6, "km/h"),
        ("tracking_rms", float(np.sqrt(np.nanmean(err ** 2))), "km/h"),
        ("tracking_max", float(np.nanmax(np.abs(err))), "km/h"),
        ("E_in", E(P_in) / 1e3, "kJ"), ("E_out", E(P_out) / 1e3, "kJ"),
        ("E_in_traction", E_in_pos / 1e3, "kJ"), ("E_out_traction", E_out_pos / 1e3, "kJ"),
        ("efficiency_mean", E_out_pos / E_in_pos if E_in_pos > 0 else math.nan, "-"),
        ("time_standstill", float(standing.sum() * dt), "s"),
        ("time_accelerate", float(accel.sum() * dt), "s"),
        ("time_cruise", float(cruise.sum() * dt), "s"),
        ("time_decelerate", float(decel.sum() * dt), "s"),
        ("time_UD", float((turning & under & drive).sum() * dt), "s"),
        ("time_UR", float((turning & under & ~drive).sum() * dt), "s"),
        ("time_OD", float((turning & ~under & drive).sum() * dt), "s"),
        ("time_OR", float((turning & ~under & ~drive).sum() * dt), "s"),
        ("slip_mean_abs", float(np.mean(anu)) if len(anu) else math.nan, "-"),
        ("slip_rms", float(np.sqrt(np.mean(anu ** 2))) if len(anu) else math.nan, "-"),
        ("slip_p95_abs", float(np.percentile(anu, 95)) if len(anu) else math.nan, "-"),
        ("slip_max_abs", float(np.max(anu)) if len(anu) else math.nan, "-"),
        ("time_slip_over_2pct", float((anu > 0.02).sum() * dt), "s"),
    ]
    F = sen["F_s_est"][m]
    F = F[np.isfinite(F)]
    top = max(F_bin, math.ceil((F.max() if len(F) else 0) / F_bin) * F_bin)
    counts, edges = np.histogram(F, bins=np.arange(0.0, top + F_bin, F_bin))
    hist = [{"F_s_from": float(a), "F_s_to": float(b), "time": float(c * dt)}
            for a, b, c in zip(edges[:-1], edges[1:], counts)]
    series = {"t": t - t[0], "v_ref": v_ref * 3.6, "v": v * 3.6, "err": err, "r_g": r_g,
              "r_g_set": spa["r_g"][m], "P_in": P_in, "P_out": P_out, "F_s": sen["F_s_est"][m],
              "nu": nu, "F_edges": edges, "F_counts": counts * dt}
    return [{"quantity": q, "value": v, "unit": u} for q, v, u in rows], hist, series


def write_table(rows: list[dict], columns, out: Path) -> list[Path]:
    """``rows`` as CSV and Parquet (pyarrow) at out.csv, out.parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    names = [c if isinstance(c, str) else c[0] for c in columns]
    csv_path, pq_path = out.with_suffix(".csv"), out.with_suffix(".parquet")
    try:
        with open(csv_path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(names)
            for r in rows:
                w.writerow(["" if r.get(k) is None or (isinstance(r.get(k), float)
                                                       and math.isnan(r.get(k)))
                            else (repr(r[k]) if isinstance(r[k], float) else r[k])
                            for k in names])
        data = {k: [r.get(k) if not (isinstance(r.get(k), float) and math.isnan(r.get(k)))
                    else None for r in rows] for k in names}
        pq.write_table(pa.table(data), pq_path)
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    return [csv_path, pq_path]


def map_plots(rows: list[dict], out_dir: Path) -> list[Path]:
    """Contour plots of efficiency and actuation power over ratio and input torque, one
    panel per commanded primary speed; flagged windows drawn as x, left out of the
    contours."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rig.commands.plot import save_png

    speeds = sorted({r["omega_p_set"] for r in rows if math.isfinite(r.get("omega_p_set",
                                                                           math.nan))})
    if not speeds:
        raise UserError("no map point with a commanded speed: nothing to draw")
    written = []
    for key, scale, label, fname in (
            ("efficiency", 1.0, "efficiency P_out / P_in [-]", "map_efficiency"),
            ("P_act_abs", 1e3, "servos' mechanical power |T_mp omega_mp| + |T_ms omega_ms| "
                               "[mW]", "map_actuation")):
        fig, axes = plt.subplots(1, len(speeds), figsize=(4.6 * len(speeds), 4.2),
                                 squeeze=False)
        for ax, w in zip(axes[0], speeds):
            pts = [r for r in rows if r.get("omega_p_set") == w]
            good = [r for r in pts if r["valid"] and math.isfinite(r.get(key, math.nan))]
            bad = [r for r in pts if not r["valid"]]
            x = np.array([r["r_g"] for r in good])
            y = np.array([r["T_in"] for r in good])
            z = np.array([r[key] for r in good]) * scale
            drawn = False
            if len(good) >= 3 and np.ptp(x) > 0 and np.ptp(y) > 0 and np.ptp(z) > 1e-9:
                try:
                    cs = ax.tricontourf(x, y, z, levels=12, cmap="viridis")
                    fig.colorbar(cs, ax=ax)
                    drawn = True
                except (ValueError, RuntimeError):
                    drawn = False
            sc = ax.scatter(x, y, c=None if drawn else z, color="k" if drawn else None, s=14)
            if not drawn and len(good):
                fig.colorbar(sc, ax=ax)
            for r in good:
                ax.annotate(f"{r[key] * scale:.3g}", (r["r_g"], r["T_in"]), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")
            if bad:
                ax.scatter([r["r_g"] for r in bad], [r["T_in"] for r in bad], marker="x",
                           color="r", s=40, label="flagged")
                ax.legend(loc="best", fontsize=7)
            ax.set_title(f"omega_p = {w:g} rad/s")
            ax.set_xlabel("r_g [-]")
            ax.set_ylabel("T_in [N m]")
            ax.grid(alpha=0.3)
        fig.suptitle(label)
        fig.tight_layout()
        path = out_dir / f"{fname}.png"
        save_png(plt, fig, path)
        written.append(path)
    return written


def cycle_plots(series: dict, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rig.commands.plot import save_png

    k = max(1, len(series["t"]) // 20000)          # decimated for the drawing only
    t = series["t"][::k]
    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    ax[0].plot(t, series["v_ref"][::k], "k--", lw=1, label="cycle")
    ax[0].plot(t, series["v"][::k], "C0", lw=1, label="measured")
    ax[0].set_ylabel("v [km/h]")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, series["err"][::k], "C3", lw=0.8)
    ax[1].set_ylabel("v - v_ref [km/h]")
    ax[2].plot(t, series["r_g_set"][::k], "k--", lw=1, label="schedule")
    ax[2].plot(t, series["r_g"][::k], "C2", lw=1, label="estimate")
    ax[2].set_ylabel("r_g [-]")
    ax[2].legend(fontsize=8)
    ax[3].plot(t, series["P_in"][::k] / 1e3, "C0", lw=0.8, label="P_in")
    ax[3].plot(t, series["P_out"][::k] / 1e3, "C1", lw=0.8, label="P_out")
    ax[3].set_ylabel("power [kW]")
    ax[3].set_xlabel("cycle time [s]")
    ax[3].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    p1 = out_dir / "cycle_tracking.png"
    save_png(plt, fig, p1)
    fig, a = plt.subplots(figsize=(7, 4))
    e = series["F_edges"]
    a.bar(e[:-1] / 1e3, series["F_counts"], width=np.diff(e) / 1e3, align="edge",
          edgecolor="k")
    a.set_xlabel("clamping force F_s estimate [kN]")
    a.set_ylabel("time [s]")
    a.grid(alpha=0.3)
    fig.tight_layout()
    p2 = out_dir / "cycle_clamping.png"
    save_png(plt, fig, p2)
    return [p1, p2]


def default_folder(log: Path) -> Path:
    """Where the tables and plots go without -o: LOG without .mcap + '-analysis'."""
    return log.with_name(log.stem + "-analysis")


def analyze(log: str | Path, out_dir: str | Path | None = None, map_mode: bool = False,
            plots: bool = True) -> dict:
    """Reduce the log: the window table (and with ``map_mode`` its contour plots), the
    cycle table for a drive-cycle log. Returns {"windows", "cycle", "files", "notes",
    "problems"} (problems: the log's, one line each, as every command reading a log
    reports them)."""
    from rig.replay.logfile import ReplayLog
    log = Path(log)
    rl = ReplayLog(log)                           # UserError: not there, not MCAP
    rl.require(("/rig/sensors", "/rig/events"), "analyze it")
    i_fd = rl.params.driveline.final_drive_ratio
    dt = rl.dt
    cols = read_columns(log, ("/rig/sensors", "/rig/setpoints", "/rig/commands",
                              "/rig/events"),
                        {"/rig/sensors": SENSORS + ("I_mp", "U_mp", "I_ms", "U_ms"),
                         "/rig/setpoints": ("r_g", "omega_p", "T_load", "T_ms", "drive_mode",
                                            "v_vehicle", "a_vehicle", "r_wheel", "i_final"),
                         "/rig/commands": ("state",)})
    if not len(cols["/rig/sensors"]["t_ns"]):
        raise UserError(f"{log}: /rig/sensors has no message: nothing to analyze")
    notes = list(rl.notes)
    out = Path(out_dir) if out_dir else default_folder(log)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"-o {out}: cannot make the folder: {exc.strerror or exc}") from None
    rows = window_table(cols, i_fd, dt, map_mode)
    files: list[Path] = []
    if map_mode and not rows:
        raise UserError(f"{log}: no record window in /rig/events: not a map's log (rig map "
                        "writes one per point)")
    if rows:
        files += write_table(rows, [c for c, _ in WINDOW_COLUMNS], out / "windows")
        if map_mode and plots:
            files += map_plots(rows, out)
    cyc = cycle_table(cols, i_fd, dt)
    if cyc is not None:
        summary, hist, series = cyc
        files += write_table(summary, ("quantity", "value", "unit"), out / "cycle")
        files += write_table(hist, ("F_s_from", "F_s_to", "time"), out / "cycle_clamping")
        if plots:
            files += cycle_plots(series, out)
    if not rows and cyc is None:
        notes.append("no record window and no drive cycle in the log: nothing to reduce")
    return {"windows": rows, "cycle": cyc[0] if cyc else None, "files": [str(f) for f in files],
            "notes": notes, "problems": cols["_problems"], "final_drive": i_fd}
