"""A run of the rig: load and check everything, open the bus and the log, run, report.

Why here and not in the command: tests, `rig bench` and `rig replay` build the same run
without a terminal. Every file is checked before the first frame is sent (rig.yaml,
plant parameters, gains, the sequence against the limits, the bus load).

Two ways to run:
  lockstep (``--bus sim``): the simulator node lives in this process on a python-can
      virtual bus; one tick = the node publishes feedback, the rig runs its cycle, the
      node takes the commands and steps the plant. Deterministic; ``fast`` unpaced.
  real time (any other bus): the rig alone on its real-time loop; the devices are on
      the bus (the hardware, or `rig sim` in another process).
"""
from __future__ import annotations

import datetime as _dt
import gc
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from controllers.gains import load_gains
from controllers.rig_controllers import RigControllers
from plant.params import load_params
from rig import __version__
from rig.can.bus import open_bus, parse_bus_spec
from rig.can.busload import check_bus_load
from rig.devices import Endpoint
from rig.errors import UserError
from rig.log import LogTap
from rig.loop import CycleInfo, Loop
from rig.rigconfig import load_rig_config
from rig.rt import apply_realtime
from rig.runner import RigCycle
from rig.safety.faults import Injector, catalogue, parse_inject
from rig.safety.supervisor import Supervisor
from rig.sequence import SequenceRunner, load_sequence
from rig.sim.node import SimNode

REPO = Path(__file__).resolve().parents[1]
REALTIME_WARMUP_S = 0.5   # s of IDLE cycles before the start request on a real-time loop


@dataclass
class RunResult:
    ok: bool
    reason: str
    log: str | None
    sim_time: float
    wall_time: float
    cycles: int
    faults: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    truth: dict = field(default_factory=dict)     # last /plant/truth (lockstep)
    rig: RigCycle | None = None
    sim: SimNode | None = None
    log_problem: str | None = None                # one line when the log is incomplete
    live: dict | None = None                      # live view (issue 15): its summary


def default_log_path(name: str) -> Path:
    """logs/NAME-UTC.mcap; a second run of the same sequence within the same second gets
    NAME-UTC-2.mcap and so on (an earlier log is never overwritten)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    path = REPO / "logs" / f"{name}-{stamp}.mcap"
    k = 2
    while path.exists():
        path = REPO / "logs" / f"{name}-{stamp}-{k}.mcap"
        k += 1
    return path


def refuse_existing_log(path) -> None:
    """An explicit --log naming an existing file is refused: an earlier run's record is
    never overwritten (a device or a pipe such as /dev/null is not a record)."""
    if path and Path(path).is_file():
        raise UserError(f"--log {path}: the file exists (an earlier run's record is not "
                        f"overwritten): remove it or give another path")


def log_problem(tap) -> str | None:
    """Why the closed log does not hold everything the run put, or None: a run whose
    record is incomplete must not pass for a complete one."""
    live = tap.lost()                 # what the run's cycles saw too (rig/runner.py)
    if live:
        return live
    summary = tap.summary
    if summary is None:
        return f"log {tap.path}: the writer did not confirm the end of the file"
    lost = int(summary.get("dropped", 0) or 0)
    if lost or summary.get("bad_frames"):
        return (f"log {tap.path}: {lost} messages and {summary.get('bad_frames', 0)} "
                f"batches lost on the way to the file")
    return None


class Session:
    """Everything a run needs, loaded and checked; ``run()`` executes it."""

    def __init__(self, sequence: str, *, bus: str = "sim", fast: bool = False,
                 log: str | Path | None = None, config: str | None = None,
                 gains: str | None = None, params: str | None = None,
                 inject: list[str] | tuple = (), no_log: bool = False, progress=None,
                 max_sim_s: float | None = None, live=None):
        self.rc = load_rig_config(config)
        self.params = load_params(params)
        self.gains = load_gains(gains)
        self.seq = load_sequence(sequence, self.rc.limits, self.params, gains=self.gains)
        self.spec = parse_bus_spec(bus)
        self.fast = fast
        self.dt = self.rc.loop.dt
        check_bus_load(self.rc.can, self.dt)
        faults = catalogue(self.rc.can, self.rc.watchdogs, self.rc.sim.device_watchdog_s * 1e3)
        names = [f.name for f in faults]
        injections = [parse_inject(text, names) for text in inject]
        self.injector = Injector(injections, self.rc.can.db, faults) if injections else None
        if injections and not self.spec.is_sim:
            raise UserError("--inject works on the simulated rig only (--bus sim)")
        self.log_path = None if no_log else Path(log) if log else default_log_path(self.seq.name)
        self.progress = progress
        self.max_sim_s = max_sim_s if max_sim_s is not None else 2.0 * self.seq.longest + 60.0
        self.live = live                  # live view (issue 15): rig.log.live.LiveOptions

    # -- building ---------------------------------------------------------------------
    def _open_tap(self, lockstep: bool):
        if self.log_path is None:
            return None
        tap = LogTap(self.log_path, blocking=lockstep,
                     avoid_cpu=self.rc.loop.cpu if not lockstep else -1,
                     live=self.live)                        # live view (issue 15)
        tap.metadata("run", {"software": "empact-rig", "version": __version__,
                             "sequence": self.seq.name, "bus": self.spec.text,
                             "lockstep": str(lockstep), "fast": str(self.fast),
                             "dt": repr(self.dt),
                             "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat()})
        tap.attach("rig.yaml", self.rc.text, "application/yaml")
        tap.attach("controllers.yaml", self.gains.source_text, "application/yaml")
        tap.attach("plant.yaml", self.params.source_text, "application/yaml")
        tap.attach("sequence.yaml", self.seq.text, "application/yaml")
        tap.attach("empact.dbc", Path(self.rc.can.bus.dbc).read_text(encoding="utf-8"),
                   "text/plain")
        return tap

    def _rig(self, bus, tap, stall, start_after_s: float = 0.0) -> RigCycle:
        ep = Endpoint.rig(self.rc.can, self.dt)
        ctl = RigControllers(self.gains, self.params, self.dt)
        frame_signals = {f.name: frozenset(f.keys) for f in
                         (self.rc.can.db.frame(n) for n in ep.rx_frames)}
        sup = Supervisor(self.rc.limits, self.rc.watchdogs, self.rc.safe_stop, self.dt,
                         frame_signals=frame_signals,
                         load_ratio=self.params.driveline.load_ratio)
        return RigCycle(bus=bus, endpoint=ep, controllers=ctl, supervisor=sup,
                        sequence=SequenceRunner(self.seq, self.dt), tap=tap,
                        injector=self.injector, stall=stall, start_after_s=start_after_s,
                        time_limit_s=self.max_sim_s)

    # -- running ----------------------------------------------------------------------
    def run(self) -> RunResult:
        lockstep = self.spec.is_sim
        tap = self._open_tap(lockstep)
        t_wall = time.perf_counter()
        self._old_signals: dict = {}
        try:
            if lockstep:
                res = self._run_lockstep(tap)
            else:
                res = self._run_realtime(tap)
        finally:
            # the e-stop handlers stay until the log is closed: a second Ctrl-C after the
            # safe stop must not cut the file's end off (nor skip the summary)
            try:
                if tap is not None:
                    tap.close()
            finally:
                self._restore(self._old_signals)
        res.wall_time = time.perf_counter() - t_wall
        res.log = str(self.log_path) if self.log_path else None
        res.log_problem = log_problem(tap) if tap is not None else None
        res.live = (tap.summary or {}).get("live") if tap is not None else None  # issue 15
        return res

    def _signals(self, rig: RigCycle) -> None:
        """Ctrl-C and SIGTERM run the safe stop (an e-stop request to the supervisor); the
        handlers they replace are kept for _restore after the log is closed."""
        old = {}

        def handler(signum, frame):
            name = signal.Signals(signum).name
            rig.request(estop=name)

        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, handler)
        self._old_signals = old

    @staticmethod
    def _restore(old):
        for s, h in old.items():
            signal.signal(s, h)

    def _run_lockstep(self, tap) -> RunResult:
        dt = self.dt
        rig_ep_ids = Endpoint.rig(self.rc.can, dt).tx_ids
        rig_bus = open_bus(self.spec, self.rc.can.bus, own_ids=rig_ep_ids)
        sim_bus = open_bus(self.spec, self.rc.can.bus,
                           own_ids=Endpoint.devices(self.rc.can, dt).tx_ids)
        try:
            return self._lockstep(tap, rig_bus, sim_bus)
        finally:
            rig_bus.close()
            sim_bus.close()

    def _lockstep(self, tap, rig_bus, sim_bus) -> RunResult:
        dt = self.dt
        stall = {"ticks": 0}

        def stall_rig(seconds: float) -> None:      # the rig misses cycles, the plant does not
            stall["ticks"] += max(1, round(seconds / dt))

        rig = self._rig(rig_bus, tap, stall_rig)
        r_g0 = float(self.seq.initial.get("r_g", 0.5))
        sim = SimNode(self.rc.can, self.rc.sim, self.params, sim_bus, dt=dt, r_g0=r_g0,
                      tap=tap, injector=self.injector, log_frames=False)
        max_cycles = self._max_cycles()
        rig_info = CycleInfo(round(dt * 1e9))
        counters = {"rig_cycles": 0, "missed": 0}

        def tick(info: CycleInfo) -> bool:
            sim.publish()
            if stall["ticks"] > 0:
                stall["ticks"] -= 1
                counters["missed"] += 1
                if stall["ticks"] == 0:
                    rig_info.stall_us = counters.pop("stall_start", 0) or 0.0
                go = True
            else:
                _copy_info(info, rig_info, counters)
                go = rig.cycle(rig_info)
                rig_info.stall_us = 0.0
                counters["rig_cycles"] += 1
                if stall["ticks"] > 0:
                    counters["stall_start"] = (stall["ticks"] + 1) * dt * 1e6
            sim.receive(sim.t)
            sim.advance()
            return go

        loop = Loop.from_config(self.rc.loop, lockstep=True, fast=self.fast)
        self._signals(rig)
        # everything built so far (plant, compiled kernels, configs: ~10^5 objects) out of
        # the collector's sight for the run: a full collection walking it costs 0.1-0.2 s
        # of a lockstep run; what the cycles allocate is still collected as usual
        gc.freeze()
        try:
            stats = self._loop(loop, tick, rig, max_cycles)
        finally:
            gc.unfreeze()
        return self._result(rig, sim, stats, max_cycles)

    def _run_realtime(self, tap) -> RunResult:
        ep_ids = Endpoint.rig(self.rc.can, self.dt).tx_ids
        bus = open_bus(self.spec, self.rc.can.bus, own_ids=ep_ids)
        try:
            return self._realtime(tap, bus)
        finally:
            bus.close()

    def _realtime(self, tap, bus) -> RunResult:
        rig = self._rig(bus, tap, time.sleep, start_after_s=REALTIME_WARMUP_S)
        loop = Loop.from_config(self.rc.loop, lockstep=False)
        max_cycles = self._max_cycles()

        self._signals(rig)
        rt = apply_realtime(self.rc.loop)
        for line in rt.messages:
            print(line, file=sys.stderr)
        try:
            bus.discard_pending()       # the start-up backlog: staler than any limit
            stats = self._loop(loop, rig.cycle, rig, max_cycles)
        finally:
            rt.restore()
        return self._result(rig, None, stats, max_cycles)

    def _max_cycles(self) -> int:
        """The loop's bound: the rig's time limit (max_sim_s, where the rig stops itself
        like an e-stop) plus the safe stop's own time limit and a second to spare."""
        return int(round((self.max_sim_s + self.rc.safe_stop.timeout_s + 1.0) / self.dt))

    def _loop(self, loop, cycle, rig, max_cycles) -> dict:
        """Run the loop with the progress display on its own thread (none in the cycle)."""
        if self.progress is not None:
            self.progress.start(rig, self)
        try:
            return loop.run(cycle, max_cycles=max_cycles)
        finally:
            if self.progress is not None:
                self.progress.stop()

    def _result(self, rig: RigCycle, sim, stats: dict, max_cycles: int) -> RunResult:
        cycles = stats.get("cycles", 0)
        if rig.finished:
            ok = rig.ok
            if ok:
                reason = "sequence completed, rig SAFE"
            elif rig.abort_reason:
                reason = f"sequence aborted: {rig.abort_reason}"
            elif rig.faults:
                reason = rig.faults[0]
            else:
                reason = f"run ended in {rig.decision.state.name}"
        else:
            ok = False
            reason = (f"not finished after {cycles * self.dt:g} s of rig time, not even "
                      f"its stop" if cycles >= max_cycles else "interrupted")
        failed = getattr(sim, "failed", None) if sim else None
        if failed:
            reason = f"{reason} (simulator: {failed})"
        return RunResult(ok=ok, reason=reason, log=None, sim_time=cycles * self.dt,
                         wall_time=0.0, cycles=cycles, faults=list(rig.faults),
                         timing=stats, truth=dict(sim.plant.truth) if sim and not failed else {},
                         rig=rig, sim=sim)


def _copy_info(src: CycleInfo, dst: CycleInfo, counters: dict) -> None:
    """The rig's view of the lockstep tick (its own cycle count and missed cycles)."""
    dst.cycle = counters["rig_cycles"]
    dst.t_ns, dst.t = src.t_ns, src.t
    dst.lateness_us = dst.stall_us
    dst.compute_us, dst.overrun, dst.overruns = src.compute_us, src.overrun, src.overruns
    dst.missed = counters["missed"]
