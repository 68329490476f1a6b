"""`rig plant modes|locus|traction`: the paper's Figures 3, 4 and 5 from the plant model.

    rig plant modes [--ratio R] [--json] [--plot PNG]     undamped modes, spring energies
    rig plant locus [--ratio R] [--omega-p W] [--torque T] [--json] [--plot PNG]
    rig plant traction --plot PNG                         traction curves (Figure 4)

Why here: an operator or control engineer checks which resonances a loop meets at a
ratio and slip without writing code; the numbers come from plant/modal.py, so they are
the simulator's own.  --params FILE uses another parameter file.
"""
from __future__ import annotations

import json
import math

import numpy as np

from rig.commands.plot import save_png
from rig.errors import UserError

_RATIO_RANGE = (0.3, 3.0)


def register(sub) -> None:
    p = sub.add_parser("plant", help="modal analysis and traction curves of the plant model")
    p.set_defaults(func=lambda args: _usage(p))
    ps = p.add_subparsers(dest="plant_command", metavar="WHAT")

    m = ps.add_parser("modes", help="undamped eigenfrequencies and spring energies (Figure 3)")
    _common(m)
    m.set_defaults(func=run_modes)

    lo = ps.add_parser("locus", help="root locus over slip 4 %% -> 0 %% (Figure 5)")
    _common(lo)
    lo.add_argument("--omega-p", type=float, default=100.0, metavar="W",
                    help="primary speed omega_p0 [rad/s] (default 100)")
    lo.add_argument("--torque", type=float, default=200.0, metavar="T",
                    help="nominal belt torque T_s0 [N m] (default 200)")
    lo.set_defaults(func=run_locus)

    t = ps.add_parser("traction", help="traction curves mu(nu) of LOW, MED, OD (Figure 4)")
    t.add_argument("--plot", metavar="PNG", required=True, help="write the figure here")
    t.add_argument("--params", metavar="FILE", help="plant parameter file "
                   "(default configs/plant/empact.yaml)")
    t.set_defaults(func=run_traction)


def _usage(parser) -> int:
    parser.print_help()
    return 2


def _common(p) -> None:
    p.add_argument("--ratio", type=float, default=1.0, metavar="R",
                   help="geometric ratio r_g0 of the linearisation (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="PNG", help="write the paper's figure here")
    p.add_argument("--params", metavar="FILE", help="plant parameter file "
                   "(default configs/plant/empact.yaml)")


def _params(args):
    from plant.params import load_params
    return load_params(args.params)


def _ratio(args) -> float:
    r = args.ratio
    if not (math.isfinite(r) and _RATIO_RANGE[0] <= r <= _RATIO_RANGE[1]):
        raise UserError(f"--ratio {r:g} is outside {_RATIO_RANGE[0]:g}..{_RATIO_RANGE[1]:g}")
    return r


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _finish(plt, fig, ax, path: str) -> None:
    """Legend, layout, write the PNG (a bad path is a one-line refusal), close."""
    ax.legend()
    fig.tight_layout()
    save_png(plt, fig, path, dpi=120)


# -- modes ---------------------------------------------------------------------------
def run_modes(args) -> int:
    from plant.linear import SPRINGS
    from plant.modal import undamped_modes

    r = _ratio(args)
    m = undamped_modes(_params(args), r)
    if args.json:
        print(json.dumps({"ratio": r, "undamped_hz": [round(float(f), 6) for f in m.elastic_hz],
                          "rigid_body_modes": m.rigid}))
    else:
        short = [s.replace("bearing_", "brg_").replace("bending_", "bend_")[:9] for s in SPRINGS]
        print(f"undamped modes at r_g0 = {r:g}: {m.rigid} rigid-body modes; signed share of "
              "the potential energy per spring (+ elongated, - shortened)")
        print(f"{'f [Hz]':>9}  " + " ".join(f"{s:>9}" for s in short))
        for i in range(m.rigid, len(m.hz)):
            print(f"{m.hz[i]:9.2f}  " + " ".join(f"{e:+9.2f}" for e in m.energy[i]))
    if args.plot:
        _plot_modes(m, args.plot)
    return 0


def _plot_modes(m, path: str) -> None:
    from plant.linear import SPRINGS

    plt = _pyplot()
    idx = list(range(m.rigid, min(m.rigid + 5, len(m.hz))))
    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.8 / len(idx)
    x = np.arange(len(SPRINGS))
    for k, i in enumerate(idx):
        ax.bar(x + (k - (len(idx) - 1) / 2) * width, m.energy[i], width,
               label=f"{m.hz[i]:.1f} Hz")
    ax.set_xticks(x, SPRINGS, rotation=30, ha="right")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("normalised potential energy [-]")
    ax.set_title(f"Normalised potential energy of the spring elements at r_g0 = {m.r_g0:g} "
                 "(Figure 3)")
    _finish(plt, fig, ax, path)


# -- locus ---------------------------------------------------------------------------
def run_locus(args) -> int:
    from plant.modal import locus

    r = _ratio(args)
    if not (math.isfinite(args.omega_p) and args.omega_p > 0):
        raise UserError(f"--omega-p must be a speed > 0 rad/s, got {args.omega_p:g}")
    if not (math.isfinite(args.torque) and args.torque > 0):
        raise UserError(f"--torque must be a belt torque > 0 N m, got {args.torque:g}")
    params = _params(args)
    if params.traction is None:
        raise UserError(f"{params.path}: no traction section: the locus needs mu(nu, r_g)")
    pts = locus(params, r, args.omega_p, args.torque)
    if args.json:
        print(json.dumps([{"nu": p.nu, "poles": [[float(z.real), float(z.imag)] for z in p.poles]}
                          for p in pts]))
    else:
        print(f"root locus at r_g0 = {r:g}, omega_p0 = {args.omega_p:g} rad/s, "
              f"T_s0 = {args.torque:g} N m: poles below 100 Hz, s = re [1/s] + j 2 pi f")
        for p in pts:
            low = [z for z in p.poles if z.imag >= 0 and 0.05 < abs(z) < 2 * math.pi * 100]
            txt = "  ".join(f"{z.real:7.1f}{'+j' if z.imag else '  '}{z.imag / (2 * math.pi):.1f}Hz"
                            if z.imag else f"{z.real:7.1f}" for z in low)
            rhp = " RHP" if any(z.real > 1e-6 for z in p.poles) else ""
            print(f"nu {p.nu * 100:5.2f} %  c_br {p.c_br:9.3g}{rhp:4s} {txt}")
    if args.plot:
        _plot_locus(pts, r, args, args.plot)
    return 0


def _plot_locus(pts, r, args, path: str) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 6))
    cmap = plt.get_cmap("viridis")
    for k, p in enumerate(pts):
        z = p.poles[(np.abs(p.poles.imag) < 2 * math.pi * 100) & (p.poles.real > -300)]
        ax.plot(z.real, z.imag / (2 * math.pi), ".", ms=4,
                color=cmap(k / max(1, len(pts) - 1)))
    first = pts[0].poles[(np.abs(pts[0].poles.imag) < 2 * math.pi * 100) & (pts[0].poles.real > -300)]
    ax.plot(first.real, first.imag / (2 * math.pi), "x", color="r", label=f"nu = {pts[0].nu:.0%}")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("real [1/s]")
    ax.set_ylabel("imag / 2 pi [Hz]")
    ax.set_ylim(0, 100)
    ax.set_title(f"Root locus, nu {pts[0].nu:.0%} -> {pts[-1].nu:.0%}, r_g0 = {r:g}, "
                 f"omega_p0 = {args.omega_p:g} rad/s, T_s0 = {args.torque:g} N m (Figure 5)")
    _finish(plt, fig, ax, path)


# -- traction ------------------------------------------------------------------------
def run_traction(args) -> int:
    from plant import traction

    params = _params(args)
    if params.traction is None:
        raise UserError(f"{params.path}: no traction section")
    plt = _pyplot()
    nu = np.linspace(0.0, 0.10, 401)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in params.traction.curves:
        ax.plot(nu * 100, [traction.mu(float(n), c.r_g, params.traction) for n in nu],
                label=f"{c.name} (r_g = {c.r_g:g})")
    ax.set_xlabel("slip nu [%]")
    ax.set_ylabel("traction coefficient mu [-]")
    ax.set_title("Traction curves (Figure 4)")
    ax.grid(alpha=0.3)
    _finish(plt, fig, ax, args.plot)
    print(f"wrote {args.plot}")
    return 0
