"""`rig run SEQUENCE`: run a test sequence on the simulated rig (default) or the real one.

Exit 0 when the sequence completes, the rig is SAFE and the log holds everything; 1 with
a one-line reason on an abort, a fault, an e-stop (Ctrl-C, SIGTERM: the safe stop has
run) or an incomplete log; 2 when something was refused before the start.
"""
from __future__ import annotations

import sys

from rig.commands.report import after_run, beside, refuse_existing
from rig.log.live import add_live_arguments, live_from_args, live_line
from rig.progress import Progress, timing_lines

EPILOG = ("exit status: 0 the sequence completed, the rig is SAFE and the log is complete; "
          "1 aborted, fault, e-stop (Ctrl-C and SIGTERM run the safe stop) or the log is "
          "incomplete (the reason is printed); 2 refused before the first frame (bad "
          "argument, file, sequence, bus, or --log names an existing file)")


def register(sub) -> None:
    p = sub.add_parser("run", help="run a test sequence (simulated rig by default)",
                       description="Run a test sequence: check every file, arm, run the "
                                   "sequence, safe stop; every channel goes to an MCAP log.",
                       epilog=EPILOG)
    p.add_argument("sequence", help="sequence YAML, e.g. configs/sequences/smoke.yaml")
    p.add_argument("--bus", default="sim", metavar="SPEC",
                   help="sim (default: the plant simulator in this process, lockstep), "
                        "socketcan:can0, or any python-can INTERFACE:CHANNEL")
    p.add_argument("--fast", action="store_true",
                   help="lockstep as fast as the CPU allows (simulated rig only)")
    p.add_argument("--log", metavar="PATH", help="MCAP log, a new file (default "
                   "LOGDIR/<sequence>-<UTC>.mcap)")
    p.add_argument("--log-dir", metavar="LOGDIR", help="directory of the default log names "
                   "(default: $RIG_LOG_DIR, else ./logs)")
    p.add_argument("--config", metavar="PATH", help="rig configuration (configs/rig.yaml)")
    p.add_argument("--gains", metavar="PATH", help="controller gains (configs/controllers.yaml)")
    p.add_argument("--params", metavar="PATH", help="plant parameters (configs/plant/empact.yaml)")
    p.add_argument("--inject", action="append", default=[], metavar="NAME@SECONDS",
                   help="inject a fault (list: rig faults) this many seconds after the start")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object (ok, reason, times, loop timing)")
    p.add_argument("--report", action="store_true",
                   help="write the run's HTML report beside the log (LOG.html; rig report)")
    add_live_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.errors import UserError
    from rig.session import Session, refuse_existing_log

    if args.fast and args.bus != "sim":
        raise UserError("--fast is for the simulated rig (--bus sim) only: a real rig runs in real time")
    if args.log and args.log_dir:
        raise UserError("--log-dir is where logs go without --log: it does nothing with --log")
    refuse_existing_log(args.log)
    live = live_from_args(args)
    if args.report and args.log:
        refuse_existing(beside(args.log))
    session = Session(args.sequence, bus=args.bus, fast=args.fast, log=args.log,
                      config=args.config, gains=args.gains, params=args.params,
                      inject=args.inject, progress=None if args.quiet else Progress(),
                      log_dir=args.log_dir, live=live)
    if session.injector is not None:      # an injection after the run's end: refused
        from rig.faults.injector import check_reachable
        for line in check_reachable([inj for inj, _ in session.injector.items], session.seq,
                                    session.rc.safe_stop.timeout_s):
            print(f"rig run: warning: {line}", file=sys.stderr)
    compile_s = _compile_plant(session) if args.bus == "sim" else None
    res = session.run()
    for inj in session.injector.not_injected() if session.injector is not None else ():
        print(f"rig run: warning: --inject {inj.name}@{inj.t:g} was not injected: the run "
              f"ended after {res.sim_time:.2f} s of rig time", file=sys.stderr)
    report = after_run(res.log) if args.report else None
    t = res.timing
    if args.json:
        import json
        print(json.dumps({"sequence": session.seq.name, "ok": res.ok, "reason": res.reason,
                          "rig_time_s": res.sim_time, "wall_time_s": res.wall_time,
                          "cycles": res.cycles, "faults": res.faults, "log": res.log,
                          "compile_s": compile_s,
                          "log_problem": res.log_problem,
                          "timing": t, "live": res.live, "report": report,
                          "frames": dict(res.rig.hw.stats) if res.rig is not None else {}}))
        return 0 if res.ok and not res.log_problem else 1
    print(f"rig run {session.seq.name}: {'completed' if res.ok else 'FAILED'}: {res.reason}")
    for line in timing_lines(res, session.seq, compile_s):
        print(f"  {line}")
    if res.log:
        print(f"  log: {res.log}")
    for text in res.faults[1:4]:
        print(f"  also: {text}")
    for line in (live_line(res.live), report and f"report: {report}"):
        if line:
            print(f"  {line}")
    if res.log_problem:
        print(f"rig run {session.seq.name}: log INCOMPLETE: {res.log_problem}")
        return 1
    return 0 if res.ok else 1


def _compile_plant(session) -> float | None:
    """The plant's compiled step built before the run when numba's cache does not hold it
    (the first run after an install or an edit): its seconds, kept out of the run's speed
    figure; None when it was cached."""
    import time

    from plant import jit, stepkernel
    from plant.model import Plant
    if jit.cached(stepkernel.step_kernel):
        return None
    print("rig run: compiling the plant model (once after an install or an edit, about "
          "20 s)", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    Plant(session.params, dt=session.dt)
    return time.perf_counter() - t0
