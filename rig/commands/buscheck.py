"""`rig bus-check SPEC [--config PATH] [--json]`: is the bus ready for a run?

socketcan: the interface's state as the kernel has it (rig/can/preflight.py: up,
error-active, bitrate and data bitrate as rig.yaml ``bus:`` says, restart-ms,
txqueuelen for the rig's frames, berr-reporting), as a table; exit 0 when ready, 2 with
the one-line refusal `rig run --bus SPEC` would give (it names what is wrong and the
``ip link`` commands that fix it). Other interfaces: the bus is opened and closed, and
what opening it reported (the receive buffer) is printed.
"""
from __future__ import annotations

import json
from dataclasses import asdict

from rig.commands.busload import add_options, load_can_config


def register(sub) -> None:
    p = sub.add_parser("bus-check", help="check a CAN interface against rig.yaml before a run")
    p.add_argument("spec", metavar="SPEC", help="--bus value, e.g. socketcan:can0")
    add_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.can.bus import open_bus, parse_bus_spec

    cfg, dt = load_can_config(args.config)
    spec = parse_bus_spec(args.spec)
    if spec.interface == "socketcan":
        from rig.can.preflight import preflight
        pf = preflight(spec.text, spec.channel, cfg.bus, cfg, dt)
        if args.json:
            print(json.dumps({"spec": spec.text, "ready": pf.ok, "rows": pf.rows,
                              "problems": pf.problems, "fixes": pf.fixes, "notes": pf.notes,
                              "link": asdict(pf.link) if pf.link else None}))
        else:
            print(pf.text())
        pf.raise_if_refused()
        return 0
    bus = open_bus(spec, cfg, dt=dt)
    try:
        rows = {"spec": spec.text, "interface": spec.interface, "channel": spec.channel,
                "rcvbuf": bus.rcvbuf(), "events": bus.events()}
    finally:
        bus.close()
    if args.json:
        print(json.dumps({**rows, "ready": True}))
    else:
        print(f"{spec.text}: opened ({spec.interface} channel {spec.channel!r}"
              + (f", receive buffer {rows['rcvbuf']} bytes" if rows["rcvbuf"] else "") + ")")
        for line in rows["events"]:
            print(f"  {line}")
        print("ready (no interface state to check on this interface)")
    return 0
