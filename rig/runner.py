"""The rig's cycle: frames in, decode, estimate, safety, sequence, controllers, limits,
encode, frames out; the logger taps it through a queue.

Why one function in one direction: every run, on the hardware or the simulated rig, goes
through the same few lines, so what the simulated rig proved is what the real one runs.
Nothing here sleeps, allocates files or formats text for the log: the loop driver
(rig/loop.py) owns time, the LogTap hands tuples to the writer process.
"""
from __future__ import annotations

import math
import time
from operator import itemgetter

from controllers.rig_controllers import INTERNAL_KEYS
from rig.can.dbc import RIG_STATES
from rig.errors import describe
from rig.log.schema import CAN_FIELDS, can_row
from rig.safety.safestop import SafeStop
from rig.safety.supervisor import State
from rig.sequence import SETPOINTS

SENSOR_KEYS = ("theta_mp", "omega_mp", "T_mp_act", "theta_ms", "omega_ms", "T_ms_act",
               "omega_p", "omega_s", "theta_d", "omega_d", "T_d_act", "theta_l", "omega_l",
               "T_l_act", "T_in", "T_ds", "T_lm")
STATUS_KEYS = ("mp_status", "ms_status", "d_status", "l_status")
ESTIMATE_KEYS = ("r_g", "nu", "F_s_est", "T_p_est", "T_s_est")
COMMAND_KEYS = ("T_mp", "T_ms", "T_d", "T_l")
ENABLE_KEYS = ("en_mp", "en_ms", "en_d", "en_l")
TIMING_FIELDS = (("cycle", "integer"), ("lateness_us", "number"), ("compute_us", "number"),
                 ("overruns", "integer"), ("missed", "integer"), ("stall_us", "number"))
EVENT_FIELDS = (("t", "number"), ("level", "string"), ("text", "string"))
_STATE_NAME = {st: st.name for st in State}     # (Enum.name is a property: looked up once)
_RUNNING = State.RUNNING


class RigCycle:
    """One rig, one bus. Call ``cycle(info)`` once per loop step; it returns False when
    the run has finished (SAFE or FAULT with its stop done)."""

    def __init__(self, *, bus, endpoint, controllers, supervisor, sequence, tap=None,
                 injector=None, stall=time.sleep, start_after_s: float = 0.0,
                 time_limit_s: float | None = None):
        self.bus, self.ep, self.ctl, self.sup, self.seq = (bus, endpoint, controllers,
                                                           supervisor, sequence)
        self.est = controllers.est
        self.injector = injector
        self._stall = stall
        # the start request: at once in lockstep; in real time after some IDLE cycles, so
        # the first-cycle costs of a fresh process (allocation, caches) are paid before
        # any device is enabled and any frame's age is judged
        self.start_after_s = start_after_s
        self._start_sent = False
        # rig time after which an unfinished run is stopped like an e-stop (the loop is
        # given the safe stop's time beyond it: a run never just ends with torque on)
        self.time_limit_s = time_limit_s
        self.requests: dict = {"start": False}
        self.meas = endpoint.values
        self.setpoints = dict(sequence.setpoints) if hasattr(sequence, "setpoints") else {}
        self.commands: dict = {k: 0.0 for k in COMMAND_KEYS}
        self._ctl_ran = False                # the controllers have run at least once
        self._signals: dict = {}             # what the sequence's conditions read (reused)
        self.decision = None
        self.status = None
        self.t_run: float | None = None      # rig time when RUNNING began
        self.faults: list[str] = []
        self.events: list[tuple[float, str, str]] = []   # kept for the caller's summary
        self.finished = False
        self.ok = False
        self.abort_reason: str | None = None
        self.internal_error: str | None = None   # the rig's own code raised (see cycle)
        self._ctl_error: str | None = None       # the controllers raised: a fault request
        self._emergency_stop: SafeStop | None = None
        # frames whose age the watchdogs judge (an e-stop frame is sent only when pressed)
        self._rx_limits = tuple((n, endpoint.limit(n)) for n in endpoint.rx_frames
                                if endpoint.limit(n) > 0)
        self._rejected = dict.fromkeys(("length", "checksum", "counter", "decode"), 0)
        self._health = {"rejected": self._rejected, "unknown_ids": 0, "bus_errors": 0,
                        "bus_off": False, "overruns": 0, "stall_s": 0.0}
        self._get_sensors = itemgetter(*SENSOR_KEYS)
        self._get_status = itemgetter(*STATUS_KEYS)
        self._get_est = itemgetter(*ESTIMATE_KEYS)
        self._get_cmd = itemgetter(*(COMMAND_KEYS + ENABLE_KEYS))
        self._seq_done = False
        self._seq_abort = None
        self._bus_off = False
        self._get_sp = itemgetter(*SETPOINTS)
        self.tap = tap
        self._t_ns = 0
        if tap is not None:
            self._ch_rx = tap.channel("/can/rx", CAN_FIELDS)
            self._ch_tx = tap.channel("/can/tx", CAN_FIELDS)
            self._ch_sen = tap.channel("/rig/sensors", SENSOR_KEYS + ESTIMATE_KEYS
                                       + tuple((k, "integer") for k in STATUS_KEYS))
            # setpoints and commands exactly (17 digits): replay compares them bit for bit
            self._ch_sp = tap.channel("/rig/setpoints", tuple(
                (s.name, "number" if s.numeric else "string") for s in SETPOINTS.values()),
                digits=17)
            self._ch_cmd = tap.channel("/rig/commands", COMMAND_KEYS + tuple(
                (k, "boolean") for k in ENABLE_KEYS) + (("state", "string"),), digits=17)
            self._ch_ctl = tap.channel("/rig/controllers", INTERNAL_KEYS)
            self._ch_tim = tap.channel("/rig/timing", TIMING_FIELDS)
            self._ch_ev = tap.channel("/rig/events", EVENT_FIELDS)

    # -- helpers ---------------------------------------------------------------------------
    def event(self, t: float, level: str, text: str) -> None:
        """An event at this cycle: logged at the cycle's log time like every channel."""
        self.events.append((t, level, text))
        if self.tap is not None:
            self._ch_ev.put(self._t_ns, (t, level, text))

    def request(self, **kw) -> None:
        """Operator requests from outside the cycle (signal handlers): stop, estop."""
        self.requests.update(kw)

    @property
    def internals(self) -> dict:
        """The controllers' internals (INTERNAL_KEYS) after their last step, zeros before."""
        if not self._ctl_ran:
            return dict.fromkeys(INTERNAL_KEYS, 0.0)
        return dict(zip(INTERNAL_KEYS, self.ctl.internal_values()))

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
        inj = self.injector
        if inj is not None:
            stall = inj.loop_stall(t)
            if stall > 0:
                self._stall(stall)      # the loop driver sees the stall next cycle
            for text in inj.events(t):
                self.event(t, "inject", text)
            self._bus_off = inj.bus_actions(t)["bus_off"]

        # frames in, decode
        frames = self.bus.recv_all()
        if self._bus_off:
            frames = []
        ep = self.ep
        ep.ingest(frames, t)
        meas = self.meas

        # state: the shared estimates
        est = self.est.update(meas)
        F_s = est.F_s
        est_d = {"r_g": est.r_g, "nu": est.nu, "F_s_est": F_s, "F_s": F_s,
                 "T_p_est": est.T_p, "T_s_est": est.T_s}

        # safety
        rx_time = ep.rx_time
        ages = {name: (t - rx_time[name], lim) for name, lim in self._rx_limits}
        stats, bc, health, rej = ep.stats, self.bus.counts, self._health, self._rejected
        rej["length"], rej["checksum"], rej["counter"], rej["decode"] = (
            stats["length"], stats["checksum"], stats["counter"], stats["decode"])
        health["unknown_ids"] = stats["unknown_id"]
        health["bus_errors"] = bc["rx_errors"] + bc["tx_errors"] + bc["error_frames"]
        health["bus_off"] = self._bus_off or bc["bus_off"] > 0
        health["overruns"] = info.overruns
        health["stall_s"] = info.stall_us * 1e-6
        req = self.requests
        if not self._start_sent and t >= self.start_after_s:
            req["start"] = self._start_sent = True
        req["done"] = self._seq_done
        req["abort"] = self._seq_abort
        req["fault"] = self._ctl_error or (self.tap.lost() if self.tap is not None else None)
        if self.tap is not None and not req.get("estop"):   # live view's stop (issue 15)
            req["estop"] = self.tap.stop_requested()
        if self.time_limit_s is not None and t >= self.time_limit_s and not req.get("estop"):
            req["estop"] = f"rig time limit of {self.time_limit_s:g} s reached"
        d = self.sup.update(t, meas, est_d, ages, health, req)
        req["start"] = False
        self.decision = d

        # sequence (its clock starts when the rig runs)
        state = d.state
        if state == _RUNNING:
            if self.t_run is None:
                self.t_run = t
                self.ctl.reset(meas)
            signals = self._signals          # measurements and estimates by name
            signals.update(meas)
            signals.update(est_d)
            sp, seq_events, status = self.seq.update(t - self.t_run, signals)
            self.setpoints, self.status = sp, status
            for text in seq_events:
                self.event(t, "sequence", text)
            if status.done:
                self._seq_done = status.completed
                if status.abort_reason and not self._seq_abort:
                    self._seq_abort = self.abort_reason = status.abort_reason

        # controllers
        # (the estimates of this meas are the ones above: estimated=True)
        sp = self.setpoints
        if d.passthrough:
            ctrl = self._controllers(t, meas, sp)
        elif d.override is not None and d.override.get("T_mp") is None and sp:
            hold = dict(sp)
            if d.r_g_hold is not None:
                hold["r_g"] = d.r_g_hold
            ctrl = self._controllers(t, meas, hold)
        else:
            ctrl = None

        # limits (soft clamp), enables, the stop profile
        cmd = self.sup.commands(d, ctrl, meas)
        cmd["rig_state"] = self.sup.rig_state()   # the heartbeat's content; its rate is the DBC's
        self.commands = cmd
        if d.events:                              # after commands(): it adds clamp warnings
            for ev in d.events:
                self.event(t, ev.level, ev.text)
                if ev.level == "fault":
                    self.faults.append(ev.text)

        # encode, frames out
        out = ep.encode(cmd, cycle=info.cycle, now=t)
        if inj is not None:
            out = inj.apply_tx(out, t)
        if not self._bus_off:
            self.bus.send_all(out)

        # the log tap
        if self.tap is not None:
            self._log(t, t_ns, info, frames, out, meas, est_d, sp, cmd, d)
            self.tap.tick()

        if d.finished:
            self.finished, self.ok = True, d.ok and not self._seq_abort
            self._last_word(t, t_ns, cmd)
            return False
        return True

    def _controllers(self, t: float, meas: dict, sp: dict) -> dict | None:
        """The controllers' commands; when they raise (code control engineers edit), the
        last commands sent, held (a stop's ratio hold then keeps its last T_mp), and a
        fault request for the supervisor's next update."""
        if self._ctl_error is None:
            try:
                ctrl = self.ctl.step(meas, sp, estimated=True)
                self._ctl_ran = True
                return ctrl
            except Exception as exc:  # noqa: BLE001 - a fault and a stop, not a crash
                self._ctl_error = f"controllers raised {describe(exc)}: last commands held"
        return dict(self.sup.last) if self.decision.passthrough else None

    def _emergency(self, info) -> bool:
        """The rest of a run whose cycle raised: the safe stop alone (rig/safety/safestop.py,
        T_mp frozen, clamping held until the shafts carry no torque) on the frames as
        they come, without the supervisor, sequence or controllers; then the last word."""
        stop, t, ep = self._emergency_stop, info.t, self.ep
        try:
            ep.ingest(self.bus.recv_all(), t)
            fresh = ep.config.db.signal_frame["T_in"] not in ep.stale(t)
            meas = self.meas
            stop.step(t, ep.dt, meas["T_in"] if fresh else None, meas["T_ds"] if fresh else None)
            for level, text in stop.events:
                self.event(t, level, text)
            stop.events = []
            cmd = stop.command()
            if cmd["T_mp"] is None:
                cmd["T_mp"] = 0.0
            on = not stop.done
            cmd.update(en_mp=on, en_ms=on, en_d=on, en_l=on, rig_state=RIG_STATES["FAULT"])
            self.commands = cmd
            self._send_logged(ep.encode(cmd, cycle=info.cycle, now=t), t, info.t_ns)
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
        for k in COMMAND_KEYS:
            final[k] = 0.0
        for k in ENABLE_KEYS:
            final[k] = False
        self._send_logged(self.ep.encode_now(final, now=t), t, t_ns)

    def _send_logged(self, out: list, t: float, t_ns: int) -> None:
        """Frames sent outside the cycle's own path (the last word, the emergency stop):
        through the fault injector and the bus, and on /can/tx at once."""
        if self.injector is not None:
            out = self.injector.apply_tx(out, t)
        if not self._bus_off:
            self.bus.send_all(out)
        if self.tap is not None:
            put = self._ch_tx.put
            for m in out:
                put(t_ns, can_row(m))

    def _log(self, t, t_ns, info, frames, out, meas, est_d, sp, cmd, d) -> None:
        app = self._ch_rx.append                  # (every channel's append is the tap's)
        cid = self._ch_rx.id
        for m in frames:
            app((cid, t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc,
                             m.data)))
        cid = self._ch_tx.id
        for m in out:
            app((cid, t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc,
                             m.data)))
        app((self._ch_sen.id, t_ns, self._get_sensors(meas) + self._get_est(est_d)
             + self._get_status(meas)))
        if sp:
            app((self._ch_sp.id, t_ns, self._get_sp(sp)))
        app((self._ch_cmd.id, t_ns, self._get_cmd(cmd) + (_STATE_NAME[d.state],)))
        if d.passthrough or ctrl_ran(d):
            app((self._ch_ctl.id, t_ns, self.ctl.internal_values() if self._ctl_ran
                 else (0.0,) * len(INTERNAL_KEYS)))
        app((self._ch_tim.id, t_ns, (info.cycle, info.lateness_us, info.compute_us,
                                     info.overruns, info.missed, info.stall_us)))


def ctrl_ran(d) -> bool:
    return d.override is not None and d.override.get("T_mp") is None


def finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
