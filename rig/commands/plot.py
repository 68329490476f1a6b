"""`rig plot LOG [-o PNG]`: the paper's Figure 8 (and Figure 9 for simulated logs).

Figure 8 has six panels: (a) r_g, (b) nu, (c) T_mp, (d) T_ms, (e) input and output
torque, (f) primary and secondary speed. Measured channels are solid, the plant's truth
(simulated rig only) dashed, as the paper draws simulation against measurement.
Figure 9: (a) tension S_0, S_1, (b) compression Q_0, (c) clamping forces F_p, F_s,
(d) active arcs phi_1, phi_2, from /plant/truth.
"""
from __future__ import annotations

import sys
from pathlib import Path

from rig.errors import UserError

TOPICS = ("/rig/sensors", "/rig/commands", "/plant/truth", "/rig/setpoints")
NU_OMEGA_MIN = 10.0   # rad/s: the slip estimate is drawn only while omega_p is above this


def register(sub) -> None:
    p = sub.add_parser("plot", help="plot a log as the paper's Figures 8 and 9")
    p.add_argument("log", help="MCAP log written by rig run or rig sim")
    p.add_argument("-o", "--output", help="PNG file (default: LOG with .png); Figure 9 "
                   "goes beside it as *-fig9.png when the log has /plant/truth")
    p.set_defaults(func=run)


def load_series(path: str, topics=TOPICS, fields: dict | None = None,
                problems: list | None = None, text: bool = False) -> dict:
    """{topic: {"log_t": [s], field: [values]}} of the topics asked for, streamed a chunk at
    a time: number columns as arrays (null as NaN); with ``text`` the other columns too,
    as lists. ``fields``: {topic: names to keep}. Log time [s] from the first message of
    those topics. The log's problems go to ``problems``, or else one line each to stderr."""
    import numpy as np
    from rig.log import LogReader

    cols: dict = {}
    t0 = None
    reader = LogReader(path)
    for b in reader.batches(topics):
        if t0 is None and b.topics:
            t0 = min(times[0] for _, times, _ in b.topics.values() if times)
        for topic, (_, times, msgs) in b.topics.items():
            if not msgs:
                continue
            d = cols.setdefault(topic, {"log_t": []})
            d["log_t"].extend((t - t0) * 1e-9 for t in times)
            keep = fields.get(topic) if fields else None
            names = [k for k in msgs[0] if keep is None or k in keep]
            for k in names:
                d.setdefault(k, []).extend([m.get(k) for m in msgs])
    if problems is not None:
        problems.extend(reader.problems)
    for p in reader.problems if problems is None else ():   # one line each
        print(f"rig: {p}", file=sys.stderr)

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


def figure8(series: dict, out: Path, title: str = "", sim=None) -> None:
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

    def line(a, d, key, label, style="-"):
        if d is not None and key in d:
            a.plot(d["log_t"], d[key], style, lw=1, label=label)

    line(ax[0], sen, "r_g", "measured (estimate)")
    line(ax[0], tru, "r_g", "simulated", "--")
    ax[0].set_ylabel("r_g [-]")
    if "nu" in sen:   # slip means nothing at standstill: drawn above NU_OMEGA_MIN only
        nu = np.where(np.abs(sen.get("omega_p", np.inf)) > NU_OMEGA_MIN, sen["nu"], np.nan)
        ax[1].plot(sen["log_t"], nu * 100, lw=1, label="measured (estimate)")
    if tru is not None and "nu" in tru:
        ax[1].plot(tru["log_t"], tru["nu"] * 100, "--", lw=1, label="simulated")
    ax[1].set_ylabel("nu [%]")
    line(ax[2], sen, "T_mp_act", "T_mp actual")
    line(ax[2], cmd, "T_mp", "T_mp command", ":")
    ax[2].set_ylabel("T_mp [N m]")
    line(ax[3], sen, "T_ms_act", "T_ms actual")
    line(ax[3], cmd, "T_ms", "T_ms command", ":")
    ax[3].set_ylabel("T_ms [N m]")
    line(ax[4], sen, "T_in", "input torque T_in")
    line(ax[4], sen, "T_s_est", "output torque T_s (from T_ds)")
    line(ax[4], tru, "T_p", "T_p simulated", "--")
    line(ax[4], tru, "T_s", "T_s simulated", "--")
    ax[4].set_ylabel("torque [N m]")
    line(ax[5], sen, "omega_p", "omega_p")
    line(ax[5], sen, "omega_s", "omega_s")
    ax[5].set_ylabel("speed [rad/s]")
    sims = [("simulated", sim, "--")] if isinstance(sim, dict) else list(sim or ())
    for label, cols, style in sims:
        for a, keys in ((ax[0], ("r_g",)), (ax[2], ("T_mp_act",)), (ax[3], ("T_ms_act",)),
                        (ax[4], ("T_in", "T_s_est")), (ax[5], ("omega_p", "omega_s"))):
            for k in keys:
                line(a, cols, k, f"{k} {label}", style)
        if "nu" in cols:
            ax[1].plot(cols["log_t"], cols["nu"] * 100, style, lw=1, label=f"nu {label}")
    for i, a in enumerate(ax):
        a.grid(True, alpha=0.3)
        a.set_title(f"({'abcdef'[i]})", loc="left", fontsize=9)
        if a.lines:
            a.legend(fontsize=7, loc="best")
    ax[4].set_xlabel("t [s]")
    ax[5].set_xlabel("t [s]")
    fig.suptitle(title or "Figure 8: ratio, slip, servo torques, shaft torques and speeds")
    fig.tight_layout()
    save_png(plt, fig, out)


def figure9(truth: dict, out: Path, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = ax.ravel()
    panels = [(("S_0", "S_1"), "tension [N]"), (("Q_0",), "compression [N]"),
              (("F_p", "F_s"), "clamping force [N]"), (("phi_1", "phi_2"), "active arc [rad]")]
    for i, (keys, label) in enumerate(panels):
        for k in keys:
            if k in truth:
                ax[i].plot(truth["log_t"], truth[k], lw=1, label=k)
        ax[i].set_ylabel(label)
        ax[i].grid(True, alpha=0.3)
        ax[i].set_title(f"({'abcd'[i]})", loc="left", fontsize=9)
        if ax[i].lines:
            ax[i].legend(fontsize=8)
    ax[2].set_xlabel("t [s]")
    ax[3].set_xlabel("t [s]")
    fig.suptitle(title or "Figure 9: tension, compression, clamping forces, active arcs")
    fig.tight_layout()
    save_png(plt, fig, out)


def run(args) -> int:
    log = Path(args.log)
    out = Path(args.output) if args.output else log.with_suffix(".png")
    series = load_series(str(log))
    figure8(series, out, f"{log.name}: Figure 8")
    print(f"wrote {out}")
    if "/plant/truth" in series:
        out9 = out.with_name(out.stem + "-fig9.png")
        figure9(series["/plant/truth"], out9, f"{log.name}: Figure 9")
        print(f"wrote {out9}")
    return 0
