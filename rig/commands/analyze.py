"""`rig analyze LOG [--map] [-o DIR] [--json]`: a run's measurement windows (and drive
cycle) reduced to tables (CSV and Parquet) and plots (rig/procedures/analysis.py).

Exit 0 when the tables are written; 1 when a window is flagged (not steady, cut short,
faulted: it stays in the table, marked, never averaged silently); 2 refused (no log, not
MCAP, no windows with --map).
"""
from __future__ import annotations

import math

from rig.outputs import wrote


def register(sub) -> None:
    p = sub.add_parser("analyze", help="reduce a log's recorded windows (and drive cycle) to "
                                       "tables and plots")
    p.add_argument("log", help="MCAP log of rig run or rig map")
    p.add_argument("--map", action="store_true",
                   help="a map's log: every window is a map point; draw the contour plots of "
                        "efficiency and actuation power over ratio and torque, per speed")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="folder for the tables and plots (default LOG without .mcap + "
                        "'-analysis')")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--force", action="store_true",
                   help="write into an output folder that already holds files")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _clean(x):
    """NaN and infinities as JSON null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def run(args) -> int:
    from pathlib import Path

    from rig.commands.replay import emit
    from rig.outputs import refuse_filled_folder
    from rig.procedures.analysis import analyze, default_folder
    refuse_filled_folder(args.output or default_folder(Path(args.log)), "-o", args.force)
    res = analyze(args.log, args.output, map_mode=args.map, plots=not args.no_plots)
    flagged = [r for r in res["windows"] if not r["valid"]]
    report = _clean({"windows": res["windows"], "cycle": res["cycle"], "files": res["files"],
                     "notes": res["notes"], "problems": res["problems"],
                     "flagged": len(flagged),
                     "final_drive": res["final_drive"]})
    emit("analyze", report, args.json, lambda rep: _print(res))
    return 1 if flagged else 0


def _print(res: dict) -> None:
    rows, cyc = res["windows"], res["cycle"]
    flagged = [r for r in rows if not r["valid"]]
    if rows:
        print(f"{len(rows)} windows ({len(flagged)} flagged); final drive "
              f"{res['final_drive']:g}")
        print(f"  {'name':<40} {'r_g':>6} {'w_p':>7} {'T_in':>7} {'P_in W':>8} "
              f"{'eta':>6} {'P_act W':>8}  flags")
        for r in rows:
            print(f"  {r['name'][:40]:<40} {r['r_g']:6.3f} {r['omega_p']:7.2f} "
                  f"{r['T_in']:7.2f} {r['P_in']:8.1f} {r['efficiency']:6.4f} "
                  f"{r['P_act_abs']:8.4f}  {r['flags']}")
    if cyc:
        print("drive cycle:")
        for row in cyc:
            v = row["value"]
            print(f"  {row['quantity']:<22} {v:12.5g} {row['unit']}")
    for f in res["files"]:
        print(wrote("analyze", f))
    return 1 if flagged else 0
