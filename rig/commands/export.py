"""`rig export LOG --format csv|blf|asc -o OUT [--topic T]`: a log for other tools.

Raw frames (/can/rx and /can/tx by default, or the --topic given) go to Vector's BLF or
ASC through python-can's writers, or to CSV; any other topic (decoded channels such as
/rig/sensors) goes to CSV, one column per field. docs/replay.md.
"""
from __future__ import annotations


def register(sub) -> None:
    from rig.replay.export import FORMATS
    p = sub.add_parser("export", help="export a log: frames to BLF/ASC/CSV, a topic to CSV")
    p.add_argument("log", help="MCAP log written by rig run")
    p.add_argument("--format", required=True, choices=FORMATS)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="file to write")
    p.add_argument("--topic", action="append", default=[], metavar="T",
                   help="/can/rx, /can/tx (raw frames; both by default) or one decoded "
                        "topic for CSV (/rig/sensors, /rig/commands, ...)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    p.add_argument("--force", action="store_true", help="overwrite an existing OUT")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.commands.replay import emit, progress_for
    from rig.outputs import refuse_existing, wrote
    from rig.replay import ReplayLog
    from rig.replay.export import export

    refuse_existing(args.output, "-o", args.force)
    log = ReplayLog(args.log)
    rep = export(log, args.format, args.output, topics=args.topic or None,
                 progress=progress_for(log, "export", args.quiet))
    emit("export", rep, args.json, lambda rep: print(wrote(
        "export", rep["output"], f"{rep['format']}: {rep['messages']} messages of "
        f"{', '.join(rep['topics'])}, {rep['log_seconds']:.2f} s")))
    return 0
