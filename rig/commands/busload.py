"""`rig bus-load [--config PATH] [--json]`: worst-case CAN load per frame and in total.

Exit status 0 when the load is within ``bus.max_load_pct``; over it, the table is printed
and the refusal follows as one line (exit 2), exactly as `rig run` / `rig sim` refuse
to start.
"""
from __future__ import annotations

import json

from plant.config import Section
from rig.can.busload import bus_load, check_bus_load
from rig.can.config import CanConfig, default_config_path


def register(sub) -> None:
    p = sub.add_parser("bus-load", help="worst-case CAN bus load of a configuration")
    add_options(p)
    p.set_defaults(func=run)


def add_options(p) -> None:
    """--config and --json, as `rig bus-load` and `rig bus-check` take them."""
    p.add_argument("--config", default=None, metavar="PATH",
                   help="rig configuration (default: configs/rig.yaml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def load_can_config(path) -> tuple[CanConfig, float]:
    """rig.yaml's CAN settings and the loop's step [s] (default 1 ms)."""
    root = Section.load(path or default_config_path())
    cfg = CanConfig.from_section(root)
    dt = 1e-3
    if root.has("loop"):  # the loop's step sets which cycle is the busiest; read, not owned
        loop = root.raw("loop")
        if isinstance(loop, dict) and isinstance(loop.get("dt"), (int, float)):
            dt = float(loop["dt"])
    return cfg, dt


def run(args) -> int:
    cfg, dt = load_can_config(args.config)
    report = bus_load(cfg, dt)
    print(json.dumps(report.to_dict()) if args.json else report.table())
    check_bus_load(cfg, dt)
    return 0
