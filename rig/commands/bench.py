"""`rig bench --json NAME...`: speed and memory figures, one JSON object of named figures.

Benchmarks live here and never in timed tests: the machines are shared and noisy, so
each figure is a median over repeats. Each NAME maps to a function returning a dict of
figures; the functions live in the bench/ package, apart from the product code they measure.
"""
from __future__ import annotations

import importlib
import json
import sys

from plant.config import unknown as unknown_name
from rig.errors import UserError

# NAME -> "module:function"; the function takes no argument and returns {figure: value}.
BENCHES: dict[str, str] = {
    "bus-load": "bench.can:bus_load_figure",
    "can-codec": "bench.can:codec",
    "canopen-codec": "bench.canopen:codec",
    "log": "bench.log:bench_log",
    "safety": "bench.safety:supervisor_cycle",
    "sequence": "bench.sequence:run",
    "variator": "bench.plant:variator",
    "friction": "bench.plant:friction",
    "plant": "bench.plant:run",
    "lockstep": "bench.rig:lockstep",
    "loop": "bench.rig:loop",
    "live": "bench.rig:live",
    "replay": "bench.replay:run",
    "plot": "bench.plot:run",
    "controllers": "bench.controllers:run",
    "identify": "bench.identify:run",
    "campaign": "bench.campaign:run",
}


def register(sub) -> None:
    p = sub.add_parser("bench", help="speed figures as one JSON object")
    p.add_argument("names", nargs="*", metavar="NAME",
                   help=f"benchmarks to run (default: all); known: {', '.join(BENCHES) or 'none'}")
    p.add_argument("--json", action="store_true", help="print one JSON object (the default form)")
    p.set_defaults(func=run)


def run(args) -> int:
    names = args.names or list(BENCHES)
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        raise UserError(unknown_name("benchmark", unknown[0], BENCHES))
    figures: dict = {}
    for name in names:
        module, func = BENCHES[name].split(":")
        print(f"bench {name} ...", file=sys.stderr)
        figures.update(getattr(importlib.import_module(module), func)())
    print(json.dumps(figures, indent=None if args.json else 2, sort_keys=True))
    return 0
