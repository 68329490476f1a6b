"""The safe stop that protects the belt: torques out first, clamping last.

Gross slip destroys a pushbelt, and slip needs transmitted torque while the clamping force
is too low. So the stop (1) ramps the drive and load torque references T_d, T_l to zero at
torque_ramp_Nm_per_s, starting from the last commands sent (no step); (2) keeps the
secondary servo torque T_ms at max(hold_T_ms, last T_ms), open loop (the amplifier needs
no feedback), raised to that hold at clamp_rise_Nm_per_s (a step of T_ms overshoots the
clamping force: the actuation chain's inertia), and holds the ratio (the ratio controller keeps running with the r_g of the
stop's start, or T_mp is frozen when the primary servo feedback is gone); (3) once the
ramp is done and the shafts carry no torque (|T_in| and |T_ds| below shaft_torque_zero_Nm
for debounce_s of fresh readings; with the torque sensors stale: settle_s after the ramp or
after the last torque they showed, whichever is later), ramps T_ms down at
release_Nm_per_s, pausing while a shaft carries torque and going back to the hold if the
torque persists for debounce_s; (4) then it is done and the
amplifiers are disabled. After timeout_s the release happens anyway (a fault).
When the secondary servo amplifier reports itself down (fault, trip, watchdog) there is no
clamping left to protect the belt with, and every cycle of drive or load torque slips it:
the ramp then runs at unclamped_ramp_Nm_per_s (``unclamped``).

Never, except after that timeout, is there a cycle where T_ms decreases while a fresh
|T_in| or |T_ds| exceeds shaft_torque_zero_Nm.

The profile is chosen by the cause (``PROFILES``; the supervisor's table from fault to
profile is rig.safety.supervisor.profile_for, docs/faults.md shows it):
  normal  the above: T_ms held at max(hold_T_ms, last), torques out at torque_ramp_Nm_per_s
  slip    the belt is slipping: the clamping is raised to slip_T_ms at clamp_rise_Nm_per_s
          (more clamping is what slip control does; a step of T_ms would overshoot F_s
          past its limit), and T_d, T_l go out at slip_ramp_Nm_per_s, as fast as the
          driveline takes without ringing into a second slip (docs/faults.md)
  sensor  the slip estimate cannot be trusted (a shaft speed stale or implausible): the
          clamping is held high, at least sensor_T_ms, since slip could go unseen; the
          torques go out at the normal rate
A later fault whose profile is stronger raises a stop in progress to it (``escalate``);
a stop never weakens.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rig.safety.settings import SafeStopConfig

PROFILES = ("normal", "sensor", "slip")     # in order of strength


def profile_clamp(cfg: SafeStopConfig, profile: str) -> float:
    """The least T_ms [N m] a stop of ``profile`` keeps while torque may flow."""
    return {"normal": cfg.hold_T_ms, "sensor": max(cfg.hold_T_ms, cfg.sensor_T_ms),
            "slip": max(cfg.hold_T_ms, cfg.slip_T_ms)}[profile]


def profile_ramp(cfg: SafeStopConfig, profile: str) -> float:
    """The drive and load torque ramp [N m/s] of ``profile``."""
    return cfg.slip_ramp_Nm_per_s if profile == "slip" else cfg.torque_ramp_Nm_per_s


def toward(x: float, target: float, step: float) -> float:
    """Move x toward target by at most step (>= 0)."""
    if x > target:
        return max(x - step, target)
    return min(x + step, target)


@dataclass
class SafeStop:
    """One stop in progress; ``step`` once per cycle, read the commands after it."""
    cfg: SafeStopConfig
    t0: float
    reason: str
    T_d: float
    T_l: float
    T_ms: float
    T_mp: float | None          # None: the ratio controller holds r_g_hold
    r_g_hold: float | None
    T_ms_hold: float = 0.0
    phase: str = "ramp"         # ramp -> hold -> release -> done
    forced: bool = False
    t_ramp_done: float | None = None
    t_below: float | None = None
    t_flow: float | None = None  # the last cycle a fresh shaft torque was over the threshold
    t_return: float | None = None   # since when torque flows again during the release
    ramp_rate: float = 0.0      # N m/s, the torque ramp's rate (the profile's, or
                                # unclamped_ramp_Nm_per_s once the clamping is lost)
    profile: str = "normal"     # PROFILES
    events: list = field(default_factory=list)   # (level, text) not yet taken by the supervisor

    @classmethod
    def start(cls, cfg: SafeStopConfig, t: float, reason: str, last: dict,
              torque_flows: bool, r_g: float | None, ratio_feedback: bool,
              profile: str = "normal") -> "SafeStop":
        """Begin from the last commands sent. The hold torque is max(the profile's clamp,
        last T_ms) when torque may flow; when nothing is transmitted (armed, at rest) the
        last T_ms."""
        T_ms = float(last.get("T_ms") or 0.0)
        hold = max(profile_clamp(cfg, profile), T_ms) if torque_flows else T_ms
        T_mp = None if ratio_feedback and r_g is not None else float(last.get("T_mp") or 0.0)
        rate = profile_ramp(cfg, profile)
        s = cls(cfg, t, reason, float(last.get("T_d") or 0.0), float(last.get("T_l") or 0.0),
                T_ms, T_mp, r_g, T_ms_hold=hold, ramp_rate=rate, profile=profile)
        ratio = (f"ratio held at r_g = {r_g:.4g}" if T_mp is None
                 else f"ratio servo frozen at T_mp = {s.T_mp:.4g} N m (no primary feedback)")
        kind = "" if profile == "normal" else f"{profile} profile: "
        s.events.append(("info", f"safe stop ({reason}): {kind}ramping T_d {s.T_d:.4g} and T_l "
                                 f"{s.T_l:.4g} N m to zero at {rate:g} N m/s; "
                                 f"T_ms held at {hold:.4g} N m; {ratio}"))
        return s

    def escalate(self, profile: str, why: str) -> None:
        """A later fault calls for a stronger profile: its clamp and ramp from now on (a stop
        never weakens); a release in progress goes back to the hold."""
        if PROFILES.index(profile) <= PROFILES.index(self.profile) or self.done:
            return
        self.profile = profile
        hold = max(self.T_ms_hold, profile_clamp(self.cfg, profile))
        self.T_ms_hold = hold
        if self.phase == "release" and not self.forced:
            self.phase, self.t_below = "hold", None
        if self.phase == "ramp":
            self.ramp_rate = max(self.ramp_rate, profile_ramp(self.cfg, profile))
        self.events.append(("warning", f"safe stop: {why}: {profile} profile, T_ms held at "
                                       f"{hold:.4g} N m, T_d and T_l out at "
                                       f"{self.ramp_rate:g} N m/s"))

    def freeze_ratio(self, T_mp: float) -> None:
        """The primary servo feedback is gone: hold T_mp open loop from now on."""
        if self.T_mp is None:
            self.T_mp = float(T_mp)
            self.events.append(("info", f"safe stop: primary feedback lost, T_mp frozen at {T_mp:.4g} N m"))

    def unclamped(self, why: str) -> None:
        """The secondary servo can no longer clamp: drive and load torque out at
        unclamped_ramp_Nm_per_s from now on (once; the hold and release stay as they are)."""
        rate = self.cfg.unclamped_ramp_Nm_per_s
        if self.ramp_rate < rate and self.phase == "ramp":
            self.ramp_rate = rate
            self.events.append(("warning", f"safe stop: {why}: no clamping, T_d and T_l cut "
                                           f"at {rate:g} N m/s"))

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def step(self, t: float, span: float, T_in: float | None, T_ds: float | None) -> None:
        """Advance by one cycle of ``span`` seconds. T_in, T_ds: fresh shaft torques [N m],
        or None when their sensors are stale."""
        cfg = self.cfg
        if self.done:
            return
        fresh = T_in is not None and T_ds is not None
        thr = cfg.shaft_torque_zero_Nm
        flowing = fresh and (abs(T_in) > thr or abs(T_ds) > thr)
        if flowing:
            self.t_flow = t
        if not self.forced and t - self.t0 >= cfg.timeout_s and self.phase in ("ramp", "hold"):
            self.forced = True
            self.T_d = self.T_l = 0.0
            self.phase = "release"
            tq = f"T_in = {T_in:.4g}, T_ds = {T_ds:.4g} N m" if fresh else "shaft torques unknown"
            self.events.append(("fault", f"fault: safe stop timeout after {cfg.timeout_s:g} s "
                                         f"({tq}): releasing clamping anyway"))
        step = self.ramp_rate * span
        self.T_d = toward(self.T_d, 0.0, step)
        self.T_l = toward(self.T_l, 0.0, step)
        if self.phase in ("ramp", "hold") and self.T_ms < self.T_ms_hold:
            self.T_ms = min(self.T_ms + cfg.clamp_rise_Nm_per_s * span, self.T_ms_hold)
        if self.phase == "ramp" and self.T_d == 0.0 and self.T_l == 0.0:
            self.phase, self.t_ramp_done = "hold", t
        if self.phase == "hold":
            if flowing:
                self.t_below = None
                ok = False
            elif fresh:
                if self.t_below is None:
                    self.t_below = t
                ok = t - self.t_below >= cfg.debounce_s - 1e-12
            else:
                # settle_s from the ramp's end, or from the last torque seen if later;
                # a stale gap is no evidence of low torque (debounce starts again)
                self.t_below = None
                t_ref = self.t_ramp_done if self.t_flow is None else max(self.t_ramp_done,
                                                                          self.t_flow)
                ok = t - t_ref >= cfg.settle_s - 1e-12
            if ok:
                self.phase = "release"
                why = (f"T_in = {T_in:.3g}, T_ds = {T_ds:.3g} N m" if fresh
                       else f"torque sensors stale, {cfg.settle_s:g} s after the ramp")
                self.events.append(("info", f"safe stop: shafts carry no torque ({why}); "
                                            f"releasing clamping"))
                return  # the release starts next cycle: T_ms unchanged in this one
        if self.phase == "release":
            if flowing and not self.forced:
                # the release pauses (T_ms never falls while a shaft carries torque); a
                # torque that persists for debounce_s is torque again: back to the hold.
                # A ring of the unloading driveline passes through the pause without a
                # re-clamp, whose impact on a released sheave overshoots F_s.
                if self.t_return is None:
                    self.t_return = t
                if t - self.t_return >= cfg.debounce_s - 1e-12:
                    self.phase, self.t_below, self.t_return = "hold", None, None
                    self.events.append(("warning", f"safe stop: torque returned (T_in = "
                                                   f"{T_in:.3g}, T_ds = {T_ds:.3g} N m): "
                                                   "clamping held again"))
                return
            self.t_return = None
            self.T_ms = toward(self.T_ms, 0.0, cfg.release_Nm_per_s * span)
            if self.T_ms == 0.0:
                self.phase = "done"
                self.events.append(("info", f"safe stop done after {t - self.t0:.3f} s: "
                                            f"clamping released, amplifiers disabled"))

    def command(self) -> dict:
        """The overriding commands [N m]; T_mp None = the ratio controller's (holding r_g)."""
        if self.done:
            return {"T_mp": 0.0, "T_ms": 0.0, "T_d": 0.0, "T_l": 0.0}
        return {"T_mp": self.T_mp, "T_ms": self.T_ms, "T_d": self.T_d, "T_l": self.T_l}
