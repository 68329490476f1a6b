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
from rig.outputs import refuse_existing, wrote

_RATIO_RANGE = (0.3, 3.0)


def register(sub) -> None:
    p = sub.add_parser("plant", help="modal analysis and traction curves of the plant model")
    p.set_defaults(func=lambda args: _usage(p))
    ps = p.add_subparsers(dest="plant_command", metavar="WHAT")

    m = ps.add_parser("modes", help="undamped eigenfrequencies and spring energies (Figure 3)")
    _common(m)
    m.set_defaults(func=run_modes)

    lo = ps.add_parser("locus", help="root locus over slip 4 %% -> 0 %% (Figure 5)",
                       description="Root locus over slip 4 % -> 0 % (Figure 5): the poles "
                                   "below 100 Hz, each mode followed over slip.")
    _common(lo)
    lo.add_argument("--omega-p", type=float, default=100.0, metavar="W",
                    help="primary speed omega_p0 [rad/s] (default 100)")
    lo.add_argument("--torque", type=float, default=200.0, metavar="T",
                    help="nominal belt torque T_s0 [N m] (default 200)")
    lo.set_defaults(func=run_locus)

    t = ps.add_parser("traction", help="traction curves mu(nu) of LOW, MED, OD (Figure 4)")
    t.add_argument("--plot", metavar="PNG", required=True, help="write the figure here")
    _force(t)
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
    _force(p)
    p.add_argument("--params", metavar="FILE", help="plant parameter file "
                   "(default configs/plant/empact.yaml)")


def _force(p) -> None:
    p.add_argument("--force", action="store_true", help="overwrite an existing --plot PNG")


def _params(args):
    """The plant parameters of --params; an existing --plot refused first (rig/outputs.py)."""
    if getattr(args, "plot", None):
        refuse_existing(args.plot, "--plot", args.force)
    elif getattr(args, "force", False):
        raise UserError("--force overwrites a --plot PNG: it does nothing without --plot")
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
        names = [s.replace("bearing_", "brg_").replace("bending_", "bend_") for s in SPRINGS]
        w = [max(6, len(n)) for n in names]
        print(f"undamped modes at r_g0 = {r:g}: {m.rigid} rigid-body modes; signed share [-] "
              "of the potential energy per spring (+ elongated, - shortened)")
        print(f"{'f [Hz]':>9}  " + " ".join(f"{n:>{wi}}" for n, wi in zip(names, w)))
        for i in range(m.rigid, len(m.hz)):
            print(f"{m.hz[i]:9.2f}  " + " ".join(f"{e:+{wi}.2f}" for e, wi in zip(m.energy[i], w)))
    if args.plot:
        _plot_modes(m, args.plot)
        print(wrote("plant modes", args.plot, "Figure 3"))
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
        for line in locus_table(pts, r, args.omega_p, args.torque):
            print(line)
    if args.plot:
        _plot_locus(pts, r, args, args.plot)
        print(wrote("plant locus", args.plot, "Figure 5"))
    return 0


BAND_HZ = 100.0          # the locus shows the poles below this (Figure 5)
RIGID = 0.05             # rad/s: poles closer to 0 are the rigid-body modes (left out)


def track_modes(pts) -> list[list]:
    """Each mode followed over slip: one list per mode with its pole s [rad/s] at every
    slip of ``pts`` (None where the mode is not there, e.g. a complex pair that has split
    into two real poles). Poles are taken once per conjugate pair (Im s >= 0) and matched
    from one slip to the next by the least total distance in the s-plane
    (scipy.optimize.linear_sum_assignment)."""
    from scipy.optimize import linear_sum_assignment
    tracks: list[list] = []
    last: list[int] = []                 # track index of each pole of the previous slip
    prev = None
    for k, p in enumerate(pts):
        z = np.array([x for x in p.poles if x.imag >= -1e-9])
        here = [-1] * len(z)
        if prev is not None and len(prev) and len(z):
            rows, cols = linear_sum_assignment(np.abs(prev[:, None] - z[None, :]))
            for i, j in zip(rows, cols):
                here[j] = last[i]
        for j, x in enumerate(z):
            if here[j] < 0:
                tracks.append([None] * len(pts))
                here[j] = len(tracks) - 1
            tracks[here[j]][k] = complex(x)
        prev, last = z, here
    band = 2 * math.pi * BAND_HZ
    return [t for t in tracks if any(x is not None and RIGID < abs(x) < band for x in t)]


def locus_table(pts, r_g0: float, omega_p0: float, T_s0: float) -> list[str]:
    """The root locus as a table: a row per slip, a column pair per mode followed over
    slip (its frequency Im s / 2 pi [Hz] and its real part Re s [1/s]: decay rate,
    negative is damped), modes in the order of their frequency at the first slip."""
    tracks = track_modes(pts)
    band = 2 * math.pi * BAND_HZ

    def first_hz(t):
        return next(abs(x.imag) for x in t if x is not None and abs(x) > RIGID) / (2 * math.pi)
    tracks.sort(key=first_hz)
    lines = [f"root locus at r_g0 = {r_g0:g}, omega_p0 = {omega_p0:g} rad/s, T_s0 = "
             f"{T_s0:g} N m: the poles below {BAND_HZ:g} Hz, s = Re + j 2 pi f, each mode "
             "followed over slip (f [Hz], Re [1/s]: < 0 damped, > 0 unstable; - : the mode "
             "is not there, rigid (|s| < 0.05 1/s) or above the band; RHP: a pole with "
             "Re > 0)"]
    head1 = f"{'nu':>6} {'c_br':>11} {'':3}" + "".join(
        f" | {'mode ' + str(i + 1):^15}" for i in range(len(tracks)))
    head2 = f"{'[%]':>6} {'[N m s/rad]':>11} {'':3}" + "".join(
        f" | {'f [Hz]':>6} {'Re [1/s]':>8}" for _ in tracks)
    lines += [head1, head2]
    for k, p in enumerate(pts):
        cells = []
        for t in tracks:
            x = t[k]
            if x is None or not RIGID < abs(x) < band:
                cells.append(f" | {'-':>6} {'-':>8}")
            else:
                cells.append(f" | {x.imag / (2 * math.pi):6.1f} {x.real:8.1f}")
        rhp = "RHP" if any(z.real > 1e-6 for z in p.poles) else ""
        lines.append(f"{p.nu * 100:6.2f} {p.c_br:11.3g} {rhp:3}" + "".join(cells))
    return lines


def _plot_locus(pts, r, args, path: str) -> None:
    plt = _pyplot()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    fig, ax = plt.subplots(figsize=(8.5, 6))
    cmap = plt.get_cmap("viridis")
    nus = [p.nu * 100 for p in pts]
    norm = Normalize(min(nus), max(nus))
    for p in pts:
        z = p.poles[(np.abs(p.poles.imag) < 2 * math.pi * BAND_HZ) & (p.poles.real > -300)]
        ax.plot(z.real, z.imag / (2 * math.pi), ".", ms=4, color=cmap(norm(p.nu * 100)))
    first = pts[0].poles[(np.abs(pts[0].poles.imag) < 2 * math.pi * BAND_HZ)
                         & (pts[0].poles.real > -300)]
    ax.plot(first.real, first.imag / (2 * math.pi), "x", color="r",
            label=f"nu = {pts[0].nu * 100:g} % (start)")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="slip nu [%]")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s / 2 pi [Hz]")
    ax.set_ylim(0, BAND_HZ)
    ax.set_title(f"Root locus, nu {pts[0].nu * 100:g} % -> {pts[-1].nu * 100:g} %, r_g0 = {r:g}, "
                 f"omega_p0 = {args.omega_p:g} rad/s, T_s0 = {args.torque:g} N m (Figure 5)",
                 fontsize=9)
    _finish(plt, fig, ax, path)


# -- traction ------------------------------------------------------------------------
# The ratios the shipped sequences call LOW (every sequence's 'at LOW ratio' step and the
# start of the paper's run, section 5.2) and OD (ratio_sweep's 'LOW -> OD'); MED is r_g 1.
NAMED_RATIOS = (("LOW", 0.5), ("MED", 1.0), ("OD", 2.2))


def run_traction(args) -> int:
    """Figure 4: mu(nu) as the model uses it at the sequences' LOW, MED and OD (solid:
    plant/traction.py interpolates the curves at r_g), beside the paper's curves it is
    made from (thin, dotted: measured at r_g 0.4, 1.1 and 2.26 on another variator,
    Bonsen et al. 2003, which the paper's Figure 4 labels LOW, MED and OD)."""
    from plant import traction

    params = _params(args)
    if params.traction is None:
        raise UserError(f"{params.path}: no traction section")
    plt = _pyplot()
    nu = np.linspace(0.0, 0.10, 401)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (name, r_g), c in zip(NAMED_RATIOS, colours):
        ax.plot(nu * 100, [traction.mu(float(n), r_g, params.traction) for n in nu], color=c,
                label=f"{name} (r_g = {r_g:g}): the model")
    for curve, c in zip(params.traction.curves, colours):
        ax.plot(nu * 100, [traction.mu(float(n), curve.r_g, params.traction) for n in nu], ":",
                color=c, lw=1, label=f"r_g = {curve.r_g:g}: the paper's Figure 4 {curve.name}")
    ax.set_xlabel("slip nu [%]")
    ax.set_ylabel("traction coefficient mu [-]")
    ax.set_title("Traction curves (Figure 4) at the sequences' LOW, MED, OD", fontsize=10)
    ax.grid(alpha=0.3)
    _finish(plt, fig, ax, args.plot)
    print(wrote("plant traction", args.plot, "Figure 4"))
    return 0
