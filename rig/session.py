"""A run of the rig: the checked files, a hardware interface, the log, the loop.

Why here and not in the command: tests, `rig bench`, the fault suite and `rig replay`
build the same run without a terminal. The pieces each live in one place: the files
(rig/runfiles.py: everything checked before the first frame), the log and its
attachments (rig/log/runlog.py), Ctrl-C and SIGTERM (rig/signals.py), the cycle
(rig/cycle.py), the hardware interfaces (rig/hardware/), the lockstep scheduler
(rig/lockstep.py), fault injection (rig/faults/).

Two ways to run:
  lockstep (``--bus sim``): the simulated devices (rig/sim/node.py) live in this process
      on the lockstep bus; each tick the devices publish, the rig runs its cycle, the
      devices take the commands and the plant steps. Deterministic; ``fast`` unpaced.
  real time (any other bus): the rig alone on its real-time loop; the devices are on
      the bus (the hardware, or `rig sim` in another process).
Both give the rig the same hardware interface, the DBC devices over a bus
(rig.hardware.DbcHardware).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import gc
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from controllers.rig_controllers import RigControllers
from rig.can.bus import open_bus, parse_bus_spec
from rig.can.endpoint import Endpoint
from rig.cycle import REALTIME_WARMUP_S, RigCycle, RigUpdate
from rig.errors import UserError
from rig.faults.injector import FaultInjection, FaultyDevices, injector_for
from rig.hardware.dbc import DbcHardware
from rig.lockstep import LockstepScheduler
from rig.log.runlog import log_problem, open_run_log, refuse_existing_log, utc_now
from rig.loop import Loop
from rig.rt import apply_realtime
from rig.runfiles import load_run_files
from rig.safety.supervisor import Supervisor
from rig.sequence import SequenceRunner
from rig.signals import on_stop_signals
from rig.sim.node import SimNode

__all__ = ["Session", "RunResult", "default_log_path", "log_dir", "refuse_existing_log",
           "log_problem"]

LOG_DIR_ENV = "RIG_LOG_DIR"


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
    live: dict | None = None                      # the live view's summary (--live)


def log_dir(directory: str | Path | None = None) -> Path:
    """Where logs go without an explicit --log: ``directory`` (--log-dir), else the
    RIG_LOG_DIR environment variable, else ./logs of the current directory."""
    return Path(directory or os.environ.get(LOG_DIR_ENV) or "logs")


def default_log_path(name: str, directory: str | Path | None = None) -> Path:
    """LOGDIR/NAME-UTC.mcap; a second run of the same sequence within the same second gets
    NAME-UTC-2.mcap and so on (an earlier log is never overwritten)."""
    base = log_dir(directory)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    path = base / f"{name}-{stamp}.mcap"
    k = 2
    while path.exists():
        path = base / f"{name}-{stamp}-{k}.mcap"
        k += 1
    return path


class Session:
    """Everything a run needs, loaded and checked; ``run()`` executes it."""

    def __init__(self, sequence: str, *, bus: str = "sim", fast: bool = False,
                 log: str | Path | None = None, config: str | None = None,
                 gains: str | None = None, params: str | None = None,
                 inject: list[str] | tuple = (), no_log: bool = False, progress=None,
                 max_sim_s: float | None = None, log_dir: str | Path | None = None,
                 live=None):
        self.files = files = load_run_files(sequence, config=config, gains=gains,
                                            params=params)
        self.rc, self.params, self.gains, self.seq = files.rc, files.params, files.gains, files.seq
        self.spec = parse_bus_spec(bus)
        self.fast = fast
        self.dt = self.rc.loop.dt
        self.injector = injector_for(self.rc, inject)
        if self.injector is not None and not self.spec.is_sim:
            raise UserError("--inject works on the simulated rig only (--bus sim)")
        self.log_path = (None if no_log else Path(log) if log
                         else default_log_path(self.seq.name, log_dir))
        self.progress = progress
        self.max_sim_s = max_sim_s if max_sim_s is not None else 2.0 * self.seq.longest + 60.0
        self.live = live                  # the live view (rig.log.live.LiveOptions) or None

    # -- building ---------------------------------------------------------------------
    def _open_log(self, lockstep: bool):
        if self.log_path is None:
            return None
        return open_run_log(
            self.log_path, self.files, record="run", blocking=lockstep,
            avoid_cpu=self.rc.loop.cpu if not lockstep else -1,
            live=self.live,
            meta={"sequence": self.seq.name, "bus": self.spec.text,
                  "lockstep": str(lockstep), "fast": str(self.fast), "dt": repr(self.dt),
                  "started_utc": utc_now()})

    def _hardware(self, bus, stall=time.sleep):
        """The rig's hardware interface on ``bus``, with the run's faults around it."""
        hw = DbcHardware(self.rc.can, bus, self.dt, stall=stall)
        return FaultInjection(hw, self.injector) if self.injector is not None else hw

    def _rig(self, hw, tap, start_after_s: float = 0.0) -> RigCycle:
        upd = build_update(self.files, self.dt)
        return RigCycle(hardware=hw, update=upd, tap=tap, start_after_s=start_after_s,
                        time_limit_s=self.max_sim_s)

    # -- running ----------------------------------------------------------------------
    def run(self) -> RunResult:
        lockstep = self.spec.is_sim
        tap = self._open_log(lockstep)
        t_wall = time.perf_counter()
        self._signals = contextlib.ExitStack()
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
                self._signals.close()
        res.wall_time = time.perf_counter() - t_wall
        res.log = str(self.log_path) if self.log_path else None
        res.log_problem = log_problem(tap) if tap is not None else None
        res.live = (tap.summary or {}).get("live") if tap is not None else None
        return res

    def _estop_on_signals(self, rig: RigCycle) -> None:
        """Ctrl-C and SIGTERM run the safe stop (an e-stop request to the supervisor)."""
        self._signals.enter_context(on_stop_signals(lambda name: rig.request(estop=name)))

    def _run_lockstep(self, tap) -> RunResult:
        dt, can = self.dt, self.rc.can
        rig_bus = open_bus(self.spec, can, own_ids=Endpoint.rig(can, dt).tx_ids, dt=dt)
        sim_bus = open_bus(self.spec, can, own_ids=Endpoint.devices(can, dt).tx_ids, dt=dt)
        try:
            sched = LockstepScheduler(dt)
            rig = sched.rig = self._rig(self._hardware(rig_bus, stall=sched.stall), tap)
            r_g0 = float(self.seq.initial.get("r_g", 0.5))
            sim = SimNode(can, self.rc.sim, self.params, sim_bus, dt=dt, r_g0=r_g0, tap=tap,
                          log_frames=False)
            sched.devices = FaultyDevices(sim, self.injector) if self.injector else sim
            max_cycles = self._max_cycles()
            loop = Loop.from_config(self.rc.loop, lockstep=True, fast=self.fast)
            self._estop_on_signals(rig)
            # everything built so far (plant, compiled kernels, configs: ~10^5 objects) out
            # of the collector's sight for the run: a full collection walking it costs
            # 0.1-0.2 s of a lockstep run; what the cycles allocate is still collected
            gc.freeze()
            self._progress_start(rig)
            try:
                stats = loop.run(sched.tick, max_cycles=max_cycles)
            finally:
                self._progress_stop()
                gc.unfreeze()
            return self._result(rig, sim, stats, max_cycles)
        finally:
            rig_bus.close()
            sim_bus.close()

    def _run_realtime(self, tap) -> RunResult:
        can = self.rc.can
        bus = open_bus(self.spec, can, own_ids=Endpoint.rig(can, self.dt).tx_ids, dt=self.dt)
        if bus.preflight is not None:           # the interface as the kernel reports it
            print(bus.preflight.text(), file=sys.stderr)
        hw = self._hardware(bus)
        try:
            rig = self._rig(hw, tap, start_after_s=REALTIME_WARMUP_S)
            loop = Loop.from_config(self.rc.loop, lockstep=False)
            max_cycles = self._max_cycles()
            self._estop_on_signals(rig)
            # the progress display's thread first: it keeps this process's CPUs and
            # priority, the loop's pinning and SCHED_FIFO come after it
            self._progress_start(rig)
            rt = apply_realtime(self.rc.loop)
            for line in rt.messages:
                print(f"rig: warning: {line}", file=sys.stderr)
            try:
                hw.activate()
                stats = loop.run(rig.cycle, max_cycles=max_cycles)
            finally:
                rt.restore()
                self._progress_stop()
            return self._result(rig, None, stats, max_cycles)
        finally:
            hw.close()

    def _max_cycles(self) -> int:
        """The loop's bound: the rig's time limit (max_sim_s, where the rig stops itself
        like an e-stop) plus the safe stop's own time limit and a second to spare."""
        return int(round((self.max_sim_s + self.rc.safe_stop.timeout_s + 1.0) / self.dt))

    def _progress_start(self, rig) -> None:
        """The progress display on its own thread (none in the cycle)."""
        if self.progress is not None:
            self.progress.start(rig, self)

    def _progress_stop(self) -> None:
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


def build_update(files, dt: float, *, gains=None, params=None, sequence=None) -> RigUpdate:
    """The rig's update from its files: the controllers (``gains``, ``params`` override
    the files' for a replay with candidates), the supervisor, the sequence's executor (or
    ``sequence``, anything with SequenceRunner's update)."""
    rc = files.rc
    params = params if params is not None else files.params
    ctl = RigControllers(gains if gains is not None else files.gains, params, dt)
    db = rc.can.db
    frame_signals = {f.name: frozenset(f.keys) for f in db.received_by([db.controller])}
    sup = Supervisor(rc.limits, rc.watchdogs, rc.safe_stop, dt, frame_signals=frame_signals,
                     load_ratio=params.driveline.load_ratio, state_codes=db.rig_states,
                     amps=db.keys.amps)
    seq = sequence if sequence is not None else SequenceRunner(files.seq, dt)
    return RigUpdate(ctl, sup, seq)

