"""`rig report LOG [-o report.html] [--force]`: a run's report as one self-contained HTML
file (rig/report/, docs/report.md).

The summary (sequence, steps, outcome, faults and warnings), the key figures, the paper's
Figures 8 and 9, the configuration that ran and the software version, all from the log.
A damaged or cut-short log gives the report of what could be read, its problems listed
in it and on stderr (exit 0). An existing output file is refused unless --force, as an
existing --log is: a report is a record too.
"""
from __future__ import annotations

import sys
from pathlib import Path

from rig.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("report", help="a run's report as one HTML file (no network needed)")
    p.add_argument("log", help="MCAP log written by rig run")
    p.add_argument("-o", "--output", metavar="HTML",
                   help="the report file, a new one (default: LOG with .html)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.set_defaults(func=run)


def beside(log) -> str:
    """The report's default path: the log's with .html."""
    return str(Path(log).with_suffix(".html"))


def refuse_existing(out, force: bool = False) -> None:
    """An existing report file is not overwritten without --force (rig/outputs.py)."""
    from rig.outputs import refuse_existing as refuse
    refuse(out, "-o", force)


def after_run(log) -> str | None:
    """`rig run --report`: the report beside the finished run's log; a failure is one
    line on stderr (the run's own result stands)."""
    if not log:
        return None
    from rig.report import write_report
    try:
        return write_report(log, beside(log))[0]
    except Exception as exc:  # noqa: BLE001 - the run is over: say why, keep its status
        print(f"rig run: report not written: {exc}", file=sys.stderr)
        return None


def run(args) -> int:
    from rig.outputs import wrote
    from rig.report import outcome_word, write_report
    out = args.output or beside(args.log)
    if Path(out).resolve() == Path(args.log).resolve():
        raise UserError(f"-o {out}: that is the log itself")
    refuse_existing(out, args.force)
    out, summary = write_report(args.log, out)
    for p in summary["problems"]:
        print(f"rig report: warning: {p}", file=sys.stderr)
    o = summary["outcome"]
    print(wrote("report", out, f"{outcome_word(o)}: {o['reason']}"))
    return 0
