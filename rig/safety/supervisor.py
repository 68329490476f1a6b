"""The rig's one state machine: IDLE, ARMED, RUNNING, STOPPING, SAFE, and FAULT from any
state. Every transition is an event with its reason; every fault ends in the safe stop.

Pure and deterministic (no clock, no I/O): the integrator calls, once per cycle,

    d = sup.update(t, meas, est, ages, health, requests)      # after decode + estimate
    # run the controllers if d.passthrough; while stopping, run the ratio controller with
    # setpoint r_g = d.r_g_hold (shift_rate 0) if d.override["T_mp"] is None
    cmd = sup.commands(d, ctrl_cmd, meas)                     # the dict to encode and send
    publish d.events on /rig/events; the heartbeat carries sup.rig_state() at its DBC rate

``requests``: start, stop, reset [bool]; estop [reason text or bool: Ctrl-C, SIGTERM];
abort [the sequence's abort reason or None]; done [bool: the sequence finished]; fault
[text: the rig's own code failed, e.g. a controller raised].
An e-stop frame arrives as meas["estop"]. ``cmd`` carries T_mp, T_ms, T_d, T_l [N m] and
en_mp, en_ms, en_d, en_l; it is always clamped to the soft limits.

States: IDLE (amplifiers off, waiting for start) -> ARMED (devices answering, amplifiers
enabled, zero torque) -> RUNNING (controllers' commands pass, clamped) -> STOPPING (stop
or sequence done: the safe stop) -> SAFE. Any fault (hard limit, watchdog, e-stop,
sequence abort) -> FAULT, where the safe stop runs to its end (then amplifiers off).
``Decision.finished`` tells the integrator the run is over; ``Decision.ok`` if it ended
in SAFE (exit 0) rather than FAULT (exit non-zero).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from rig.can.dbc import load_dbc
from rig.safety.limits import Limits
from rig.safety.safestop import SafeStop
from rig.safety.settings import SafeStopConfig, WatchdogConfig
from rig.safety.watchdogs import Watchdogs, frame_signals, status_value

WARN_REARM_S = 1.0  # s: a warning condition absent this long ends its episode
_ZERO = {"T_mp": 0.0, "T_ms": 0.0, "T_d": 0.0, "T_l": 0.0}
_isfinite = math.isfinite
_INF = math.inf


class State(enum.IntEnum):
    """Rig states (the heartbeat carries rig_state(): the DBC's state codes)."""
    IDLE = 0
    ARMED = 1
    RUNNING = 2
    STOPPING = 3
    SAFE = 4
    FAULT = 5


_LIVE = frozenset((State.ARMED, State.RUNNING, State.STOPPING))  # amplifiers (being) enabled


@dataclass(frozen=True)
class Event:
    """One line for /rig/events: time [s], level (info | warning | fault), text."""
    t: float
    level: str
    text: str

    def __str__(self) -> str:
        return self.text


@dataclass
class Decision:
    state: State
    en_mp: bool = False
    en_ms: bool = False
    en_d: bool = False
    en_l: bool = False
    passthrough: bool = False          # the controllers' commands pass (clamped)
    override: dict | None = None       # STOPPING/FAULT: T_mp (None: ratio ctrl), T_ms, T_d, T_l
    r_g_hold: float | None = None      # ratio setpoint while stopping
    phase: str = ""                    # safe stop phase: ramp, hold, release, done
    events: list[Event] = field(default_factory=list)
    finished: bool = False             # SAFE, or FAULT with its stop done
    ok: bool = False                   # finished in SAFE

    @property
    def enables(self) -> dict[str, bool]:
        return {"en_mp": self.en_mp, "en_ms": self.en_ms, "en_d": self.en_d, "en_l": self.en_l}


class _Episodes:
    """Once-per-episode warnings: a key warns when it appears, again only after it has
    been absent for WARN_REARM_S."""

    def __init__(self):
        self.last_seen: dict[str, float] = {}

    def seen(self, key: str, t: float) -> bool:
        new = key not in self.last_seen or t - self.last_seen[key] > WARN_REARM_S
        self.last_seen[key] = t
        return new


class Supervisor:
    def __init__(self, limits: Limits, watchdog_cfg: WatchdogConfig,
                 safe_stop_cfg: SafeStopConfig, dt: float,
                 frame_signals: dict | None = None, load_ratio: float | None = None,
                 status_bits: dict | None = None, state_codes: dict | None = None,
                 amps: tuple | None = None):
        """dt [s]: the loop step. frame_signals {frame: measurement keys} tells which
        signals a stale frame takes away (rig/can's DBC view). load_ratio (omega_l per
        omega_s, plant gears) adds the omega_s plausibility check; omega_p is always
        checked against omega_d (the drive motor turns the input shaft). state_codes:
        the heartbeat's state codes, amps: the drives (default: configs/empact.dbc's)."""
        self.limits, self.wcfg, self.scfg, self.dt = limits, watchdog_cfg, safe_stop_cfg, dt
        plaus = [("omega_p", "omega_d", 1.0)]
        if load_ratio:
            plaus.append(("omega_s", "omega_l", float(load_ratio)))
        self.watchdogs = Watchdogs(watchdog_cfg, limits, frame_signals, plaus, status_bits, amps)
        self.amps = self.watchdogs.amps
        self.state_codes = dict(state_codes) if state_codes is not None else load_dbc().rig_states
        # what the watchdogs are told is enabled (read only, shared by every cycle)
        self._enabled_all = dict.fromkeys(self.amps, True)
        self._enabled_none = dict.fromkeys(self.amps, False)
        self.state = State.IDLE
        self.stop: SafeStop | None = None
        self.last: dict = dict(_ZERO)
        self.faults: list[str] = []          # every fault text of this run, in order
        self._fault_keys: set[str] = set()
        self._episodes = _Episodes()
        self._events: list[Event] = []
        self._t: float | None = None
        self._t_state = 0.0
        self._start_pending: float | None = None
        self._decision: Decision | None = None
        self._not_finite: set[str] = set()   # command keys a controller gave as NaN/inf

    @classmethod
    def from_config(cls, root, dt: float, db=None, load_ratio: float | None = None) -> "Supervisor":
        """From the whole rig.yaml Section (limits, watchdogs, safe_stop) and the DBC
        (rig.can.dbc.Database; default configs/empact.dbc) for the frame -> signals map."""
        db = db or load_dbc()
        return cls(Limits.from_section(root.section("limits")),
                   WatchdogConfig.from_section(root.section("watchdogs")),
                   SafeStopConfig.from_section(root.section("safe_stop")), dt,
                   frame_signals=frame_signals(db), load_ratio=load_ratio,
                   state_codes=db.rig_states, amps=db.keys.amps)

    # -- events and transitions --------------------------------------------------------
    def _emit(self, level: str, text: str) -> None:
        self._events.append(Event(self._t, level, text))

    def _goto(self, state: State, reason: str) -> None:
        if state != self.state:
            self._emit("fault" if state == State.FAULT else "info",
                       f"{self.state.name} -> {state.name}: {reason}")
            self.state, self._t_state = state, self._t

    def _fault(self, key: str, text: str, meas: dict, est: dict) -> None:
        """A fault: logged once per key; starts (or continues) the safe stop in FAULT."""
        if key in self._fault_keys:
            return
        self._fault_keys.add(key)
        self.faults.append(text)
        if self.state == State.FAULT:
            self._emit("fault", f"fault: {text}")
            return
        self._goto(State.FAULT, f"fault: {text}")
        if self.stop is None and self.state_was_live:
            self._begin_stop(text, meas, est)

    def _begin_stop(self, reason: str, meas: dict, est: dict) -> None:
        thr = self.scfg.shaft_torque_zero_Nm
        T_in, T_ds = self._shaft_torques(meas)
        torque_flows = (T_in is None or abs(T_in) > thr or abs(T_ds) > thr
                        or abs(self.last["T_d"]) > 0 or abs(self.last["T_l"]) > 0)
        r_g = est.get("r_g")
        if r_g is not None and not _isfinite(r_g):
            r_g = None                      # no ratio to hold: T_mp is frozen instead
        self.stop = SafeStop.start(self.scfg, self._t, reason, self.last, torque_flows,
                                   r_g, self._ratio_feedback(meas))
        self._take_stop_events()

    def _shaft_torques(self, meas: dict) -> tuple:
        """(T_in, T_ds) when both are fresh numbers, else (None, None): the torque is
        unknown (a NaN compares as 'not over the threshold', i.e. as no torque)."""
        if self.watchdogs.signal_ok(meas, "T_in", "T_ds"):
            T_in, T_ds = meas["T_in"], meas["T_ds"]
            if -_INF < T_in < _INF and -_INF < T_ds < _INF:
                return T_in, T_ds
        return None, None

    def _ratio_feedback(self, meas: dict) -> bool:
        return self.watchdogs.signal_ok(meas, "theta_mp") and not self.watchdogs.amp_down(meas, "mp")

    def _take_stop_events(self) -> None:
        events, self.stop.events = self.stop.events, []
        for level, text in events:
            self._emit(level, text)
            if level == "fault":
                self.faults.append(text.removeprefix("fault: "))
                if self.state != State.FAULT:
                    self._goto(State.FAULT, text)

    @property
    def state_was_live(self) -> bool:
        """Amplifiers were (being) enabled: a stop profile is needed."""
        return self._live

    # -- the cycle -----------------------------------------------------------------------
    def update(self, t: float, meas: dict, est: dict, ages: dict, health: dict,
               requests: dict) -> Decision:
        """One cycle: judge the inputs, move the state machine, return the Decision."""
        span = self.dt if self._t is None else max(self.dt, t - self._t)
        self._t = t
        self._events = []
        meas = meas if meas is not None else {}     # (None: nothing measured, not a crash)
        ages = ages if ages is not None else {}
        health = health if health is not None else {}
        est = est or {}
        req = requests or {}
        self._live = self.state in _LIVE or (
            self.state == State.FAULT and self.stop is not None and not self.stop.done)
        s0 = self.state

        # operator reset and start
        if req.get("reset") and self.state in (State.FAULT, State.SAFE):
            if self.stop is not None and not self.stop.done:
                self._emit("warning", "reset refused: safe stop in progress")
            else:
                self._goto(State.IDLE, "reset by the operator")
                self._reset_run()
        if req.get("start"):
            if self.state in (State.IDLE, State.SAFE):
                if self.state == State.SAFE:
                    self._goto(State.IDLE, "new run requested")
                    self._reset_run()
                if self._start_pending is None:
                    self._start_pending = t
            elif self.state == State.FAULT:
                self._emit("warning", "start refused: in FAULT (reset first)")

        # watchdogs and limits
        findings = self.watchdogs.check(t, meas, ages, health, self.last, self._enabled(),
                                        self._live)
        for f in findings:
            if f.level == "fault":
                self._fault(f.key, f.text, meas, est)
            elif self._episodes.seen(f.key, t):
                self._emit("warning", f"warning: {f.text}")
        if self._live:
            for e in self.limits.exceeded(meas, est):
                if e.kind == "hard":
                    self._fault(f"limit:{e.name}", e.text(), meas, est)
                elif self._episodes.seen(f"soft:{e.name}", t):
                    self._emit("warning", f"warning: {e.text()}")

        # a controller output that was not a number (held at its last value by commands)
        if self._not_finite:
            keys = ", ".join(sorted(self._not_finite))
            self._not_finite = set()
            if self._live:
                self._fault("not_finite", f"controller command {keys} not finite: last value held",
                            meas, est)

        # e-stops and the sequence
        if meas.get("estop"):
            self._fault("estop_frame", "e-stop frame received on the bus", meas, est)
        if req.get("estop"):
            why = req["estop"] if isinstance(req["estop"], str) else "operator"
            self._fault("estop", f"e-stop requested ({why})", meas, est)
        if req.get("abort"):
            self._fault("abort", f"sequence aborted: {req['abort']}", meas, est)
        if req.get("fault"):                # the rig's own code failed (rig/runner.py)
            self._fault("internal", str(req["fault"]), meas, est)
        if self.state == State.RUNNING:
            if req.get("done"):
                self._goto(State.STOPPING, "sequence done")
                self._begin_stop("sequence done", meas, est)
            elif req.get("stop"):
                self._goto(State.STOPPING, "stop requested")
                self._begin_stop("stop requested", meas, est)
        elif self.state == State.ARMED and (req.get("stop") or req.get("done")):
            self._goto(State.STOPPING, "stop requested while armed")
            self._begin_stop("stop requested", meas, est)

        # arming
        if self.state == State.IDLE and self._start_pending is not None:
            self._arm(t, ages)
        elif self.state == State.ARMED and self.state == s0:
            self._run_if_enabled(t, meas)

        # the stop in progress
        if self.stop is not None and not self.stop.done:
            if self.stop.T_mp is None and not self._ratio_feedback(meas):
                self.stop.freeze_ratio(self.last["T_mp"])
            if self.watchdogs.amp_down(meas, "ms") and self.watchdogs.signal_ok(meas, "ms_status"):
                self.stop.unclamped("secondary servo amplifier down "
                                    f"(status {meas.get('ms_status')!r})")
            self.stop.step(t, span, *self._shaft_torques(meas))
            self._take_stop_events()
            if self.stop.done and self.state == State.STOPPING:
                self._goto(State.SAFE, f"safe stop complete ({self.stop.reason})")

        d = self._decide()
        self._decision = d
        return d

    def _reset_run(self) -> None:
        self.stop = None
        self._fault_keys.clear()
        self.faults = []
        self._start_pending = None
        self.last = dict(_ZERO)

    def _arm(self, t: float, ages: dict) -> None:
        stale = sorted(self.watchdogs.stale_frames)
        if ages and not stale:
            self._start_pending = None
            self._goto(State.ARMED, "start: devices answering, enabling amplifiers")
            return
        if t - self._start_pending >= self.wcfg.arm_timeout_ms / 1000.0:
            self._start_pending = None
            what = f"frames not answering: {', '.join(stale)}" if stale else "no device frames known"
            self._fault("arm", f"start failed after {self.wcfg.arm_timeout_ms:g} ms: {what}", {}, {})

    def _run_if_enabled(self, t: float, meas: dict) -> None:
        bit = self.watchdogs.bits["enabled"]
        off = [a for a in self.amps if not (status_value(meas.get(f"{a}_status")) or 0) & bit]
        if not off:   # (an amplifier that never enables is the watchdogs' fault)
            self._goto(State.RUNNING, "amplifiers enabled")

    def _enabled(self) -> dict[str, bool]:
        return self._enabled_all if self._live else self._enabled_none

    def _decide(self) -> Decision:
        st = self.state
        stopping = self.stop is not None and not self.stop.done
        on = st in (State.ARMED, State.RUNNING) or stopping
        override = r_g_hold = None
        phase = ""
        if stopping:
            override = self.stop.command()
            r_g_hold = self.stop.r_g_hold
            phase = self.stop.phase
        elif self.stop is not None:
            phase = "done"
        return Decision(st, on, on, on, on, st == State.RUNNING, override, r_g_hold, phase,
                        self._events,
                        st == State.SAFE or (st == State.FAULT and not stopping),
                        st == State.SAFE)

    def rig_state(self) -> int:
        """RIG_HEARTBEAT.rig_state (DBC codes): RUN while armed or running, SAFE_STOP while
        any stop runs (the devices must keep following the commands), FAULT or ESTOP after
        a fault stop, IDLE otherwise."""
        st, codes = self.state, self.state_codes
        if self.stop is not None and not self.stop.done:
            return codes["SAFE_STOP"]
        if st in (State.ARMED, State.RUNNING):
            return codes["RUN"]
        if st == State.FAULT:
            estop = self._fault_keys & {"estop", "estop_frame"}
            return codes["ESTOP" if estop else "FAULT"]
        return codes["IDLE"]

    # -- commands ------------------------------------------------------------------------
    def commands(self, d: Decision, ctrl: dict | None = None, meas: dict | None = None) -> dict:
        """The commands to send this cycle: the controllers' (RUNNING) or the stop's
        override (T_mp from the ratio controller when the override leaves it None), zero
        otherwise; always clamped to the soft limits (a clamp warns once per episode).
        Appends its events to d.events and remembers the result as the last commands."""
        ctrl = ctrl or {}
        if d.passthrough:
            get = ctrl.get
            base = {"T_mp": float(get("T_mp") or 0.0), "T_ms": float(get("T_ms") or 0.0),
                    "T_d": float(get("T_d") or 0.0), "T_l": float(get("T_l") or 0.0)}
        elif d.override is not None:
            base = dict(d.override)
            if base["T_mp"] is None:
                base["T_mp"] = float(ctrl["T_mp"]) if ctrl.get("T_mp") is not None else self.last["T_mp"]
        else:
            base = dict(_ZERO)
        T_mp, T_ms, T_d, T_l = base["T_mp"], base["T_ms"], base["T_d"], base["T_l"]
        if not (-_INF < T_mp < _INF and -_INF < T_ms < _INF and -_INF < T_d < _INF
                and -_INF < T_l < _INF):
            for k, v in base.items():
                if not _isfinite(v):               # NaN/inf never reaches a device
                    base[k] = self.last[k]
                    self._not_finite.add(k)
        out = base
        clamped = self.limits.clamp_into(out, meas)
        for c in clamped:
            if self._episodes.seen(f"clamp:{c.key}", self._t or 0.0):
                ev = Event(self._t, "warning", f"warning: {c.text()}")
                d.events.append(ev)
        self.last = {"T_mp": out["T_mp"], "T_ms": out["T_ms"], "T_d": out["T_d"],
                     "T_l": out["T_l"]}
        out["en_mp"], out["en_ms"], out["en_d"], out["en_l"] = d.en_mp, d.en_ms, d.en_d, d.en_l
        return out
