"""`rig faults [--json]`: the faults the simulated rig can inject, with detection bounds.

``--json`` prints [{"name": ..., "bound_ms": ..., "outcome": "stop" | "tolerate"}, ...]
(bound_ms null: nothing has to detect it); without it, a table with where each fault is
injected and what it does. Inject one with ``rig run SEQUENCE --inject NAME@SECONDS``.
"""
from __future__ import annotations

import json

from plant.config import Section


def register(sub) -> None:
    p = sub.add_parser("faults", help="list the injectable faults and their detection bounds")
    p.add_argument("--json", action="store_true", help="one JSON list: name, bound_ms, outcome")
    p.add_argument("--config", default=None, metavar="RIG_YAML",
                   help="rig configuration (default configs/rig.yaml): frames, watchdogs, sim")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.can.config import DEFAULT_CONFIG, CanConfig
    from rig.safety.faults import catalogue
    from rig.safety.settings import WatchdogConfig

    rig = Section.load(args.config or DEFAULT_CONFIG)
    wd = WatchdogConfig.from_section(rig.section("watchdogs"))
    sim = rig.section("sim", default_empty=True)
    dev_ms = sim.number("device_watchdog_ms", unit="ms", positive=True, default=20.0)
    faults = catalogue(CanConfig.from_section(rig), wd, device_watchdog_ms=dev_ms)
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
