"""`rig faults [--json]`: the faults the simulated rig can inject, with detection bounds.

``--json`` prints [{"name": ..., "bound_ms": ..., "outcome": "stop" | "tolerate"}, ...]
(bound_ms null: nothing has to detect it); without it, a table with where each fault is
injected and what it does. Inject one with ``rig run SEQUENCE --inject NAME@SECONDS``.

``--suite`` injects every fault (or those named by ``--only``) into its own run of
configs/sequences/faults.yaml and measures detection time, outcome and slip
(rig/faults/suite.py); exit 0 only if every fault is handled as the catalogue says. With
``--json`` the records are printed as JSON; ``--table FILE`` turns such a JSON file into
the markdown table of docs/faults.md.
"""
from __future__ import annotations

import difflib
import json
import math

from plant.config import Section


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
    p.add_argument("--table", default=None, metavar="SUITE_JSON",
                   help="print the markdown table of a saved `rig faults --suite --json`")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.table:
        return _table(args.table)
    if args.suite:
        return _suite(args)
    return _list(args)


def _table(path: str) -> int:
    from rig.errors import UserError
    from rig.faults.suite import markdown_table
    try:
        with open(path, encoding="utf-8") as fh:
            records = json.load(fh)
        print(markdown_table(records))
    except OSError as exc:
        raise UserError(f"--table {path}: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"--table {path}: not a `rig faults --suite --json` file "
                        f"({type(exc).__name__}: {exc})") from None
    return 0


def _suite(args) -> int:
    from rig.errors import UserError
    from rig.faults.suite import INJECT_AT_S, SEQUENCE, default_jobs, run_suite

    at = INJECT_AT_S if args.at is None else args.at
    if not math.isfinite(at) or at < 0:
        raise UserError("--at must be a finite number of seconds >= 0")
    names = None
    if args.only:
        known = [f.name for f in _faults(args.config)]
        for n in args.only:
            if n not in known:
                near = difflib.get_close_matches(n, known, n=1)
                raise UserError(f"--only {n}: unknown fault" + (f"; did you mean {near[0]}?" if near
                                else " (list: rig faults)"))
        names = list(args.only)
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise UserError("--jobs must be at least 1")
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
