"""A run read back from its log, as the simulated devices and the plant saw it (no tests).

The judges of the lockstep safety tests and the fault-injection tests work on the log
alone, never on the objects of the run: what the rig decided (/rig/events, /rig/commands),
what the devices were sent (/can/tx, decoded with the DBC: the SERVO_CMD and INV_CMD
frames a device obeys when their checksum and length pass), what the devices did on
their own (/sim/events: watchdogs, trips) and what the plant did (/plant/truth). So they
hold whatever the cycle's code looks like, as long as the log's channels do.

Timing in lockstep: the frames the rig sends at t (/can/tx at t) reach the devices at t
and drive the plant step from t to t + dt; /plant/truth at t is the state at t.
"""
from __future__ import annotations

from pathlib import Path

import math

import numpy as np

from rig.can import load_dbc
from rig.log import read_log, read_metadata

TOPICS = ("/rig/events", "/rig/commands", "/can/tx", "/sim/events", "/plant/truth")
# the fields kept of a numeric channel (None: all of them)
FIELDS = {"/plant/truth": ("t", "r_g", "nu", "F_p", "F_s", "T_p", "T_s", "omega_p", "omega_s",
                           "W_slip")}
SERVO, INVERTER = "SERVO_CMD", "INV_CMD"


def _device_signals() -> dict:
    """device -> (its command frame, enable signal, torque signal), from the receivers of
    the command frames' signals in configs/empact.dbc (one device each)."""
    db, out = load_dbc().cantools, {}
    for frame in (SERVO, INVERTER):
        signals = db.get_message_by_name(frame).signals
        for en in (s for s in signals if s.name.startswith("en_")):
            dev, = en.receivers
            tq, = (s.name for s in signals if s.receivers == [dev] and s is not en)
            out[dev] = (frame, en.name, tq)
    return out


DEVICE_SIGNALS = _device_signals()


class RunLog:
    """The channels of one log: events and commands as lists, the numeric channels as
    {field: numpy array} with "log_t" [s] (the log time of each message)."""

    def __init__(self, path, topics=TOPICS, fields=FIELDS):
        self.path = Path(path)
        self.events: list[tuple[float, str, str]] = []    # /rig/events (t, level, text)
        self.sim_events: list[tuple[float, str]] = []     # /sim/events (t, text)
        self.commands: list[dict] = []                    # /rig/commands, with "log_t"
        self.tx: list[tuple[float, int, bytes]] = []      # /can/tx (t, id, payload)
        rows: dict[str, list] = {}
        problems: list = []
        for topic, t_ns, m in read_log(self.path, topics=topics, problems=problems):
            t = t_ns * 1e-9
            if topic == "/rig/events":
                self.events.append((t, m["level"], m["text"]))
            elif topic == "/sim/events":
                self.sim_events.append((t, m["text"]))
            elif topic == "/rig/commands":
                self.commands.append(dict(m, log_t=t))
            elif topic == "/can/tx":
                self.tx.append((t, m["arbitration_id"], bytes.fromhex(m["data"])))
            else:
                rows.setdefault(topic, []).append((t, m))
        self.problems = [str(p) for p in problems]
        self.dt = float(read_metadata(self.path)["run"]["dt"])     # the loop's step [s]
        self.series = {topic: _columns(r, fields.get(topic)) for topic, r in rows.items()}

    @property
    def truth(self) -> dict:
        return self.series["/plant/truth"]

    # -- what the rig said ------------------------------------------------------------
    def first_event(self, level: str | None = None, text: str = "", after: float = -np.inf):
        """The first /rig/events entry at or after ``after`` of that level containing
        ``text``: (t, level, text), or None."""
        for ev in self.events:
            if ev[0] >= after - 1e-9 and (level is None or ev[1] == level) and text in ev[2]:
                return ev
        return None

    def texts(self) -> list[str]:
        return [text for _, _, text in self.events]

    @property
    def final_state(self) -> str:
        """The rig's state in its last logged cycle."""
        return self.commands[-1]["state"]

    # -- what the devices were sent -----------------------------------------------------
    def device_frames(self) -> list[tuple[float, str, dict]]:
        """Every SERVO_CMD and INV_CMD frame of /can/tx that a device accepts (length and
        checksum pass), decoded with the DBC: (t, frame name, signals)."""
        db = load_dbc()
        codecs = {db.frame(name).frame_id: db.frame(name) for name in (SERVO, INVERTER)}
        out = []
        for t, fid, data in self.tx:
            fc = codecs.get(fid)
            if fc is not None and fc.check(data) >= 0:
                out.append((t, fc.name, fc.decode(data)))
        return out

    def applied(self, lost: tuple = ()) -> dict[str, np.ndarray]:
        """The torque each device applied over each plant step (from each /plant/truth
        time t to t + dt): the torque signal of the last command frame it accepted while
        its enable bit is set, else 0; from a watchdog of its own (/sim/events) its
        lost-link reaction (torque off: 0; keep_torque: the last torque; hold: its own
        position loop's torque, which no frame shows: NaN) and 0 from a trip, until the
        rig enables it again (a rising enable bit: the devices re-arm so). {device:
        array}, with "t". Frames sent in a ``lost`` window [t0, t1) did not reach the
        devices (bus-off)."""
        frames = [f for f in self.device_frames() if not any(a <= f[0] < b for a, b in lost)]
        offs = sorted(self._device_offs())
        held = dict.fromkeys(DEVICE_SIGNALS, 0.0)
        was_on = dict.fromkeys(DEVICE_SIGNALS, False)
        off = dict.fromkeys(DEVICE_SIGNALS, False)
        # a reacting device (keep_torque, hold) ignores the torque of the frames it takes
        # until one disables it (released, torque off) and a rising enable re-arms it
        reacting = dict.fromkeys(DEVICE_SIGNALS, False)
        steps = self.truth["log_t"]
        cols = {dev: np.zeros(len(steps)) for dev in DEVICE_SIGNALS}
        i = j = 0
        for k, tau in enumerate(steps):
            while j < len(offs) and offs[j][0] <= tau + 1e-9:
                _, dev, reaction = offs[j]
                off[dev] = True
                reacting[dev] = reaction in ("keep_torque", "hold")
                if reaction != "keep_torque":
                    held[dev] = math.nan if reaction == "hold" else 0.0
                j += 1
            while i < len(frames) and frames[i][0] <= tau + 1e-9:
                _, name, v = frames[i]
                i += 1
                for dev, (frame, en, tq) in DEVICE_SIGNALS.items():
                    if frame == name:
                        on = bool(v[en])
                        if on and not was_on[dev]:
                            off[dev] = reacting[dev] = False
                        was_on[dev] = on
                        if reacting[dev]:
                            if not on:           # released by the rig: torque off
                                reacting[dev], held[dev] = False, 0.0
                            continue
                        held[dev] = v[tq] if on and not off[dev] else 0.0
            for dev in DEVICE_SIGNALS:
                cols[dev][k] = held[dev]
        return {"t": steps, **cols}

    def _device_offs(self):
        """(t, device, reaction) of each device's own reaction (its lost-link reaction,
        or a trip: torque off): a /sim/events entry logged at t tells of the device's
        judgement in the cycle before (the node logs its events with the next feedback),
        so the reaction holds over the step from t - dt."""
        for t, text in self.sim_events:
            if text.startswith("watchdog: "):
                reaction = ("keep_torque" if "keeps its last torque" in text else
                            "hold" if " holds " in text else "torque_off")
                yield t - self.dt, text.split()[1], reaction
            elif ": tripped" in text:
                yield t - self.dt, text.split(":")[0], "torque_off"

    def last_frames(self) -> dict[str, dict]:
        """The last accepted frame of each command kind: {frame name: signals}."""
        return {name: v for _, name, v in self.device_frames()}

    def device_watchdogs(self) -> list[str]:
        """The simulated devices' own reactions: watchdog and trip events."""
        return [text for _, text in self.sim_events if "watchdog" in text or "tripped" in text]

    # -- what the plant did -------------------------------------------------------------

def _columns(rows, keep=None) -> dict:
    out: dict = {"log_t": np.asarray([t for t, _ in rows])}
    for key, v in rows[0][1].items():
        if (keep is None or key in keep) and isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = np.asarray([np.nan if m.get(key) is None else m[key] for _, m in rows],
                                  dtype=float)
    return out


def clamping_releases(run: RunLog, after: float, thr: float, lost: tuple = ()) -> int:
    """The safe stop's order, as the devices applied the commands and the plant had it:
    from ``after`` on, in every plant step where the clamping servo's torque (AMP_S) is
    lower than in the step before, the inverters' torques (INV_D, INV_L) are zero and the
    pulleys carry at most ``thr`` (|T_p| and |T_s| at the start and the end of the step).
    Asserts it; returns how many such steps there were (the release)."""
    a = run.applied(lost)
    t, T_ms, tr = a["t"], a["AMP_S"], run.truth
    n = 0
    for k in range(1, len(t)):
        if t[k] < after - 1e-9 or not T_ms[k] < T_ms[k - 1] - 1e-12:
            continue
        n += 1
        assert a["INV_D"][k] == 0.0 and a["INV_L"][k] == 0.0, (
            f"T_ms lowered at {t[k]:.3f} s with T_d = {a['INV_D'][k]}, T_l = {a['INV_L'][k]}")
        for i in (k, k + 1)[:len(t) - k]:
            assert abs(tr["T_p"][i]) <= thr and abs(tr["T_s"][i]) <= thr, (
                f"T_ms lowered at {t[k]:.3f} s: T_p = {tr['T_p'][i]:.2f}, "
                f"T_s = {tr['T_s'][i]:.2f} N m at {t[i]:.3f} s")
    return n


def all_disabled(run: RunLog) -> bool:
    """The last command frames the devices accepted enable nothing and command no torque."""
    last = run.last_frames()
    return set(last) == {SERVO, INVERTER} and all(
        not last[frame][en] and last[frame][tq] == 0.0
        for frame, en, tq in DEVICE_SIGNALS.values())
