"""`rig sim --bus SPEC`: the plant simulator as its own process, every device of the rig.

It runs its own fixed-step real-time loop until SIGINT/SIGTERM (or --duration), speaks
the rig's DBC from the device side and logs /can/rx, /can/tx, /plant/truth and
/sim/events to MCAP.
"""
from __future__ import annotations

import math
import sys

from rig.log.live import add_live_arguments, live_from_args, live_line


def register(sub) -> None:
    p = sub.add_parser("sim", help="run the plant simulator as a CAN node (its own process)")
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="python-can INTERFACE:CHANNEL, e.g. udp_multicast:239.74.163.2 or "
                        "socketcan:vcan0 (sim is for rig run)")
    p.add_argument("--log", metavar="PATH", help="MCAP log of the simulator (a new file)")
    p.add_argument("--config", metavar="PATH", help="rig configuration (configs/rig.yaml)")
    p.add_argument("--params", metavar="PATH", help="plant parameters")
    p.add_argument("--ratio", type=float, default=0.5,
                   help="initial ratio r_g [-] (default 0.5; within the plant's end stops)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds, S > 0 (default: until SIGINT/SIGTERM)")
    p.add_argument("--report", metavar="PATH",
                   help="write a JSON report at exit: loop timing, missed cycles, frames "
                        "sent per ID, bus and kernel drop counts; with udp_multicast also "
                        "PATH.npz, every frame sent with its kernel stamp (rig bench loop)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --report")
    p.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO etc.")
    p.add_argument("--cpu", type=int, default=None,
                   help="CPU for the simulator's loop (default: another than the rig's "
                        "loop.cpu, so two SCHED_FIFO loops never share one CPU)")
    add_live_arguments(p)            # the live view; its stop ends rig sim as Ctrl-C does
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses
    import os

    from rig.can.bus import open_bus, parse_bus_spec
    from rig.can.endpoint import Endpoint
    from rig.errors import UserError
    from rig.log.runlog import log_problem, open_run_log, refuse_existing_log
    from rig.loop import Loop
    from rig.outputs import refuse_existing
    from rig.rt import apply_realtime
    from rig.runfiles import load_run_files
    from rig.signals import on_stop_signals
    from rig.sim.node import SimNode

    if args.no_rt and args.cpu is not None:
        raise UserError("--cpu pins the real-time loop: it does nothing with --no-rt")
    spec = parse_bus_spec(args.bus)
    if spec.is_sim:
        raise UserError("--bus sim is the in-process simulator of `rig run`; give `rig sim` "
                        "a bus another process can reach, e.g. udp_multicast:239.74.163.2")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration {args.duration:g}: a time in seconds > 0")
    files = load_run_files(config=args.config, params=args.params, with_gains=False)
    rc, params = files.rc, files.params
    stops = params.stops
    lo, hi = (stops.r_g_min, stops.r_g_max) if stops is not None else (0.0, math.inf)
    if not (math.isfinite(args.ratio) and lo <= args.ratio <= hi):
        raise UserError(f"--ratio {args.ratio:g} is outside the plant's end stops "
                        f"r_g {lo:g}..{hi:g}")
    refuse_existing_log(args.log)
    refuse_existing(args.report, "--report", args.force)
    live = live_from_args(args)
    if args.report:
        try:                            # refused now, not after the run
            open(args.report, "a", encoding="utf-8").close()
        except OSError as exc:
            raise UserError(f"--report {args.report}: cannot write: {exc.strerror or exc}") from None
    dt = rc.loop.dt
    cpus = sorted(os.sched_getaffinity(0))
    cpu = args.cpu if args.cpu is not None else next(
        (c for c in cpus if c != rc.loop.cpu), -1)
    # below the rig's priority, on its own CPU, waking by sleep only (no spin): the
    # devices' timing need not be as tight as the controller's
    loop_cfg = dataclasses.replace(rc.loop, cpu=cpu, spin_us=0.0,
                                   sched_fifo_priority=max(0, rc.loop.sched_fifo_priority - 10))
    bus = open_bus(spec, rc.can, own_ids=Endpoint.devices(rc.can, dt).tx_ids, dt=dt)
    if bus.preflight is not None:
        print(bus.preflight.text(), file=sys.stderr)
    tap = None
    try:
        if args.report:
            bus.record_echoes()
        if args.log or live:
            tap = open_run_log(args.log, files, record="sim", blocking=False, avoid_cpu=cpu,
                               meta={"bus": spec.text, "dt": repr(dt)}, live=live)
        node = SimNode(rc.can, rc.sim, params, bus, dt=dt, r_g0=args.ratio, tap=tap)
    except BaseException:               # a refusal before the start: the bus closed too
        bus.close()
        if tap is not None:
            tap.close()
        raise
    loop = Loop.from_config(loop_cfg, lockstep=False)
    rt = None
    if not args.no_rt:
        rt = apply_realtime(loop_cfg)
        for line in rt.messages:
            print(f"rig sim: warning: {line}", file=sys.stderr)
    max_cycles = None if args.duration is None else int(round(args.duration / dt))
    print(f"rig sim: devices on {spec.text}, {1 / dt:.0f} Hz", file=sys.stderr, flush=True)
    stats = None
    status = 0
    with on_stop_signals(lambda name: loop.stop()):
        try:
            bus.discard_pending()           # the start-up backlog: staler than any watchdog
            stats = loop.run(_stoppable(node.cycle, tap, loop) if live else node.cycle,
                             max_cycles=max_cycles)
        finally:
            if rt is not None:
                rt.restore()
            try:
                if args.report:
                    for path in _report(args.report, stats or loop.stats(), node, bus,
                                        rc.can.db):
                        print(f"rig sim: wrote {path}", file=sys.stderr)
            except OSError as exc:          # the run's record is still closed below
                print(f"rig sim: --report {args.report}: cannot write: {exc.strerror or exc}",
                      file=sys.stderr)
                status = 1
            finally:
                bus.close()
                if tap is not None:
                    tap.close()
                    problem = log_problem(tap) if args.log else None
                    if live_line((tap.summary or {}).get("live")):
                        print(f"rig sim: {live_line(tap.summary['live'])}", file=sys.stderr)
                    if problem:
                        print(f"rig sim: log INCOMPLETE: {problem}", file=sys.stderr)
                        status = 1
    print(f"rig sim: {stats['cycles']} cycles, lateness p50/p99/max "
          f"{stats['lateness_us_p50']:.0f}/{stats['lateness_us_p99']:.0f}/"
          f"{stats['lateness_us_max']:.0f} us, overruns {stats['overruns']}, "
          f"missed {stats['missed']}", file=sys.stderr)
    for text in node.events[-5:]:
        print(f"  {text}", file=sys.stderr)
    return status


def _report(path: str, stats: dict, node, bus, db) -> list[str]:
    """What this node did, for a comparison with what the rig received: frames sent per
    frame name (what reached the bus: its own echoes where the interface gives them back,
    else what the interface accepted in total), missed cycles (a frame due on a missed
    cycle is late, never sent twice nor skipped: frames go by the node's cycle count)."""
    import json
    import numpy as np
    sent = None
    written = []
    if bus.echoes is not None and bus.echoes[0]:
        ids, stamps, data = bus.echoes
        np.savez(path + ".npz", ids=np.frombuffer(ids, dtype=np.uint16),
                 stamps=np.frombuffer(stamps, dtype=np.float64),
                 data=np.frombuffer(bytes(data), dtype=np.uint8).reshape(-1, 8))
        written.append(path + ".npz")
        names = {i: f.name for i, f in db.by_id.items()}
        sent = {names.get(int(i), hex(int(i))): int(n)
                for i, n in zip(*np.unique(np.frombuffer(ids, dtype=np.uint16),
                                           return_counts=True))}
    rep = {"loop": stats, "bus": dict(bus.counts), "kernel_drops": bus.kernel_drops(),
           "rcvbuf": bus.rcvbuf(), "sent_by_frame": sent, "device_rx": dict(node.ep.stats),
           "device_rx_by_frame": node.ep.frame_stats(), "events": node.events[-20:]}
    with open(path, "w", encoding="utf-8") as f:
        json.dump(rep, f)
    return [path] + written


def _stoppable(cycle, tap, loop):
    """The node's cycle, and a stop asked from the live view ends the loop (as Ctrl-C)."""
    def run(info):
        if tap.stop_requested():
            loop.stop()
        return cycle(info)
    return run
