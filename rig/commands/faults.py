"""`rig faults [--json]`: the faults the simulated rig can inject, with detection bounds.

``--json`` prints [{"name": ..., "bound_ms": ..., "outcome": "stop" | "tolerate"}, ...]
(bound_ms null: nothing has to detect it); without it, a table with where each fault is
injected and what it does. Inject one with ``rig run SEQUENCE --inject NAME@SECONDS``.

``--suite`` injects every fault (or those named by ``--only``) into its own run of
configs/sequences/faults.yaml and measures detection time, outcome and slip
(rig/faults/suite.py); exit 0 only if every fault is handled as the catalogue says.
``--sweep SEQUENCE`` injects every fault at ``--points N`` points spread over the
sequence (or ``--every S`` seconds of it), one run per (fault, point): the matrix of
operating points, detection times, slip and verdicts, a summary per fault (its worst
point) and with ``--plot PNG`` max |nu| over the run's time axis. With ``--json`` the
records are printed as JSON; ``--table FILE`` turns such a JSON file (suite or sweep)
into the markdown table of docs/faults.md.
"""
from __future__ import annotations

import json
import math
import sys

from plant.config import Section, unknown


def register(sub) -> None:
    p = sub.add_parser("faults", help="list the injectable faults and their detection bounds")
    p.add_argument("--json", action="store_true", help="one JSON list: name, bound_ms, outcome")
    p.add_argument("--config", default=None, metavar="RIG_YAML",
                   help="rig configuration (default configs/rig.yaml): frames, watchdogs, sim")
    p.add_argument("--suite", action="store_true",
                   help="inject every fault into its own run and measure it (slow: one run each)")
    p.add_argument("--only", action="append", default=None, metavar="NAME",
                   help="with --suite: just this fault (repeatable)")
    p.add_argument("--at", type=float, default=None, metavar="S",
                   help="with --suite: injection time [s after the start] (default 4.7)")
    p.add_argument("--sequence", default=None, metavar="PATH",
                   help="with --suite: the sequence (default configs/sequences/faults.yaml)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="with --suite: runs at a time (default: one per CPU)")
    p.add_argument("--logs", default=None, metavar="DIR",
                   help="with --suite: keep each run's MCAP log in DIR (NAME.mcap)")
    p.add_argument("--sweep", default=None, metavar="SEQUENCE",
                   help="with --suite: every fault at points spread over SEQUENCE")
    p.add_argument("--points", type=int, default=None, metavar="N",
                   help="with --sweep: N points (default 20)")
    p.add_argument("--every", type=float, default=None, metavar="S",
                   help="with --sweep: a point every S seconds of the sequence")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="with --sweep: max |nu| against the injection time, a line per fault")
    p.add_argument("--table", default=None, metavar="SUITE_JSON",
                   help="print the markdown table of a saved `rig faults --suite [--sweep] "
                        "--json`")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.errors import UserError
    needs_suite = [o for o, v in (("--only", args.only), ("--at", args.at is not None),
                                  ("--sequence", args.sequence), ("--jobs", args.jobs is not None),
                                  ("--logs", args.logs), ("--sweep", args.sweep),
                                  ("--points", args.points is not None),
                                  ("--every", args.every is not None), ("--plot", args.plot)) if v]
    if args.table and (args.suite or needs_suite or args.config):
        raise UserError(f"--table prints a saved suite's table: it takes no "
                        f"{'--suite' if args.suite else (needs_suite or ['--config'])[0]}")
    if needs_suite and not args.suite:
        raise UserError(f"{needs_suite[0]} needs --suite (without it rig faults lists the "
                        "catalogue)")
    if args.table:
        return _table(args.table)
    if args.suite:
        return _suite(args)
    return _list(args)


def _table(path: str) -> int:
    from rig.errors import UserError
    from rig.faults.suite import markdown_table, sweep_markdown
    try:
        with open(path, encoding="utf-8") as fh:
            records = json.load(fh)
        sweep = bool(records) and "point" in records[0] and len(
            {r["inject_s"] for r in records}) > 1
        print(sweep_markdown(records) if sweep else markdown_table(records))
    except OSError as exc:
        raise UserError(f"--table {path}: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"--table {path}: not a `rig faults --suite --json` file "
                        f"({type(exc).__name__}: {exc})") from None
    return 0


def _suite(args) -> int:
    from rig.errors import UserError
    from rig.faults.catalogue import Injection
    from rig.faults.injector import check_reachable
    from rig.faults.suite import INJECT_AT_S, SEQUENCE, default_jobs, run_suite
    from rig.runfiles import load_run_files

    at = INJECT_AT_S if args.at is None else args.at
    if not math.isfinite(at) or at < 0:
        raise UserError("--at must be a finite number of seconds >= 0")
    names = None
    known = [f.name for f in _faults(args.config)]
    if args.only:
        for n in args.only:
            if n not in known:
                raise UserError(f"--only {n}: {unknown('fault', n, known)}")
        names = list(args.only)
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise UserError("--jobs must be at least 1")
    if args.sweep is not None:
        return _sweep(args, names, jobs)
    for opt, v in (("--points", args.points), ("--every", args.every), ("--plot", args.plot)):
        if v is not None:
            raise UserError(f"{opt} needs --sweep SEQUENCE")
    files = load_run_files(args.sequence or SEQUENCE, config=args.config)
    for line in check_reachable([Injection("", at)], files.seq, files.rc.safe_stop.timeout_s,
                                option="--at", label=lambda inj: f"{inj.t:g}"):
        print(f"rig faults: warning: {line}", file=sys.stderr)
    if args.logs:                           # each run's log is a record (rig/outputs.py)
        from pathlib import Path

        from rig.outputs import refuse_existing_record
        for name in names or [f.name for f in _faults(args.config)]:
            refuse_existing_record(Path(args.logs) / f"{name}.mcap", "--logs")
    records = run_suite(names, jobs=jobs, at=at, sequence=args.sequence or SEQUENCE,
                        log_dir=args.logs, config=args.config)
    bad = [r for r in records if r["problems"]]
    if args.json:
        print(json.dumps(records, indent=1))
    else:
        for r in records:
            det = "-" if r["detection_ms"] is None else f"{r['detection_ms']:.0f} ms"
            print(f"{r['name']:<16} {r['outcome']:<8} bound {r['bound_ms'] or '-'!s:>5} ms  "
                  f"detected {det:>8}  max nu {100 * r['max_nu']:5.2f} %  "
                  f"{'ok' if not r['problems'] else 'FAILS: ' + '; '.join(r['problems'])}")
        print(f"rig faults --suite: {len(records) - len(bad)}/{len(records)} faults handled")
    return 1 if bad else 0


def _faults(config):
    from rig.can.config import CanConfig, default_config_path
    from rig.faults.catalogue import catalogue
    from rig.safety.settings import WatchdogConfig

    rig = Section.load(config or default_config_path())
    wd = WatchdogConfig.from_section(rig.section("watchdogs"))
    sim = rig.section("sim", default_empty=True)
    dev_ms = sim.number("device_watchdog_ms", unit="ms", positive=True, default=20.0)
    return catalogue(CanConfig.from_section(rig), wd, device_watchdog_ms=dev_ms)


def _sweep(args, names, jobs) -> int:
    from rig.errors import UserError
    from rig.faults.suite import run_sweep, sweep_plot, sweep_points, sweep_summary

    if args.at is not None or args.sequence is not None:
        raise UserError("--sweep SEQUENCE chooses the sequence and the points: --at and "
                        "--sequence do not apply")
    if args.points is not None and args.every is not None:
        raise UserError("--points and --every: give one of them")
    if args.plot:                            # refused now, not after the sweep
        from pathlib import Path

        from rig.outputs import refuse_existing
        refuse_existing(args.plot, "--plot")
        if not Path(args.plot).resolve().parent.is_dir():
            raise UserError(f"--plot {args.plot}: no such folder")
    points = 20 if args.points is None and args.every is None else args.points
    times = sweep_points(args.sweep, points=points, every=args.every, config=args.config)
    if args.logs:                           # each run's log is a record (rig/outputs.py)
        from pathlib import Path

        from rig.outputs import refuse_existing_record
        for name in names or [f.name for f in _faults(args.config)]:
            for t in times:
                refuse_existing_record(Path(args.logs) / f"{name}@{t:g}" / f"{name}.mcap",
                                       "--logs")
    print(f"rig faults --sweep: {len(names or _faults(args.config))} faults x {len(times)} "
          f"points of {args.sweep}", file=sys.stderr)
    records = run_sweep(args.sweep, times, names, jobs=jobs, log_dir=args.logs,
                        config=args.config)
    if args.plot:
        sweep_plot(records, args.plot)
        from rig.outputs import wrote
        print(wrote("faults", args.plot, "max |nu| against the injection time"), file=sys.stderr)
    summary = sweep_summary(records)
    if args.json:
        print(json.dumps(records, indent=1))
    else:
        for row in summary:
            w = row["worst"]
            print(f"{row['name']:<18} {row['points'] - row['failed']}/{row['points']} points  "
                  f"worst at {w['inject_s']:g} s: max nu {100 * w['max_nu']:5.2f} %  "
                  f"{'ok' if not w['problems'] else 'FAILS: ' + '; '.join(w['problems'])}")
        n_bad = sum(row["failed"] for row in summary)
        print(f"rig faults --sweep: {len(records) - n_bad}/{len(records)} (fault, point) pairs "
              "handled")
    return 1 if any(r["problems"] for r in records) else 0


def _list(args) -> int:
    faults = _faults(args.config)
    if args.json:
        print(json.dumps([f.as_json() for f in faults]))
        return 0
    rows = [("NAME", "BOUND ms", "OUTCOME", "WHERE", "WHAT")]
    for f in faults:
        what = f.description + (f"; bound counted {f.condition}" if f.condition else "")
        rows.append((f.name, "-" if f.bound_ms is None else f"{f.bound_ms:g}", f.outcome,
                     f.where, what))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(c.ljust(w[i]) for i, c in enumerate(r[:4])) + "  " + r[4])
    return 0
