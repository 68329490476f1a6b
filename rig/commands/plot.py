"""`rig plot LOG [-o PNG] [--force]`: the paper's Figure 8 (and Figure 9 for simulated
logs), with the run's events on the time axis.

Figure 8 has six panels: (a) r_g, (b) nu, (c) T_mp, (d) T_ms, (e) input and output
torque, (f) primary and secondary speed. Measured channels are solid, the plant's truth
(simulated rig only) dashed, as the paper draws simulation against measurement; a
command dotted. Figure 9: (a) tension S_0, S_1, (b) compression Q_0, (c) clamping forces
F_p, F_s, (d) active arcs phi_1, phi_2, from /plant/truth.

Legends name a quantity by its symbol and where it comes from, the same in every plot
of the project (this one, the plant replay's, the run report's): "T_in measured",
"T_in simulated", "T_mp command"; a simulated quantity that is not the measured one
says what it is ("T_s simulated (belt)": the belt torque of /plant/truth beside the
torque measured behind the final drive). Slip is drawn only where it is defined: while
|omega_p| is at least limits.nu.omega_min of the log's rig.yaml.

Events (/rig/events) are vertical lines on every panel, labelled at the top: the step
starts (thin, grey, the step's number), the rig's state changes (STOPPING, SAFE), a
planned abort (ABORT), faults (red: FAULT, E-STOP), fault injections (inject: NAME) and
warnings (orange). Each line is drawn at most every MAX_POINTS / 2 buckets as the
bucket's minimum and maximum, so a peak is never thinned away and a 48 s log draws in
about a second. A progress bar on stderr while the log is read (--quiet: none).
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

from rig.errors import UserError

TOPICS = ("/rig/sensors", "/rig/commands", "/plant/truth", "/rig/events")
FIELDS = {
    "/rig/sensors": {"r_g", "nu", "omega_p", "omega_s", "T_mp_act", "T_ms_act", "T_in",
                     "T_s_est"},
    "/rig/commands": {"T_mp", "T_ms"},
    "/plant/truth": {"r_g", "nu", "omega_p", "T_p", "T_s", "S_0", "S_1", "Q_0", "F_p", "F_s",
                     "phi_1", "phi_2"},
    "/rig/events": {"level", "text"},
}
NU_OMEGA_MIN = 10.0   # rad/s: limits.nu.omega_min of the shipped rig.yaml (a log's own wins)
MAX_POINTS = 4000     # points drawn per line at most (min and max of each bucket)


def register(sub) -> None:
    p = sub.add_parser("plot", help="plot a log as the paper's Figures 8 and 9")
    p.add_argument("log", help="MCAP log written by rig run or rig sim")
    p.add_argument("-o", "--output", help="PNG file (default: LOG with .png); Figure 9 "
                   "goes beside it as *-fig9.png when the log has /plant/truth")
    p.add_argument("--force", action="store_true", help="overwrite existing PNG files")
    p.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    p.set_defaults(func=run)


def load_series(path: str, topics=TOPICS, fields: dict | None = None,
                problems: list | None = None, text: bool = False, progress=None) -> dict:
    """{topic: {"log_t": [s], field: [values]}} of the topics asked for, streamed a chunk at
    a time: number columns as arrays (null as NaN); with ``text`` the other columns too,
    as lists. ``fields``: {topic: names to keep}. Log time [s] from the first message of
    those topics. The log's problems go to ``problems``, or else one line each to stderr.
    ``progress``: rig.replay.progress.Progress, told the log seconds read."""
    import numpy as np
    from rig.log import LogReader

    cols: dict = {}
    t0 = None
    reader = LogReader(path)
    for b in reader.batches(topics):
        if t0 is None and b.topics:
            t0 = min(times[0] for _, times, _ in b.topics.values() if times)
        last = None
        for topic, (_, times, msgs) in b.topics.items():
            if not msgs:
                continue
            d = cols.setdefault(topic, {"log_t": []})
            d["log_t"].extend((t - t0) * 1e-9 for t in times)
            last = times[-1] if last is None else max(last, times[-1])
            keep = fields.get(topic) if fields else None
            names = [k for k in msgs[0] if keep is None or k in keep]
            for k in names:
                d.setdefault(k, []).extend([m.get(k) for m in msgs])
        if progress is not None and last is not None:
            progress.update((last - t0) * 1e-9)
    if progress is not None:
        progress.close()
    if problems is not None:
        problems.extend(reader.problems)
    for p in reader.problems if problems is None else ():   # one line each
        print(f"rig: warning: {p}", file=sys.stderr)

    def column(v):
        first = next((x for x in v if x is not None), 0.0)
        if isinstance(first, (int, float)):
            return np.asarray(v, dtype=float)               # None (null) -> NaN
        return v if text else None
    out = {}
    for tp, d in cols.items():
        out[tp] = {k: c for k, c in ((k, column(v)) for k, v in d.items()) if c is not None}
    return out


def save_png(plt, fig, out, dpi: int = 110) -> None:
    """Write the PNG and close the figure; a path that cannot be written is a one-line
    refusal."""
    try:
        fig.savefig(out, dpi=dpi)
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


def thin(t, y, max_points: int = MAX_POINTS):
    """(t, y) with at most about ``max_points`` points: the minimum and the maximum of
    each of max_points / 2 equal buckets, in time order (no peak is lost)."""
    import numpy as np
    n = len(y)
    if n <= max_points:
        return t, y
    k = math.ceil(n / (max_points // 2))
    m = (n // k) * k
    yy = np.asarray(y[:m]).reshape(-1, k)
    base = np.arange(0, m, k)
    valid = ~np.isnan(yy).all(axis=1)
    lo = np.where(valid, np.nanargmin(np.where(np.isnan(yy), np.inf, yy), axis=1), 0) + base
    hi = np.where(valid, np.nanargmax(np.where(np.isnan(yy), -np.inf, yy), axis=1), 0) + base
    idx = np.sort(np.concatenate((lo, hi, np.arange(m, n))))
    return np.asarray(t)[idx], np.asarray(y)[idx]


def label(symbol: str, source: str, what: str = "") -> str:
    """A legend entry: the symbol, where it comes from (measured, simulated, command)
    and, where it is not the measured quantity itself, what it is."""
    return f"{symbol} {source}" + (f" ({what})" if what else "")


# Figure 8: (panel, /rig/sensors key, symbol, what the measurement is)
_MEASURED = ((0, "r_g", "r_g", "estimate"), (1, "nu", "nu", "estimate"),
             (2, "T_mp_act", "T_mp", ""), (3, "T_ms_act", "T_ms", ""),
             (4, "T_in", "T_in", ""), (4, "T_s_est", "T_s", "from T_ds"),
             (5, "omega_p", "omega_p", ""), (5, "omega_s", "omega_s", ""))
_COMMANDS = ((2, "T_mp", "T_mp"), (3, "T_ms", "T_ms"))
# /plant/truth: (panel, key, symbol, what it is when it is not the measured quantity)
_TRUTH = ((0, "r_g", "r_g", ""), (1, "nu", "nu", ""), (4, "T_p", "T_p", "belt"),
          (4, "T_s", "T_s", "belt"))
_YLABEL = ("r_g [-]", "nu [%]", "T_mp [N m]", "T_ms [N m]", "torque [N m]", "speed [rad/s]")
_STEP = re.compile(r"^step (\d+)/\d+ '.*' started$")
_STATE = re.compile(r"^\w+ -> (\w+):")


def event_marks(events: dict | None) -> list[tuple[float, str, str]]:
    """(log time [s], short label, kind) of the /rig/events worth a line: kind step,
    state, fault, inject or warning."""
    if not events or "log_t" not in events:
        return []
    out = []
    for t, level, text in zip(events["log_t"], events.get("level", ()), events.get("text", ())):
        text = text or ""
        m = _STEP.match(text)
        if level == "sequence" and m:
            out.append((float(t), m.group(1), "step"))
        elif level == "sequence" and " aborted in " in text:
            out.append((float(t), "ABORT", "fault"))
        elif level == "fault":
            short = "E-STOP" if "e-stop" in text else "FAULT"
            out.append((float(t), short, "fault"))
        elif level == "inject":
            out.append((float(t), text.split(" at ")[0], "inject"))
        elif level == "warning":
            out.append((float(t), "warning", "warning"))
        elif level == "info" and _STATE.match(text) and _STATE.match(text).group(1) in (
                "STOPPING", "SAFE"):
            out.append((float(t), _STATE.match(text).group(1), "state"))
    return out


_MARK_STYLE = {"step": dict(color="0.6", lw=0.5, ls=":"), "state": dict(color="tab:blue", lw=0.8),
               "fault": dict(color="tab:red", lw=1.2), "inject": dict(color="tab:purple", lw=1.0),
               "warning": dict(color="tab:orange", lw=0.8)}


def mark_events(axes, marks, top_axes) -> None:
    """The events as vertical lines on every panel; their labels above ``top_axes``
    (a step number that would run into the one before it joins it, "9,10"; the rotated
    labels of state changes and faults likewise, "STOPPING,SAFE": none is written over
    another)."""
    if not marks or not len(axes):
        return
    x0, x1 = top_axes[0].get_xlim()
    char = 0.009 * (x1 - x0)        # about one character of the labels' font, in seconds
    for a in axes:
        for t, _, kind in marks:
            a.axvline(t, zorder=0, **_MARK_STYLE[kind])
    merged: list = []               # [t, text, kind]
    for t, text, kind in marks:
        rows = [m for m in merged if (m[2] == "step") == (kind == "step")]
        if rows and t - rows[-1][0] < ((len(rows[-1][1]) + 1.5) * char if kind == "step"
                                       else 2.5 * char):
            rows[-1][1] += "," + text
        else:
            merged.append([t, text, kind])
    for a in top_axes:
        for t, text, kind in merged:
            a.annotate(text, (t, 1.0), xycoords=("data", "axes fraction"),
                       xytext=(1, 2 if kind == "step" else 9), textcoords="offset points",
                       fontsize=5.5,
                       rotation=90 if kind != "step" else 0, va="bottom",
                       color=_MARK_STYLE[kind]["color"], annotation_clip=True)


def figure8(series: dict, out: Path, title: str = "", sim=None,
            nu_omega_min: float = NU_OMEGA_MIN) -> None:
    """Figure 8 of the paper. ``sim``: simulated /rig/sensors-like columns (a plant
    replay), drawn dashed on every panel beside the measured ones; or a list of
    (label, columns, line style) to draw several simulations (before and after a fit)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sen = series.get("/rig/sensors")
    cmd = series.get("/rig/commands", {})
    tru = series.get("/plant/truth")
    if sen is None:
        raise UserError("the log has no /rig/sensors: nothing to plot")
    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    ax = ax.ravel()

    def slip_defined(d):
        """nu where |omega_p| >= nu_omega_min, else NaN (the slip of a standing belt)."""
        w = d.get("omega_p")
        return d["nu"] if w is None else np.where(np.abs(w) >= nu_omega_min, d["nu"], np.nan)

    def line(a, d, key, text, style="-", scale=1.0):
        if d is not None and key in d:
            y = (slip_defined(d) if key == "nu" else d[key]) * scale
            a.plot(*thin(d["log_t"], y), style, lw=1, label=text)

    for i, key, sym, what in _MEASURED:
        line(ax[i], sen, key, label(sym, "measured", what), scale=100.0 if key == "nu" else 1.0)
    for i, key, sym in _COMMANDS:
        line(ax[i], cmd, key, label(sym, "command"), ":")
    for i, key, sym, what in _TRUTH:
        line(ax[i], tru, key, label(sym, "simulated", what), "--",
             scale=100.0 if key == "nu" else 1.0)
    sims = [("simulated", sim, "--")] if isinstance(sim, dict) else list(sim or ())
    for source, cols, style in sims:
        for i, key, sym, what in _MEASURED:
            line(ax[i], cols, key, label(sym, source, what), style,
                 scale=100.0 if key == "nu" else 1.0)
    mark_events(ax, event_marks(series.get("/rig/events")), ax[:2])
    for i, a in enumerate(ax):
        a.set_ylabel(_YLABEL[i])
        a.grid(True, alpha=0.3)
        a.set_title(f"({'abcdef'[i]})", loc="left", fontsize=9)
        if a.lines:
            a.legend(fontsize=7, loc="best")
    ax[4].set_xlabel("t [s]")
    ax[5].set_xlabel("t [s]")
    fig.suptitle(title or "Figure 8: ratio, slip, servo torques, shaft torques and speeds")
    fig.tight_layout()
    save_png(plt, fig, out)


def figure9(truth: dict, out: Path, title: str = "", events: dict | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = ax.ravel()
    panels = [(("S_0", "S_1"), "tension [N]"), (("Q_0",), "compression [N]"),
              (("F_p", "F_s"), "clamping force [N]"), (("phi_1", "phi_2"), "active arc [rad]")]
    for i, (keys, ylabel) in enumerate(panels):
        for k in keys:
            if k in truth:
                ax[i].plot(*thin(truth["log_t"], truth[k]), lw=1, label=label(k, "simulated"))
        ax[i].set_ylabel(ylabel)
        ax[i].grid(True, alpha=0.3)
        ax[i].set_title(f"({'abcd'[i]})", loc="left", fontsize=9)
        if ax[i].lines:
            ax[i].legend(fontsize=8)
    mark_events(ax, event_marks(events), ax[:2])
    ax[2].set_xlabel("t [s]")
    ax[3].set_xlabel("t [s]")
    fig.suptitle(title or "Figure 9: tension, compression, clamping forces, active arcs")
    fig.tight_layout()
    save_png(plt, fig, out)


def run(args) -> int:
    from rig.outputs import refuse_existing, wrote
    from rig.replay.logfile import log_span
    from rig.replay.progress import NoProgress, Progress

    log = Path(args.log)
    out = Path(args.output) if args.output else log.with_suffix(".png")
    out9 = out.with_name(out.stem + "-fig9.png")
    refuse_existing(out, "-o", args.force)
    refuse_existing(out9, "-o (Figure 9 beside it)", args.force)
    span = log_span(log)
    progress = NoProgress() if args.quiet else Progress(
        "plot", (span[1] - span[0]) / 1e9 if span else None)
    problems: list = []
    series = load_series(str(log), fields=FIELDS, problems=problems, text=True,
                         progress=progress)
    for p in problems:
        print(f"rig plot: warning: {p}", file=sys.stderr)
    nu_min = _nu_omega_min(log)
    figure8(series, out, f"{log.name}: Figure 8", nu_omega_min=nu_min)
    print(wrote("plot", out, "Figure 8"))
    if "/plant/truth" in series:
        figure9(series["/plant/truth"], out9, f"{log.name}: Figure 9",
                events=series.get("/rig/events"))
        print(wrote("plot", out9, "Figure 9"))
    return 0


def _nu_omega_min(log: Path) -> float:
    """limits.nu.omega_min of the log's own rig.yaml (the shipped value when it has none
    that loads)."""
    from rig.replay.logfile import ReplayLog
    try:
        return ReplayLog(log).rig.limits.nu_omega_min
    except Exception:  # noqa: BLE001 - a log without a loadable rig.yaml: plotted anyway
        return NU_OMEGA_MIN
