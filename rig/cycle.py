"""The rig's cycle: read -> update -> write, with the log tapping it.

Why one cycle: the rig on a real bus, the simulated rig in lockstep and the replay of a
log (rig/replay/controllers.py) run these lines and nothing else; only the hardware
interface differs (rig/hardware/: the DBC devices on a bus, the log player), so what
the simulated rig and the replay prove is what the real rig runs.

``RigUpdate.update`` is the computation of one cycle (estimates, supervisor, sequence,
controllers, limits): measurements and requests in, commands out, no I/O. ``RigCycle``
is ros2_control's controller manager for one rig: per loop step it reads the hardware,
updates, writes the commands, and hands every channel to the log. Nothing here sleeps,
opens files or formats text for the log: the loop driver (rig/loop.py) owns time, the
LogTap hands tuples to the writer process.
"""
from __future__ import annotations

from operator import itemgetter

from controllers.rig_controllers import INTERNAL_KEYS
from rig.errors import describe
from rig.log.schema import CAN_FIELDS, can_row
from rig.safety.safestop import SafeStop
from rig.safety.supervisor import State
from rig.sequence import SETPOINTS

__all__ = ["RigUpdate", "RigCycle", "ESTIMATE_KEYS", "REALTIME_WARMUP_S"]

ESTIMATE_KEYS = ("r_g", "nu", "F_s_est", "T_p_est", "T_s_est")
TIMING_FIELDS = (("cycle", "integer"), ("lateness_us", "number"), ("compute_us", "number"),
                 ("overruns", "integer"), ("missed", "integer"), ("stall_us", "number"))
EVENT_FIELDS = (("t", "number"), ("level", "string"), ("text", "string"))
BUS_EVENT_FIELDS = (("t", "number"), ("kind", "string"), ("class", "string"),
                    ("detail", "string"))
# s of IDLE cycles before the start request on a real-time loop: the first-cycle costs of
# a fresh process (allocation, caches) are paid before any device is enabled and any
# frame's age is judged (in lockstep the start is requested at once)
REALTIME_WARMUP_S = 0.5
_STATE_NAME = {st: st.name for st in State}     # (Enum.name is a property: looked up once)
_RUNNING = State.RUNNING


class RigUpdate:
    """One rig's computation per cycle: ``update(t, meas, ages, health, requests)`` ->
    the commands (the torques, the enables and the heartbeat's ``rig_state``).

    After each call: ``decision`` (the supervisor's), ``est_d`` (the estimates by name),
    ``setpoints`` and ``status`` (the sequence's), ``events`` [(level, text)] of this
    cycle in order (the sequence's, then the supervisor's), ``ctl_ran``."""

    def __init__(self, controllers, supervisor, sequence):
        self.ctl, self.sup, self.seq = controllers, supervisor, sequence
        self.est = controllers.est
        self.setpoints = dict(sequence.setpoints) if hasattr(sequence, "setpoints") else {}
        self.decision = None
        self.status = None
        self.est_d: dict = {}
        self.events: list = []
        self.t_run: float | None = None      # rig time when RUNNING began
        self.seq_done = False                # the sequence completed
        self.seq_abort: str | None = None    # why the sequence aborted, once it has
        self.ctl_error: str | None = None    # the controllers raised: a fault request
        self.ctl_exception: str | None = None   # what they raised, one line
        self.ctl_ran = False                 # the controllers have run at least once
        self._signals: dict = {}             # what the sequence's conditions read (reused)

    def update(self, t: float, meas: dict, ages: dict, health: dict, req: dict) -> dict:
        events = self.events = []

        # state: the shared estimates
        est = self.est.update(meas)
        F_s = est.F_s
        est_d = self.est_d = {"r_g": est.r_g, "nu": est.nu, "F_s_est": F_s, "F_s": F_s,
                              "T_p_est": est.T_p, "T_s_est": est.T_s}

        # safety
        req["done"] = self.seq_done
        req["abort"] = self.seq_abort
        if self.ctl_error:                   # (before a log loss: the cause comes first)
            req["fault"] = self.ctl_error
        d = self.sup.update(t, meas, est_d, ages, health, req)
        self.decision = d

        # sequence (its clock starts when the rig runs)
        if d.state == _RUNNING:
            if self.t_run is None:
                self.t_run = t
                self.ctl.reset(meas)
            signals = self._signals          # measurements and estimates by name
            signals.update(meas)
            signals.update(est_d)
            sp, seq_events, status = self.seq.update(t - self.t_run, signals)
            self.setpoints, self.status = sp, status
            for text in seq_events:
                events.append(("sequence", text))
            if status.done:
                self.seq_done = status.completed
                if status.abort_reason and not self.seq_abort:
                    self.seq_abort = status.abort_reason

        # controllers (the estimates of this meas are the ones above: estimated=True)
        sp = self.setpoints
        if d.passthrough:
            ctrl = self._controllers(meas, sp)
        elif d.override is not None and d.override.get("T_mp") is None and sp:
            hold = dict(sp)
            if d.r_g_hold is not None:
                hold["r_g"] = d.r_g_hold
            ctrl = self._controllers(meas, hold)
        else:
            ctrl = None

        # limits (soft clamp), enables, the stop profile
        cmd = self.sup.commands(d, ctrl, meas)
        cmd["rig_state"] = self.sup.rig_state()   # the heartbeat's content; its rate is the DBC's
        for ev in d.events:                       # after commands(): it adds clamp warnings
            events.append((ev.level, ev.text))
        return cmd

    def _controllers(self, meas: dict, sp: dict) -> dict | None:
        """The controllers' commands; when they raise (code control engineers edit), the
        last commands sent, held (a stop's ratio hold then keeps its last T_mp), and a
        fault request for the supervisor's next update."""
        if self.ctl_error is None:
            try:
                ctrl = self.ctl.step(meas, sp, estimated=True)
                self.ctl_ran = True
                return ctrl
            except Exception as exc:  # noqa: BLE001 - a fault and a stop, not a crash
                self.ctl_exception = describe(exc)
                self.ctl_error = f"controllers raised {self.ctl_exception}: last commands held"
        return dict(self.sup.last) if self.decision.passthrough else None

    def internal_values(self) -> tuple:
        """The controllers' internals (INTERNAL_KEYS order) after their last step, zeros
        before the first."""
        return self.ctl.internal_values() if self.ctl_ran else (0.0,) * len(INTERNAL_KEYS)


class RigCycle:
    """One rig, one hardware interface. Call ``cycle(info)`` once per loop step (a
    rig.loop.CycleInfo); it returns False when the run has finished (SAFE, or FAULT with
    its stop done). ``update`` is the RigUpdate this cycle runs. The log's channels take
    their fields from the hardware's signal keys (rig.can.dbc.SignalKeys: the DBC's)."""

    def __init__(self, *, hardware, update: RigUpdate, tap=None, start_after_s: float = 0.0,
                 time_limit_s: float | None = None):
        self.hw, self.upd = hardware, update
        self.sup = update.sup
        # the start request: at once in lockstep; in real time after REALTIME_WARMUP_S
        self.start_after_s = start_after_s
        self._start_sent = False
        # rig time after which an unfinished run is stopped like an e-stop (the loop is
        # given the safe stop's time beyond it: a run never just ends with torque on)
        self.time_limit_s = time_limit_s
        self.requests: dict = {"start": False}
        self.reading = hardware.reading
        self.meas: dict = hardware.reading.meas
        keys = hardware.keys
        self._command_keys, self._enable_keys = keys.commands, keys.enables
        self.commands: dict = {k: 0.0 for k in keys.commands}
        self.faults: list[str] = []
        self.events: list[tuple[float, str, str]] = []   # kept for the caller's summary
        self.finished = False
        self.ok = False
        self.internal_error: str | None = None   # the rig's own code raised (see cycle)
        self._emergency_stop: SafeStop | None = None
        self._get_sensors = itemgetter(*keys.sensors)
        self._get_status = itemgetter(*keys.status)
        self._get_est = itemgetter(*ESTIMATE_KEYS)
        self._get_cmd = itemgetter(*(keys.commands + keys.enables))
        self._get_sp = itemgetter(*SETPOINTS)
        self.tap = tap
        self._t_ns = 0
        if tap is not None:
            self._ch_rx = tap.channel("/can/rx", CAN_FIELDS)
            self._ch_tx = tap.channel("/can/tx", CAN_FIELDS)
            self._ch_sen = tap.channel("/rig/sensors", keys.sensors + ESTIMATE_KEYS
                                       + tuple((k, "integer") for k in keys.status))
            # setpoints and commands exactly (17 digits): replay compares them bit for bit
            self._ch_sp = tap.channel("/rig/setpoints", tuple(
                (s.name, "number" if s.numeric else "string") for s in SETPOINTS.values()),
                digits=17)
            self._ch_cmd = tap.channel("/rig/commands", keys.commands + tuple(
                (k, "boolean") for k in keys.enables) + (("state", "string"),), digits=17)
            self._ch_ctl = tap.channel("/rig/controllers", INTERNAL_KEYS)
            self._ch_tim = tap.channel("/rig/timing", TIMING_FIELDS)
            self._ch_ev = tap.channel("/rig/events", EVENT_FIELDS)
            self._ch_bus = tap.channel("/can/events", BUS_EVENT_FIELDS)

    # -- what the progress display and the summary read ------------------------------------
    @property
    def decision(self):
        return self.upd.decision

    @property
    def status(self):
        return self.upd.status

    @property
    def est(self):
        return self.upd.est

    @property
    def setpoints(self) -> dict:
        return self.upd.setpoints

    @property
    def abort_reason(self) -> str | None:
        return self.upd.seq_abort

    @property
    def internals(self) -> dict:
        """The controllers' internals (INTERNAL_KEYS) after their last step, zeros before."""
        return dict(zip(INTERNAL_KEYS, self.upd.internal_values()))

    # -- helpers ---------------------------------------------------------------------------
    def event(self, t: float, level: str, text: str) -> None:
        """An event at this cycle: logged at the cycle's log time like every channel."""
        self.events.append((t, level, text))
        if self.tap is not None:
            self._ch_ev.put(self._t_ns, (t, level, text))

    def request(self, **kw) -> None:
        """Operator requests from outside the cycle (signal handlers): stop, estop."""
        self.requests.update(kw)

    # -- the cycle -------------------------------------------------------------------------
    def cycle(self, info) -> bool:
        """One cycle. Nothing the rig's own code raises may end the loop with the devices
        left to their watchdogs (which drop clamping with the torque): a controller that
        raises is a fault the supervisor stops from (last commands held meanwhile); any
        other exception hands the rest of the run to ``_emergency``."""
        if self._emergency_stop is not None:
            return self._emergency(info)
        try:
            return self._cycle(info)
        except Exception as exc:  # noqa: BLE001 - a bug must not leave the belt unclamped
            self.internal_error = f"internal error in the rig's cycle: {describe(exc)}"
            self.faults.append(self.internal_error)
            try:
                self.event(info.t, "fault", f"fault: {self.internal_error}; emergency safe stop")
            except Exception:  # noqa: BLE001 - the log may be what broke
                pass
            self._emergency_stop = SafeStop.start(
                self.sup.scfg, info.t, "internal error", self.sup.last, True, None, False)
            return self._emergency(info)

    def _cycle(self, info) -> bool:
        t = info.t
        t_ns = self._t_ns = info.t_ns

        # read
        r = self.reading = self.hw.read(t)
        for level, text in r.events:
            self.event(t, level, text)
        if r.bus_events and self.tap is not None:
            put = self._ch_bus.put
            for kind, cls, detail in r.bus_events:
                put(t_ns, (t, kind, cls, detail))
        meas = self.meas = r.meas
        health = r.health
        health["overruns"] = info.overruns
        health["stall_s"] = info.stall_us * 1e-6
        req = self.requests
        if not self._start_sent and t >= self.start_after_s:
            req["start"] = self._start_sent = True
        lost = self.tap.lost() if self.tap is not None else None
        req["fault"] = lost
        if self.tap is not None and not req.get("estop"):   # a stop from the live view
            req["estop"] = self.tap.stop_requested()
        if self.time_limit_s is not None and t >= self.time_limit_s and not req.get("estop"):
            req["estop"] = f"rig time limit of {self.time_limit_s:g} s reached"

        # update
        upd = self.upd
        cmd = self.commands = upd.update(t, meas, r.ages, health, req)
        req["start"] = False
        d = upd.decision
        for level, text in upd.events:
            self.event(t, level, text)
            if level == "fault":
                self.faults.append(text)

        # write
        out = self.hw.write(cmd, info.cycle, t)

        # the log tap
        if self.tap is not None:
            self._log(t_ns, info, r.frames, out, meas, upd, cmd, d)
            self.tap.tick()

        if d.finished:
            self.finished, self.ok = True, d.ok and not upd.seq_abort
            self._last_word(t, t_ns, cmd)
            return False
        return True

    def _emergency(self, info) -> bool:
        """The rest of a run whose cycle raised: the safe stop alone (rig/safety/safestop.py,
        T_mp frozen, clamping held until the shafts carry no torque) on the frames as
        they come, without the supervisor, sequence or controllers; then the last word."""
        stop, t, hw = self._emergency_stop, info.t, self.hw
        try:
            meas = hw.read(t).meas
            fresh = hw.fresh("T_in", t)
            stop.step(t, info.dt_ns * 1e-9, meas["T_in"] if fresh else None,
                      meas["T_ds"] if fresh else None)
            for level, text in stop.events:
                self.event(t, level, text)
            stop.events = []
            cmd = stop.command()
            if cmd["T_mp"] is None:
                cmd["T_mp"] = 0.0
            on = not stop.done
            cmd.update(dict.fromkeys(self._enable_keys, on),
                       rig_state=self.sup.state_codes["FAULT"])
            self.commands = cmd
            self._log_tx(hw.write(cmd, info.cycle, t), info.t_ns)
            if self.tap is not None:
                self._ch_cmd.put(info.t_ns, self._get_cmd(cmd) + ("FAULT",))
                self.tap.tick()
            if not stop.done:
                return True
        except Exception as exc:  # noqa: BLE001 - nothing left to trust: disable and end
            self.faults.append(f"emergency stop failed: {describe(exc)}")
            cmd = dict(self.commands)
        self.finished, self.ok = True, False
        try:
            self._last_word(t, info.t_ns, cmd)
        except Exception:  # noqa: BLE001 - the devices' watchdogs are the last resort
            pass
        return False

    def _last_word(self, t: float, t_ns: int, cmd: dict) -> None:
        """The run is over: every command frame once more, now, torque zero and disabled
        (a 200 Hz inverter frame would otherwise wait for its slot that never comes)."""
        final = dict(cmd)
        for k in self._command_keys:
            final[k] = 0.0
        for k in self._enable_keys:
            final[k] = False
        self._log_tx(self.hw.write_now(final, t), t_ns)

    def _log_tx(self, out: list, t_ns: int) -> None:
        """Frames sent outside the cycle's own path (the last word, the emergency stop)
        on /can/tx at once."""
        if self.tap is not None:
            put = self._ch_tx.put
            for m in out:
                put(t_ns, can_row(m))

    def _log(self, t_ns, info, frames, out, meas, upd, cmd, d) -> None:
        app = self._ch_rx.append                  # (every channel's append is the tap's)
        cid = self._ch_rx.id
        for m in frames:
            app((cid, t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc,
                             m.data)))
        cid = self._ch_tx.id
        for m in out:
            app((cid, t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc,
                             m.data)))
        app((self._ch_sen.id, t_ns, self._get_sensors(meas) + self._get_est(upd.est_d)
             + self._get_status(meas)))
        sp = upd.setpoints
        if sp:
            app((self._ch_sp.id, t_ns, self._get_sp(sp)))
        app((self._ch_cmd.id, t_ns, self._get_cmd(cmd) + (_STATE_NAME[d.state],)))
        if d.passthrough or (d.override is not None and d.override.get("T_mp") is None):
            app((self._ch_ctl.id, t_ns, upd.internal_values()))
        app((self._ch_tim.id, t_ns, (info.cycle, info.lateness_us, info.compute_us,
                                     info.overruns, info.missed, info.stall_us)))
