"""`rig identify --plot PNG`: Figure 8 of each log with the model before and after the fit
(rig plot's own figure code, rig.commands.plot.figure8), and the traction the logs show
against the curves before and after (a Figure 4 of this rig).

PNG is the first log's Figure 8, PNG-2.png ... the others', PNG-traction.png the
traction figure. The simulations are the fit's (rig.identify.run: the servos following
the log where the fit had them follow), every ``stride``-th cycle, at most MAX_POINTS.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.params import load_params
from rig.identify.residual import simulate
from rig.replay.plant import _PLOT_KEYS

__all__ = ["plot_all", "MAX_POINTS"]

MAX_POINTS = 4000


def plot_all(base: Path, recs: list, problem, prior, fitted, follow, points: list,
             hz: float) -> list[str]:
    """Write the figures; returns their paths."""
    from rig.commands.plot import figure8

    out = []
    how = f"servos following the log at {hz:g} Hz" if follow else "commands alone"
    for k, rec in enumerate(recs):
        stride = max(1, len(rec.t) // MAX_POINTS)
        est = load_params(rec.est_label, text=rec.est_text)
        _, before, _ = simulate(rec, prior, est, stride=stride, follow=follow)
        _, after, _ = simulate(rec, fitted, est, stride=stride, follow=follow)
        sl = slice(0, len(rec.t), stride)
        measured = {"log_t": rec.t[sl]}
        for key in _PLOT_KEYS:
            col = rec.logged.get(key)
            if col is not None:
                measured[key] = col[sl]
        path = base if k == 0 else base.with_name(f"{base.stem}-{k + 1}{base.suffix}")
        figure8({"/rig/sensors": measured}, path,
                f"{Path(rec.path).name}: measured (solid), model before (dotted) and after "
                f"(dashed) the fit ({how})",
                sim=[("before", before, ":"), ("after", after, "--")])
        out.append(str(path))
    path = base.with_name(f"{base.stem}-traction{base.suffix}")
    traction_figure(points, prior, fitted, path)
    out.append(str(path))
    return out


def traction_figure(points: list, prior, fitted, out: Path) -> None:
    """The steady blocks' (nu, mu) (rig.identify.traction), coloured by ratio, over the
    model's curves at those ratios: prior dashed, fitted solid (Figure 4 style)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from plant.traction import mu
    from rig.commands.plot import save_png

    fig, ax = plt.subplots(figsize=(8, 5.5))
    levels = sorted({round(p["r_g"] / 0.05) * 0.05 for p in points})
    if not levels and prior.traction is not None:
        levels = [c.r_g for c in prior.traction.curves]
    top = max([p["nu"] for p in points] + [c.nu_max for c in prior.traction.curves]) \
        if prior.traction is not None else 0.05
    nu = np.linspace(0.0, 1.6 * top, 200)
    cmap = plt.get_cmap("tab10")
    for j, r in enumerate(levels):
        color = cmap(j % 10)
        if prior.traction is not None:
            ax.plot(nu * 100, [mu(v, r, prior.traction) for v in nu], "--", color=color,
                    lw=1, label=f"prior, r_g {r:.2f}")
        if fitted.traction is not None:
            ax.plot(nu * 100, [mu(v, r, fitted.traction) for v in nu], "-", color=color,
                    lw=1.5, label=f"fitted, r_g {r:.2f}")
        near = [p for p in points if abs(p["r_g"] - r) <= 0.025 + 1e-9]
        if near:
            ax.plot([100 * p["nu"] for p in near], [p["mu"] for p in near], "o",
                    color=color, ms=5, label=f"log, r_g {r:.2f}")
    ax.set_xlabel("slip nu [%]")
    ax.set_ylabel("traction coefficient mu [-]")
    ax.set_title("Traction: mu = T_p cos(beta) / (2 R_p F_s) of steady windows, and the "
                 "model's curves", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_png(plt, fig, out)
