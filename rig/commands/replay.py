"""`rig replay LOG --controllers | --plant | --bus SPEC`: offline validation from a log.

--controllers  the logged inputs through the controllers (the log's gains or --gains),
               compared with the logged commands; exit 1 when the log's own gains do
               not reproduce them (with --gains or --params, differences are the
               answer: exit 0)
--plant        the logged commands through the plant model (the log's parameters or
               --params), simulated vs logged measurements; --plot PNG draws Figure 8
--bus SPEC     the logged frames back on a bus with their timing (--speed, --all)
Problems of the log (truncated, damaged) are one line each on stderr; what can be read
is used. docs/replay.md documents the reports (--json).

Several logs (or -o, --workers, --scheduler) make --controllers a replay campaign on the
campaign engine (rig/campaign/replay.py, docs/campaigns.md): one row per log, a summary,
resume; exit 1 when a log's own gains do not reproduce it (without --gains/--params) or
a log could not be replayed.
"""
from __future__ import annotations

import json
import sys

from rig.log.live import add_live_arguments, live_from_args, live_line
from rig.outputs import refuse_existing, wrote


def register(sub) -> None:
    p = sub.add_parser("replay", help="replay a log: controllers, plant model, or frames on a bus")
    p.add_argument("log", nargs="+", help="MCAP log written by rig run (--controllers: "
                                          "several, a replay campaign)")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--controllers", action="store_true",
                      help="feed the logged measurements and setpoints to the controllers")
    mode.add_argument("--plant", action="store_true",
                      help="drive the plant model with the logged commands")
    mode.add_argument("--bus", metavar="SPEC",
                      help="send the logged frames on this bus (socketcan:can0, "
                           "udp_multicast:239.74.163.2, sim)")
    p.add_argument("--gains", metavar="PATH",
                   help="--controllers: gains to try instead of the log's")
    p.add_argument("--params", metavar="PATH",
                   help="plant parameters instead of the log's (--plant: the model; "
                        "--controllers: their kinematics and estimates)")
    p.add_argument("--plot", metavar="PNG", help="--plant: Figure 8, simulation dashed")
    p.add_argument("--force", action="store_true", help="--plot: overwrite an existing PNG")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="--bus: time factor (2 = twice as fast; 0 = no waiting)")
    p.add_argument("--all", action="store_true",
                   help="--bus: every logged frame (/can/rx and /can/tx), not only the rig's")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    p.add_argument("--one-process", action="store_true",
                   help="--controllers: read the log in this process, not a second one")
    add_live_arguments(p)
    from rig.commands.campaign import add_engine_arguments
    add_engine_arguments(p, "--controllers campaign: ", "replay-HASH")
    p.set_defaults(func=run)


def progress_for(log, label: str, quiet: bool):
    from rig.replay.progress import NoProgress, Progress
    if quiet:
        return NoProgress()
    span = log.span
    return Progress(label, (span[1] - span[0]) / 1e9 if span else None)


def emit(command: str, report: dict, as_json: bool, text) -> None:
    """The log's problems and the notes one line each on stderr, then the report: JSON,
    or ``text(report)`` (a function that prints the human form)."""
    for line in report.get("problems", ()):
        print(f"rig {command}: warning: {line}", file=sys.stderr)
    for line in report.get("notes", ()):
        print(f"rig {command}: note: {line}", file=sys.stderr)
    if as_json:
        print(json.dumps(report, indent=2))
    else:
        text(report)


def run(args) -> int:
    from rig.errors import UserError
    from rig.replay import ReplayLog

    used = [o for o, v in (("--gains", args.gains and not args.controllers),
                           ("--params", args.params and args.bus),
                           ("--plot", args.plot and not args.plant),
                           ("--force", args.force and not args.plot),
                           ("--all", args.all and not args.bus),
                           ("--speed", args.speed != 1.0 and not args.bus),
                           ("--one-process", args.one_process and not args.controllers),
                           ("--live", args.live and not args.bus)) if v]
    if used:
        raise UserError(f"{used[0]} does not apply to this mode (see rig replay --help)")
    campaign = len(args.log) > 1 or args.out or args.workers is not None or args.scheduler
    if campaign:
        if not args.controllers:
            raise UserError("several logs, -o, --workers and --scheduler are for "
                            "--controllers (a replay campaign)")
        if args.live:
            raise UserError("--live does not apply to a replay campaign")
        return _campaign(args)
    args.live_options = live_from_args(args)
    refuse_existing(args.plot, "--plot", args.force)
    log = ReplayLog(args.log[0])
    if args.controllers:
        return _controllers(args, log)
    if args.plant:
        return _plant(args, log)
    if not args.speed >= 0:
        raise UserError(f"--speed {args.speed:g}: must be >= 0")
    return _bus(args, log)


def _controllers(args, log) -> int:
    from controllers.gains import load_gains
    from rig.replay import replay_controllers

    from plant.params import load_params

    gains = load_gains(args.gains) if args.gains else None
    params = load_params(args.params) if args.params else None
    rep = replay_controllers(log, gains=gains, gains_label=args.gains, params=params,
                             params_label=args.params,
                             progress=progress_for(log, "replay", args.quiet),
                             parallel=False if args.one_process else None)
    emit("replay", rep, args.json, lambda rep: _controllers_text(rep, log))
    return 0 if rep["identical"] or args.gains or args.params else 1


def _campaign(args) -> int:
    from rig.campaign.replay import run_replays
    from rig.commands.campaign import check_engine_arguments
    from rig.errors import UserError

    check_engine_arguments(args)
    if args.one_process:
        raise UserError("--one-process does not apply to a replay campaign (one process "
                        "per worker)")
    res = run_replays(args.log, args.out, gains=args.gains, params=args.params,
                      workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    rows = res["rows"]
    changed = [r for r in rows if not r.get("error") and not r.get("identical")]
    errors = [r for r in rows if r.get("error")]
    if args.json:
        print(json.dumps({"logs": len(rows), "identical": len(rows) - len(changed) - len(errors),
                          "different": [{"log": r["log"], "changed": r["changed"]}
                                        for r in changed],
                          "errors": [{"log": r["log"], "error": r["error"]} for r in errors],
                          "dir": res["dir"], "markdown": res["markdown"],
                          "html": res["html"]}, indent=2))
    else:
        print(f"rig replay --controllers: {len(rows)} logs: "
              f"{len(rows) - len(changed) - len(errors)} identical, {len(changed)} different, "
              f"{len(errors)} not replayed; gains: {args.gains or 'each log its own'}; "
              f"params: {args.params or 'each log its own'}")
        for r in changed:
            print(f"  DIFFERENT {r['log']}: {r['failed']}")
        for r in errors:
            print(f"  ERROR {r['log']}: {r['error']}")
        print(f"  results: {res['dir']}/results.parquet (and .csv); summary: {res['html']}")
    if errors:
        return 1
    return 0 if not changed or args.gains or args.params else 1


def _controllers_text(rep: dict, log) -> None:
    verdict = "IDENTICAL" if rep["identical"] else "DIFFERENT"
    t0, t1 = rep["t_running"]
    span = f"t = {t0:.3f} .. {t1:.3f} s" if t0 is not None and t1 is not None else "none"
    print(f"rig replay --controllers {log.path}: {verdict}: {rep['cycles_compared']} "
          f"RUNNING cycles of {rep['cycles']} compared ({span}); gains: {rep['gains']}; "
          f"params: {rep['params']}; setpoints: {rep['setpoints']}")
    print(f"  {'command':8} {'max |diff|':>12} {'rms':>12} {'mismatches':>11}  first at"
          "   (differences in N m)")
    for name, c in rep["channels"].items():
        first = f"{c['first_mismatch_t']:.3f} s" if c["first_mismatch_t"] is not None else "-"
        print(f"  {name:8} {_g(c['max_abs']):>12} {_g(c['rms']):>12} "
              f"{c['mismatches']:>11}  {first}")
    print(f"  {rep['log_seconds']:.2f} s of log in {rep['wall_seconds']:.2f} s "
          f"({rep['rt_factor'] or 0:.1f}x real time)")


def _plant(args, log) -> int:
    from plant.params import load_params
    from rig.replay.plant import replay_plant

    params = load_params(args.params) if args.params else None
    rep = replay_plant(log, params=params, params_label=args.params, plot=args.plot,
                       progress=progress_for(log, "replay", args.quiet))
    emit("replay", rep, args.json, lambda rep: _plant_text(rep, log))
    return 0


def _plant_text(rep: dict, log) -> None:
    st = rep["start"]
    print(f"rig replay --plant {log.path}: {rep['cycles']} cycles ({rep['log_seconds']:.2f} s "
          f"in {rep['wall_seconds']:.2f} s); params: {rep['params']}; start r_g = "
          f"{st['r_g']:.4g}, omega_p = {st['omega_p']:.4g} rad/s ({st['from']})")
    print(f"  {'channel':8} {'unit':>5} {'rms':>11} {'max |err|':>11} {'nrms [-]':>9} "
          f"{'corr [-]':>9} {'samples':>8}")
    for name, c in rep["channels"].items():
        unit, scale = PLANT_UNITS.get(name, ("", 1.0))
        print(f"  {name:8} {unit:>5} {_g(_scaled(c['rms'], scale)):>11} "
              f"{_g(_scaled(c['max_abs'], scale)):>11} {_g(c['nrms']):>9} "
              f"{'-' if c['corr'] is None else format(c['corr'], '.6f'):>9} {c['samples']:>8}")
    if rep.get("plot"):
        print(wrote("replay", rep["plot"], "Figure 8, simulation dashed"))


def _bus(args, log) -> int:
    from rig.replay.bus import replay_bus

    rep = replay_bus(log, args.bus, speed=args.speed, all_frames=args.all,
                     progress=progress_for(log, "replay", args.quiet), live=args.live_options)
    emit("replay", rep, args.json, _bus_text)
    return 1 if rep["failed"] or rep["stopped"] else 0   # refused frames, a stop: not whole


def _bus_text(rep: dict) -> None:
    print(f"rig replay --bus {rep['bus']}: {rep['frames']} frames of {', '.join(rep['topics'])} "
          f"sent ({rep['failed']} refused), {rep['log_seconds']:.2f} s of log in "
          f"{rep['wall_seconds']:.2f} s at speed {rep['speed']:g}; {rep['late_frames']} "
          f"frames over 1 ms late (at most {rep['late_max_ms']:.2f} ms)")
    for text in rep["bus_events"]:
        print(f"  bus: {text}")
    if live_line(rep["live"]):
        print(f"  {live_line(rep['live'])}")
    if rep["stopped"]:
        print(f"  stopped: {rep['stopped']}")


# the plant replay's channels in the units the status line and the plots use (the
# report's --json keeps the log's SI units: nu as a fraction)
PLANT_UNITS = {"r_g": ("-", 1.0), "nu": ("%", 100.0), "omega_p": ("rad/s", 1.0),
               "omega_s": ("rad/s", 1.0), "T_mp": ("N m", 1.0), "T_ms": ("N m", 1.0),
               "T_in": ("N m", 1.0), "T_ds": ("N m", 1.0), "T_d": ("N m", 1.0),
               "T_l": ("N m", 1.0)}


def _scaled(x, scale: float):
    return None if x is None else x * scale


def _g(x, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}g}"
