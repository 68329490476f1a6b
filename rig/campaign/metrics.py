"""Metrics of a run: small functions over its result and its MCAP log, registered by name.

A campaign names the metrics it wants (``metrics: [...]``); each becomes a column of the
result table and a name its pass criteria may compare (``pass: ["max_nu_loaded <
0.05"]``). Adding one is a function here::

    @metric("max_T_ms", unit="N m", needs={"/rig/commands": ("T_ms",)},
            doc="largest |T_ms| the rig commanded")
    def _max_T_ms(run):
        return _max_abs(run.series("/rig/commands")["T_ms"])

``needs`` names the log topics and fields the function reads: the worker reads the log
once for the union of what the chosen metrics need. ``run`` (Run) gives:

  run.result    the run's summary: ok, reason, faults, sim_time, wall_time, cycles,
                log_problem (rig.session.RunResult's stable fields)
  run.series(T) the fields of topic T as numpy arrays (null -> NaN; text as objects),
                with "t" the log time [s]
  run.at(T, t)  index of the sample of topic T in force at each time of ``t``
  run.running(T) boolean mask: samples of T logged while the rig was RUNNING
  run.events    (t [s], level, text) of /rig/events
  run.inject    [(fault, at_s)] the run's injections
  run.rc        the run's rig configuration (rig.rigconfig.RigConfig)

A metric returns a number, a bool, a text or None (not applicable: e.g. no loaded
sample); None compares false in a criterion, so a criterion over it fails the point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = ["Metric", "METRICS", "metric", "Run", "compute", "needs_of", "DEFAULT",
           "KINDS"]

KINDS = ("float", "int", "bool", "str")


@dataclass(frozen=True)
class Metric:
    name: str
    unit: str
    kind: str                       # float | int | bool | str
    needs: dict
    doc: str
    fn: Callable = field(repr=False, compare=False)

    @property
    def numeric(self) -> bool:
        return self.kind != "str"


METRICS: dict[str, Metric] = {}


def metric(name: str, unit: str = "-", kind: str = "float", needs: dict | None = None,
           doc: str = "") -> Callable:
    """Register ``fn(run) -> value`` as metric ``name`` (see the module docstring)."""
    if kind not in KINDS:
        raise ValueError(f"metric {name}: kind must be one of {KINDS}")

    def deco(fn: Callable) -> Callable:
        if name in METRICS:
            raise ValueError(f"metric {name!r} registered twice")
        METRICS[name] = Metric(name, unit, kind, dict(needs or {}), doc, fn)
        return fn
    return deco


_NO_RUN = (float("nan"),)


class Run:
    """A finished run as its metrics see it (module docstring)."""

    def __init__(self, result: dict, data: dict, events: list, inject: list, rc):
        self.result, self._data, self.events, self.inject, self.rc = (
            result, data, events, inject, rc)

    def series(self, topic: str) -> dict:
        return self._data.get(topic) or {"t": np.empty(0)}

    def at(self, topic: str, t: np.ndarray) -> np.ndarray:
        """Index of the last sample of ``topic`` at or before each time (-1: none yet)."""
        return np.searchsorted(self.series(topic)["t"], t, side="right") - 1

    def running(self, topic: str) -> np.ndarray:
        t = self.series(topic)["t"]
        cmd = self.series("/rig/commands")
        if "state" not in cmd or not len(t):
            return np.zeros(len(t), dtype=bool)
        i = self.at("/rig/commands", t)
        state = np.asarray(cmd["state"], dtype=object)
        return (i >= 0) & (state[np.maximum(i, 0)] == "RUNNING")

    def faults(self) -> list:
        return [(t, text) for t, level, text in self.events if level == "fault"]


def needs_of(names) -> dict:
    """Union of the topics and fields the metrics ``names`` read."""
    out: dict = {}
    for n in names:
        for topic, fields in METRICS[n].needs.items():
            out.setdefault(topic, set()).update(fields)
    if any(t != "/rig/events" for t in out):
        out.setdefault("/rig/commands", set()).add("state")      # Run.running
    return out


def read(log: str, needs: dict) -> tuple[dict, list]:
    """The fields ``needs`` names from ``log``, one pass: ({topic: {field: array}},
    events). Problems of a damaged log are raised (rig.log.read_log strict)."""
    from rig.log import read_log
    cols: dict = {t: {f: [] for f in sorted(fs)} for t, fs in needs.items() if t != "/rig/events"}
    times: dict = {t: [] for t in cols}
    events: list = []
    topics = list(cols) + ["/rig/events"]
    for topic, t_ns, m in read_log(log, topics=topics, strict=True):
        if topic == "/rig/events":
            events.append((t_ns * 1e-9, m.get("level"), m.get("text") or ""))
            continue
        times[topic].append(t_ns * 1e-9)
        for f, out in cols[topic].items():
            out.append(m.get(f))
    data = {}
    for topic, fields in cols.items():
        d = {"t": np.asarray(times[topic], dtype=float)}
        for f, vals in fields.items():
            d[f] = _array(vals)
        data[topic] = d
    return data, events


def _array(vals: list) -> np.ndarray:
    if any(isinstance(v, str) for v in vals):
        return np.asarray(vals, dtype=object)
    return np.asarray([math.nan if v is None else float(v) for v in vals], dtype=float)


def compute(names, run: Run) -> dict:
    """{name: value} of the metrics ``names`` on ``run``; a metric that raises is None
    and its error is in ``errors`` of the returned dict's "_errors" entry."""
    out: dict = {}
    errors = []
    for n in names:
        m = METRICS[n]
        try:
            out[n] = _typed(m, m.fn(run))
        except Exception as exc:          # noqa: BLE001 - one metric must not lose the row
            from rig.errors import describe
            out[n] = None
            errors.append(f"metric {n}: {describe(exc)}")
    out["_errors"] = errors
    return out


def _typed(m: Metric, value: Any) -> Any:
    if value is None:
        return None
    if m.kind == "bool":
        return bool(value)
    if m.kind == "str":
        return str(value)
    if m.kind == "int":
        return int(value)
    value = float(value)
    return value if math.isfinite(value) else None


def _max_abs(x: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    x = np.abs(x if mask is None else x[mask])
    x = x[np.isfinite(x)]
    return float(x.max()) if len(x) else None


def _mean(x: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    x = x if mask is None else x[mask]
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def _turning(run: Run) -> np.ndarray:
    """Truth samples where the rig judges slip: |omega_p| >= limits.nu.omega_min."""
    tr = run.series("/plant/truth")
    return np.abs(tr["omega_p"]) >= run.rc.limits.nu_omega_min


def _loaded(run: Run) -> np.ndarray:
    """Truth samples under load: the T_load setpoint in force at least
    safe_stop.shaft_torque_zero_Nm (the rig's own 'the shafts carry torque')."""
    tr = run.series("/plant/truth")
    sp = run.series("/rig/setpoints")
    if not len(sp["t"]):
        return np.zeros(len(tr["t"]), dtype=bool)
    i = run.at("/rig/setpoints", tr["t"])
    T_load = np.where(i >= 0, sp["T_load"][np.maximum(i, 0)], 0.0)
    return np.abs(T_load) >= run.rc.safe_stop.shaft_torque_zero_Nm


_TRUTH_NU = {"/plant/truth": ("nu", "omega_p")}


# -- the run's outcome ------------------------------------------------------------------
@metric("completed", kind="bool", doc="the run completed: sequence done, rig SAFE, log "
        "complete (exit 0 of rig run)")
def _completed(run: Run):
    return bool(run.result["ok"]) and not run.result.get("log_problem")


@metric("faulted", kind="bool", needs={"/rig/events": ()},
        doc="the rig logged a fault event")
def _faulted(run: Run):
    return bool(run.faults())


@metric("reason", kind="str", doc="the run's one-line reason (rig run's summary)")
def _reason(run: Run):
    return run.result["reason"]


@metric("first_fault", kind="str", needs={"/rig/events": ()},
        doc="text of the first fault event, empty without one")
def _first_fault(run: Run):
    f = run.faults()
    return f[0][1] if f else ""


@metric("final_state", kind="str", needs={"/rig/commands": ("state",)},
        doc="the rig's state in its last cycle (SAFE, FAULT, ...)")
def _final_state(run: Run):
    s = run.series("/rig/commands").get("state")
    return str(s[-1]) if s is not None and len(s) else None


@metric("sim_time_s", unit="s", doc="rig time of the run, its safe stop included")
def _sim_time(run: Run):
    return run.result["sim_time"]


@metric("detection_ms", unit="ms", needs={"/rig/events": ()},
        doc="first fault event after the first injection, minus its time")
def _detection(run: Run):
    if not run.inject:
        return None
    at = min(t for _, t in run.inject)
    after = [t for t, _ in run.faults() if t >= at - 1e-9]
    return 1e3 * (after[0] - at) if after else None


# -- slip -------------------------------------------------------------------------------
@metric("max_nu", needs=_TRUTH_NU,
        doc="max |nu| of the plant truth while |omega_p| >= limits.nu.omega_min")
def _max_nu(run: Run):
    return _max_abs(run.series("/plant/truth")["nu"], _turning(run))


@metric("max_nu_loaded", needs={**_TRUTH_NU, "/rig/setpoints": ("T_load",)},
        doc="max |nu| of the plant truth while turning (max_nu) and loaded: the T_load "
            "setpoint at least safe_stop.shaft_torque_zero_Nm (5 N m); None if never")
def _max_nu_loaded(run: Run):
    return _max_abs(run.series("/plant/truth")["nu"], _turning(run) & _loaded(run))


@metric("max_nu_after_inject", needs=_TRUTH_NU,
        doc="max |nu| while turning from the first injection to the end")
def _max_nu_inject(run: Run):
    if not run.inject:
        return None
    tr = run.series("/plant/truth")
    at = min(t for _, t in run.inject)
    return _max_abs(tr["nu"], _turning(run) & (tr["t"] >= at - 1e-9))


@metric("slip_work", unit="J", needs={"/plant/truth": ("W_slip",)},
        doc="slip work the belt took over the run (plant truth W_slip, last - first)")
def _slip_work(run: Run):
    w = run.series("/plant/truth")["W_slip"]
    w = w[np.isfinite(w)]
    return float(w[-1] - w[0]) if len(w) else None


# -- clamping, ratio, actuators ----------------------------------------------------------
@metric("mean_F_s", unit="N", needs={"/plant/truth": ("F_s",)},
        doc="mean secondary clamping force (plant truth) while RUNNING")
def _mean_F_s(run: Run):
    return _mean(run.series("/plant/truth")["F_s"], run.running("/plant/truth"))


@metric("max_F_s", unit="N", needs={"/plant/truth": ("F_s",)},
        doc="largest secondary clamping force (plant truth)")
def _max_F_s(run: Run):
    return _max_abs(run.series("/plant/truth")["F_s"])


def _r_g_error(run: Run) -> np.ndarray:
    """|r_g (plant truth) - r_g_ref (the ratio controller's reference)| while RUNNING."""
    tr, ctl = run.series("/plant/truth"), run.series("/rig/controllers")
    if not len(ctl["t"]) or not len(tr["t"]):
        return np.empty(0)
    i = run.at("/plant/truth", ctl["t"])
    ok = (i >= 0) & run.running("/rig/controllers")
    err = np.abs(tr["r_g"][np.maximum(i, 0)] - ctl["r_g_ref"])
    err = err[ok]
    return err[np.isfinite(err)]


_RG = {"/plant/truth": ("r_g",), "/rig/controllers": ("r_g_ref",)}


@metric("r_g_error_max", needs=_RG,
        doc="max |r_g - r_g_ref| while RUNNING: plant truth against the ratio "
            "controller's (rate-limited) reference")
def _rg_max(run: Run):
    e = _r_g_error(run)
    return float(e.max()) if len(e) else None


@metric("r_g_error_rms", needs=_RG, doc="rms of r_g - r_g_ref while RUNNING")
def _rg_rms(run: Run):
    e = _r_g_error(run)
    return float(np.sqrt(np.mean(e * e))) if len(e) else None


@metric("max_T_mp", unit="N m", needs={"/rig/commands": ("T_mp",)},
        doc="largest |T_mp| the rig commanded (primary servo)")
def _max_T_mp(run: Run):
    return _max_abs(run.series("/rig/commands")["T_mp"])


@metric("max_T_ms", unit="N m", needs={"/rig/commands": ("T_ms",)},
        doc="largest |T_ms| the rig commanded (secondary servo)")
def _max_T_ms(run: Run):
    return _max_abs(run.series("/rig/commands")["T_ms"])


# the metrics a campaign gets when it names none (detection_ms too with injections)
DEFAULT = ("completed", "reason", "max_nu_loaded", "mean_F_s", "slip_work",
           "r_g_error_max", "max_T_mp")
