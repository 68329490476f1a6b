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

from controllers.rig_controllers import INTERNAL_KEYS
from rig.log.schema import CAN_FIELDS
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


class RigCycle:
    """One rig, one bus. Call ``cycle(info)`` once per loop step; it returns False when
    the run has finished (SAFE or FAULT with its stop done)."""

    def __init__(self, *, bus, endpoint, controllers, supervisor, sequence, tap=None,
                 injector=None, stall=time.sleep):
        self.bus, self.ep, self.ctl, self.sup, self.seq = (bus, endpoint, controllers,
                                                           supervisor, sequence)
        self.est = controllers.est
        self.injector = injector
        self._stall = stall
        self.requests: dict = {"start": True}
        self.meas = endpoint.values
        self.setpoints = dict(sequence.setpoints) if hasattr(sequence, "setpoints") else {}
        self.commands: dict = {k: 0.0 for k in COMMAND_KEYS}
        self.internals: dict = dict.fromkeys(INTERNAL_KEYS, 0.0)
        self.decision = None
        self.status = None
        self.t_run: float | None = None      # rig time when RUNNING began
        self.faults: list[str] = []
        self.events: list[tuple[float, str, str]] = []   # kept for the caller's summary
        self.finished = False
        self.ok = False
        self.abort_reason: str | None = None
        self._rx_names = tuple(n for n in endpoint.rx_frames if endpoint.limit(n) > 0)
        self._seq_done = False
        self._seq_abort = None
        self._bus_off = False
        self._sp_keys = tuple(SETPOINTS)
        self.tap = tap
        if tap is not None:
            self._ch_rx = tap.channel("/can/rx", CAN_FIELDS)
            self._ch_tx = tap.channel("/can/tx", CAN_FIELDS)
            self._ch_sen = tap.channel("/rig/sensors", SENSOR_KEYS + ESTIMATE_KEYS
                                       + tuple((k, "integer") for k in STATUS_KEYS))
            self._ch_sp = tap.channel("/rig/setpoints", tuple(
                (s.name, "number" if s.numeric else "string") for s in SETPOINTS.values()))
            self._ch_cmd = tap.channel("/rig/commands", COMMAND_KEYS + tuple(
                (k, "boolean") for k in ENABLE_KEYS) + (("state", "string"),))
            self._ch_ctl = tap.channel("/rig/controllers", INTERNAL_KEYS)
            self._ch_tim = tap.channel("/rig/timing", TIMING_FIELDS)
            self._ch_ev = tap.channel("/rig/events", EVENT_FIELDS)

    # -- helpers ---------------------------------------------------------------------------
    def event(self, t: float, level: str, text: str) -> None:
        self.events.append((t, level, text))
        if self.tap is not None:
            self._ch_ev.put(round(t * 1e9), (t, level, text))

    def request(self, **kw) -> None:
        """Operator requests from outside the cycle (signal handlers): stop, estop."""
        self.requests.update(kw)

    # -- the cycle -------------------------------------------------------------------------
    def cycle(self, info) -> bool:
        t = info.t
        t_ns = info.t_ns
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
        est_d = {"r_g": est.r_g, "nu": est.nu, "F_s_est": est.F_s, "F_s": est.F_s,
                 "T_p_est": est.T_p, "T_s_est": est.T_s}

        # safety
        ages = {name: (t - ep.rx_time[name], ep.limit(name)) for name in self._rx_names}
        stats = ep.stats
        health = {"rejected": {r: stats[r] for r in ("length", "checksum", "counter", "decode")},
                  "unknown_ids": stats["unknown_id"],
                  "bus_errors": self.bus.counts["rx_errors"] + self.bus.counts["tx_errors"]
                  + self.bus.counts["error_frames"],
                  "bus_off": self._bus_off or self.bus.counts["bus_off"] > 0,
                  "overruns": info.overruns, "stall_s": info.stall_us * 1e-6}
        req = self.requests
        req["done"] = self._seq_done
        req["abort"] = self._seq_abort
        d = self.sup.update(t, meas, est_d, ages, health, req)
        req["start"] = False
        self.decision = d
        for ev in d.events:
            self.event(t, ev.level, ev.text)
            if ev.level == "fault":
                self.faults.append(ev.text)

        # sequence (its clock starts when the rig runs)
        state = d.state
        if state == State.RUNNING:
            if self.t_run is None:
                self.t_run = t
                self.ctl.reset(meas)
            signals = dict(meas)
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
        sp = self.setpoints
        if d.passthrough:
            ctrl, self.internals = self.ctl.update(meas, sp)
        elif d.override is not None and d.override.get("T_mp") is None and sp:
            hold = dict(sp)
            if d.r_g_hold is not None:
                hold["r_g"] = d.r_g_hold
            ctrl, self.internals = self.ctl.update(meas, hold)
        else:
            ctrl = None

        # limits (soft clamp), enables, the stop profile
        cmd = self.sup.commands(d, ctrl, meas)
        cmd["rig_state"] = self.sup.rig_state()   # the heartbeat's content; its rate is the DBC's
        self.commands = cmd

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
            return False
        return True

    def _log(self, t, t_ns, info, frames, out, meas, est_d, sp, cmd, d) -> None:
        put = self._ch_rx.put
        for m in frames:
            put(t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc, m.data))
        put = self._ch_tx.put
        for m in out:
            put(t_ns, (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc, m.data))
        self._ch_sen.put(t_ns, tuple(meas[k] for k in SENSOR_KEYS)
                         + tuple(est_d[k] for k in ESTIMATE_KEYS)
                         + tuple(meas[k] for k in STATUS_KEYS))
        if sp:
            self._ch_sp.put(t_ns, tuple(sp[k] for k in self._sp_keys))
        self._ch_cmd.put(t_ns, tuple(cmd[k] for k in COMMAND_KEYS)
                         + tuple(cmd[k] for k in ENABLE_KEYS) + (d.state.name,))
        if d.passthrough or ctrl_ran(d):
            self._ch_ctl.put(t_ns, tuple(self.internals[k] for k in INTERNAL_KEYS))
        self._ch_tim.put(t_ns, (info.cycle, info.lateness_us, info.compute_us, info.overruns,
                                info.missed, info.stall_us))


def ctrl_ran(d) -> bool:
    return d.override is not None and d.override.get("T_mp") is None


def finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
