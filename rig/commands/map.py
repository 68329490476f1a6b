"""`rig map MAP.yaml [--print] [--log PATH] [--fast] ...`: an efficiency / actuation-power
map from a compact grid (rig/procedures/map.py).

Generates the test sequence from the grid (skipped points noted), then either prints it
(``--print``) or writes it next to the log (LOG with ``.sequence.yaml``) and runs it as
`rig run` does (the same checks, summary and exit statuses). A grid of which no point
remains within the limits is refused before any frame (exit 2).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("map", help="generate and run (or print) an efficiency map's sequence",
                       description="Generate the test sequence of an efficiency and "
                                   "actuation-power map from a grid (ratios, speeds, loads) "
                                   "and run it like `rig run`, or print it with --print.")
    p.add_argument("map", metavar="MAP.yaml", help="map grid, e.g. configs/maps/efficiency_3x3x3.yaml")
    p.add_argument("--print", dest="print_only", action="store_true",
                   help="print the generated sequence and exit (nothing runs)")
    p.add_argument("--bus", default="sim", metavar="SPEC", help="as rig run (default sim)")
    p.add_argument("--fast", action="store_true", help="lockstep as fast as the CPU allows")
    p.add_argument("--log", metavar="PATH", help="MCAP log, a new file (default "
                   "logs/<map name>-<UTC>.mcap); the sequence goes beside it")
    p.add_argument("--config", metavar="PATH", help="rig configuration (configs/rig.yaml)")
    p.add_argument("--gains", metavar="PATH", help="controller gains (configs/controllers.yaml)")
    p.add_argument("--params", metavar="PATH", help="plant parameters (configs/plant/empact.yaml)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--json", action="store_true", help="the run's summary as one JSON object")
    p.set_defaults(func=run)


def run_arguments(run_cmd, **given) -> argparse.Namespace:
    """`rig run`'s arguments with every option at its default but those ``given`` (the run
    command's own parser: an option it gains needs no change here)."""
    parser = argparse.ArgumentParser(add_help=False)
    run_cmd.register(parser.add_subparsers(dest="command"))
    ns = parser.parse_args(["run", given["sequence"]])
    for k, v in given.items():
        setattr(ns, k, v)
    return ns


def run(args) -> int:
    from controllers.gains import load_gains
    from plant.params import load_params
    from rig.commands import run as run_cmd
    from rig.errors import UserError
    from rig.procedures.map import generate, load_map
    from rig.rigconfig import load_rig_config
    from rig.sequence import parse_sequence
    from rig.outputs import refuse_existing_record
    from rig.session import default_log_path, refuse_existing_log

    rc = load_rig_config(args.config)
    params, gains = load_params(args.params), load_gains(args.gains)
    spec = load_map(args.map, gains)
    text, points = generate(spec, rc.limits, params, gains)
    log = Path(args.log) if args.log else default_log_path(spec.name)
    seq_path = log.with_name(log.stem + ".sequence.yaml")
    # the generated text is checked as the run will load it, before anything is written
    parse_sequence(text, str(seq_path), rc.limits, params, gains=gains)
    for note in spec.notes:
        print(f"rig map: note: {note}", file=sys.stderr)
    if args.print_only:
        runs = [o for o, v in (("--log", args.log), ("--fast", args.fast),
                               ("--bus", args.bus != "sim"), ("--quiet", args.quiet),
                               ("--json", args.json)) if v]
        if runs:
            raise UserError(f"{runs[0]} is for the run: with --print nothing runs")
        sys.stdout.write(text)
        return 0
    if args.fast and args.bus != "sim":
        raise UserError("--fast is for the simulated rig (--bus sim) only")
    refuse_existing_log(str(log))
    refuse_existing_record(seq_path, "the sequence beside --log")
    try:
        seq_path.parent.mkdir(parents=True, exist_ok=True)
        seq_path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write {seq_path}: {exc.strerror or exc}") from None
    print(f"rig map {spec.name}: {len(points)} points, sequence {seq_path}", file=sys.stderr)
    ns = run_arguments(run_cmd, sequence=str(seq_path), bus=args.bus, fast=args.fast,
                       log=str(log), config=args.config, gains=args.gains, params=args.params,
                       quiet=args.quiet, json=args.json)
    status = run_cmd.run(ns)
    if not args.json:
        print(f"  analyze: rig analyze {log} --map")
    return status
