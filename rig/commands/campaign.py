"""`rig campaign FILE`: every point of a campaign file, one lockstep run each, on Dask.

Exit 0 when every point passed, 1 when one failed, erred or was lost, 2 when the file,
a path, a value, the design or the scheduler was refused (one line, before any run),
130 on Ctrl-C (the rows that arrived are kept: the same command again resumes).
docs/campaigns.md documents the file, the results and the cluster use.
"""
from __future__ import annotations

import json
import sys

EPILOG = ("exit status: 0 every point passed; 1 a point failed its criteria, raised or was "
          "lost; 2 refused before any run (the campaign file, a parameter path or value, "
          "the design, an unreachable scheduler); 130 Ctrl-C (run the same command again "
          "to resume)")


def register(sub) -> None:
    p = sub.add_parser("campaign", help="run a campaign file: many simulated runs on Dask",
                       description="Run every point of a campaign file (parameters varied "
                                   "over a design), one deterministic lockstep run each, on "
                                   "a local Dask cluster or an existing one; rows as they "
                                   "arrive, a summary at the end, resumable.",
                       epilog=EPILOG)
    p.add_argument("file", help="campaign YAML, e.g. configs/campaigns/slip_robustness.yaml")
    add_engine_arguments(p, "", "campaign-NAME")
    p.add_argument("--logs", choices=("all", "failed", "none"),
                   help="MCAP logs to keep in DIR/logs (default: the file's logs:, failed)")
    p.add_argument("--check", action="store_true",
                   help="check the file and every point, print the points, run nothing")
    p.add_argument("--point", type=int, metavar="N",
                   help="write point N's files into DIR/point-N and print the rig run "
                        "command that runs it alone")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    p.set_defaults(func=run)


def add_engine_arguments(p, what: str, default_dir: str) -> None:
    """-o DIR, --workers N, --scheduler ADDRESS (rig campaign, rig replay --controllers)."""
    p.add_argument("-o", "--out", metavar="DIR",
                   help=f"{what}results directory (default LOGDIR/{default_dir}, LOGDIR: "
                        f"$RIG_LOG_DIR, else ./logs); the same DIR again resumes")
    p.add_argument("--workers", type=int, metavar="N",
                   help=f"{what}local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"{what}an existing Dask cluster, e.g. tcp://HOST:8786 (dask "
                        f"scheduler / dask worker, the project installed on every worker)")


def check_engine_arguments(args) -> None:
    from rig.errors import UserError
    if args.workers is not None and args.scheduler:
        raise UserError("--workers is for the local cluster; with --scheduler the cluster's "
                        "workers do the work")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")


def default_out(name: str):
    """LOGDIR/campaign-NAME (rig.session.log_dir: $RIG_LOG_DIR, else ./logs)."""
    from rig.session import log_dir
    return log_dir() / f"campaign-{name}"


def run(args) -> int:
    from rig.campaign.spec import load_campaign

    check_engine_arguments(args)
    camp = load_campaign(args.file)
    out = args.out or default_out(camp.name)
    if args.check:
        return _check(camp)
    if args.point is not None:
        return _point(camp, args.point, out)
    from rig.campaign.driver import run_campaign
    res = run_campaign(camp, out, workers=args.workers, scheduler=args.scheduler,
                       logs=args.logs, quiet=args.quiet)
    bad = res["failed"] + res["error"] + res["lost"]
    if args.json:
        print(json.dumps({k: res[k] for k in ("points", "passed", "failed", "error", "lost",
                                               "ran", "skipped", "dir", "markdown", "html")}))
    else:
        print(f"rig campaign {camp.name}: {res['points']} points: {res['passed']} passed, "
              f"{res['failed']} failed, {res['error']} with an error, {res['lost']} lost "
              f"({res['ran']} run now, {res['skipped']} done before)")
        print(f"  results: {res['dir']}/results.parquet (and .csv); summary: {res['html']}")
    return 1 if bad else 0


def _check(camp) -> int:
    pts = camp.points()
    print(f"rig campaign {camp.name}: {len(pts)} points ({camp.design}"
          f"{'' if camp.design == 'grid' else f', seed {camp.seed}'}) on "
          f"{', '.join(s[3] for s in camp.sequences)}; metrics: {', '.join(camp.metrics)}")
    for pt in pts[:50]:
        vals = ", ".join(f"{k} = {v!r}" for k, v in pt.values.items())
        print(f"  {pt.index:4d} {pt.key}  {vals}" + (f"  inject {' '.join(pt.inject)}"
                                                     if pt.inject else ""))
    if len(pts) > 50:
        print(f"  ... {len(pts) - 50} more")
    return 0


def _point(camp, n: int, out) -> int:
    from pathlib import Path

    from rig.campaign.point import materialise
    from rig.errors import UserError
    pts = camp.points()
    if not 0 <= n < len(pts):
        raise UserError(f"--point {n}: the campaign has points 0 to {len(pts) - 1}")
    pt = pts[n]
    d = Path(out) / f"point-{n}"
    f = materialise({"files": pt.files}, d)
    inject = "".join(f" --inject {t}" for t in pt.inject)
    print(f"rig campaign {camp.name}: point {n} ({pt.key}) written to {d}", file=sys.stderr)
    print(f"rig run {f['sequence.yaml']} --fast --config {f['rig.yaml']} --gains "
          f"{f['controllers.yaml']} --params {f['plant.yaml']}{inject}")
    return 0
