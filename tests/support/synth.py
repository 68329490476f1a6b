"""A synthetic rig for the supervisor tests: devices that follow the commands, shaft
torques that lag the motor torques (first order), every frame fresh unless told."""
from __future__ import annotations

from plant.config import Section
from rig.safety.limits import Limits
from rig.safety.settings import SafeStopConfig, WatchdogConfig
from rig.safety.supervisor import Supervisor

DT = 0.001
FRAMES = {
    "ServoP": ("theta_mp", "omega_mp", "T_mp_act", "mp_status"),
    "ServoS": ("theta_ms", "omega_ms", "T_ms_act", "ms_status"),
    "Drive": ("theta_d", "omega_d", "T_d_act", "d_status"),
    "Load": ("theta_l", "omega_l", "T_l_act", "l_status"),
    "Shafts": ("omega_p", "omega_s"),
    "Torques": ("T_in", "T_ds", "T_lm"),
}
LIMIT_S = 0.005


def configs(watchdogs: dict | None = None, safe_stop: dict | None = None):
    rig = Section.load("configs/rig.yaml")
    lim = Limits.from_section(rig.section("limits"))
    w = dict(rig.data["watchdogs"], **(watchdogs or {}))
    s = dict(rig.data["safe_stop"], **(safe_stop or {}))
    return (lim, WatchdogConfig.from_section(Section(w, "w.yaml")),
            SafeStopConfig.from_section(Section(s, "s.yaml")))


def make(watchdogs=None, safe_stop=None, **kw) -> Supervisor:
    lim, w, s = configs(watchdogs, safe_stop)
    return Supervisor(lim, w, s, DT, frame_signals=FRAMES, **kw)


class Synth:
    """Runs the supervisor in a closed loop with a controller giving ``ctrl``."""

    def __init__(self, sup: Supervisor, tau: float = 0.05, omega: float = 100.0):
        self.sup, self.tau, self.omega = sup, tau, omega
        self.t = 0.0
        self.T_in = self.T_ds = 0.0
        self.cmd = {"T_mp": 0.0, "T_ms": 0.0, "T_d": 0.0, "T_l": 0.0,
                    "en_mp": False, "en_ms": False, "en_d": False, "en_l": False}
        self.ctrl = {"T_mp": 0.5, "T_ms": 0.4, "T_d": 120.0, "T_l": -60.0}
        self.stale: set[str] = set()
        self.health = {"rejected": {}, "unknown_ids": 0, "bus_errors": 0, "bus_off": False,
                       "overruns": 0, "stall_s": 0.0}
        self.over: dict = {}          # measurement overrides (value or callable(t))
        self.est = {"r_g": 1.0, "nu": 0.01, "F_s_est": 15000.0}
        self.requests: dict = {}
        self.log: list = []           # (t, decision, cmd, meas)
        self.frozen_T_torques = False

    def meas(self) -> dict:
        c = self.cmd
        st = {a: (1 if c[f"en_{a}"] else 0) for a in ("mp", "ms", "d", "l")}
        m = {"theta_mp": 0.1, "omega_mp": 0.0, "T_mp_act": c["T_mp"], "mp_status": st["mp"],
             "theta_ms": 0.2, "omega_ms": 0.0, "T_ms_act": c["T_ms"], "ms_status": st["ms"],
             "theta_d": 0.0, "omega_d": self.omega, "T_d_act": c["T_d"], "d_status": st["d"],
             "theta_l": 0.0, "omega_l": self.omega, "T_l_act": c["T_l"], "l_status": st["l"],
             "omega_p": self.omega, "omega_s": self.omega, "T_in": self.T_in,
             "T_ds": self.T_ds, "T_lm": 0.0, "estop": False}
        for k, v in self.over.items():
            m[k] = v(self.t) if callable(v) else v
        return m

    def ages(self) -> dict:
        return {f: ((1.0 if f in self.stale else 0.001), LIMIT_S) for f in FRAMES}

    def step(self, **requests) -> tuple:
        m = self.meas()
        req = dict(self.requests, **requests)
        d = self.sup.update(self.t, m, dict(self.est), self.ages(), dict(self.health), req)
        cmd = self.sup.commands(d, dict(self.ctrl), m)
        self.log.append((self.t, d, cmd, m))
        self.cmd = cmd
        a = DT / self.tau
        self.T_in += (cmd["T_d"] - self.T_in) * a
        self.T_ds += (-2.0 * cmd["T_l"] - self.T_ds) * a
        self.t = round(self.t + DT, 9)
        return d, cmd

    def run(self, n: int, **requests) -> tuple:
        out = None
        for _ in range(n):
            out = self.step(**requests)
        return out

    def until(self, pred, n_max: int = 20000, **requests):
        for _ in range(n_max):
            d, cmd = self.step(**requests)
            if pred(d, cmd):
                return d, cmd
        raise AssertionError("condition not reached")

    def to_running(self):
        d, _ = self.step(start=True)
        d, _ = self.run(3)
        assert d.state.name == "RUNNING", [e.text for _, dd, _, _ in self.log for e in dd.events]
        self.run(500)   # torques settle
        return d

    def events(self) -> list:
        return [e for _, d, _, _ in self.log for e in d.events]

    def texts(self) -> list[str]:
        return [e.text for e in self.events()]
