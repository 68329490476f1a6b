"""`rig identify LOG [LOG...] --fit GROUPS -o FITTED.yaml`: model parameters fitted to logs.

The model driven by each log's commands is compared with the logged measurements and
the chosen parameters are moved (scipy.optimize.least_squares) until they match best;
FITTED.yaml is an overlay of the parameter file holding only the fitted values (`rig run
--params FITTED.yaml`, `rig replay --params FITTED.yaml`). docs/identification.md
documents the groups, the method, the output and what "not identifiable" means.
Exit status: 0 fitted, 1 no parameter was identifiable from these logs (the overlay is
written, empty), 2 refused (bad group, log, window: one line).
"""
from __future__ import annotations

import json
import sys


def register(sub) -> None:
    from plant.identify import GROUPS
    p = sub.add_parser("identify", help="fit model parameters (traction, friction, drives) "
                                        "to rig logs")
    p.add_argument("logs", nargs="*", metavar="LOG", help="MCAP logs of one rig (rig run)")
    p.add_argument("--fit", metavar="GROUPS",
                   help="comma-separated groups or parameters: " + "; ".join(
                       f"{g}: {w}" for g, w in GROUPS.items())
                   + "; or one parameter, e.g. MED.mu_max (see --list)")
    p.add_argument("--params", metavar="PATH",
                   help="prior plant parameters, the fit's start (default "
                        "configs/plant/empact.yaml; an overlay is fine)")
    p.add_argument("-o", "--output", metavar="FITTED.yaml",
                   help="the overlay of fitted values to write")
    p.add_argument("--plot", metavar="PNG",
                   help="Figure 8 before/after per log, and PNG-traction.png")
    p.add_argument("--from", dest="t_from", type=float, metavar="S",
                   help="compare from this log time [s] on (the model runs from the start)")
    p.add_argument("--to", dest="t_to", type=float, metavar="S",
                   help="compare up to this log time [s]")
    p.add_argument("--steady", action="store_true",
                   help="compare steady segments only (no shifting, speed and torques held)")
    p.add_argument("--follow", type=float, metavar="HZ",
                   help="bandwidth of the loop that keeps the model's servos on the logged "
                        "motion (default per group: traction 20, friction 5, drives 0 = "
                        "the commands alone)")
    p.add_argument("--channels", metavar="LIST",
                   help="compared channels instead of the groups' own (r_g, nu, omega_p, "
                        "omega_s, T_mp, T_ms, T_in, T_ds, T_d, T_l)")
    p.add_argument("--weight", action="append", default=[], metavar="CHANNEL=W",
                   help="weight of a channel's normalised RMS in the residual (default 1)")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="worker processes for the model evaluations (default: the CPUs, at "
                        "most one per parameter plus one)")
    p.add_argument("--max-steps", type=int, default=30, metavar="N",
                   help="least-squares steps per run (default 30)")
    p.add_argument("--list", action="store_true",
                   help="list the groups' parameters with their priors and bounds")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.errors import UserError
    from rig.identify.run import Options, catalogue_rows, identify, text_report

    if args.list:
        rows = catalogue_rows(args.params)
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            group = None
            for r in rows:
                if r["group"] != group:
                    group = r["group"]
                    print(f"{group}: {r['group_what']}")
                lo, hi = r["bounds"]
                print(f"  {r['name']:20} prior {r['prior']:<10.5g} {r['unit']:4} bounds "
                      f"{lo:.4g} .. {hi:.4g}  ({r['what']})")
        return 0
    if not args.logs:
        raise UserError("no LOG given")
    if not args.fit:
        raise UserError("--fit GROUPS is needed (rig identify --list shows them)")
    if not args.output:
        raise UserError("-o FITTED.yaml is needed (where the fitted overlay goes)")
    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be at least 1")
    if args.max_steps < 1:
        raise UserError(f"--max-steps {args.max_steps}: must be at least 1")
    if args.follow is not None and not 0 <= args.follow <= 200:
        raise UserError(f"--follow {args.follow:g}: must be 0 (commands alone) to 200 Hz")
    weights = {}
    for w in args.weight:
        name, _, value = w.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            raise UserError(f"--weight {w}: expected CHANNEL=NUMBER") from None
        if not weights[name.strip()] >= 0:
            raise UserError(f"--weight {w}: a weight is >= 0")
    channels = [c.strip() for c in args.channels.split(",") if c.strip()] \
        if args.channels else None
    opt = Options(logs=list(args.logs), fit=args.fit, out=args.output, params=args.params,
                  plot=args.plot, t_from=args.t_from, t_to=args.t_to, steady=args.steady,
                  jobs=args.jobs, follow=args.follow, channels=channels, weights=weights,
                  max_nfev=args.max_steps)
    progress = None if args.quiet else (
        lambda text: print(f"rig identify: {text}", file=sys.stderr, flush=True))
    rep, status = identify(opt, progress)
    for line in rep["problems"]:
        print(f"rig identify: warning: {line}", file=sys.stderr)
    for line in rep["notes"]:
        print(f"rig identify: note: {line}", file=sys.stderr)
    for line in rep["warnings"]:
        print(f"rig identify: warning: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(rep, indent=2, default=_json))
    else:
        text_report(rep)
    return status


def _json(x):
    """numpy scalars and non-finite floats in the report, as JSON has them."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return v if v == v and abs(v) != float("inf") else None
