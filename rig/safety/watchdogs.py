"""Watchdogs: stale frames, amplifier status, implausible and untracked signals, loop
overruns and stalls, bus errors, bus-off and bursts of rejected frames.

Pure and deterministic: fed once per cycle with the time and the device layer's figures,
it returns findings (fault or warning, each with a stable key and a one-line text); the
supervisor decides what a finding does in its current state.

Inputs (all SI; counters are cumulative since start, the watchdog takes differences):
  ages    {frame_name: (age_s, limit_s)}  a frame older than its limit is stale
  health  {"rejected": {reason: n} or n, "unknown_ids": n, "bus_errors": n,
           "bus_off": bool, "second_master": n, "kernel_drops": n, "overruns": n,
           "stall_s": duration of the last stall [s]}
  meas    the shared measurement keys; <x>_status bits per AMP_STATUS_BITS
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterable

from rig.can.dbc import (STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED, STATUS_WATCHDOG,
                        Database, load_dbc)
from rig.safety.limits import Limits
from rig.safety.settings import WatchdogConfig

# Bits of <amp>_status (mp_status, ms_status, d_status, l_status): the DBC's status nibble.
AMP_STATUS_BITS = {"enabled": STATUS_ENABLED, "fault": STATUS_FAULT, "tripped": STATUS_TRIPPED,
                   "watchdog": STATUS_WATCHDOG}
DOWN_BITS = ("fault", "tripped", "watchdog")   # any of these: the amplifier gives no torque


def default_amps() -> tuple:
    """The drives of the default DBC (configs/empact.dbc): mp, ms, d, l. A drive ``amp``
    reports ``<amp>_status`` and its torque ``T_<amp>_act``; the rig commands ``T_<amp>``."""
    return load_dbc().keys.amps


def feedback_frames(db: Database) -> list:
    """The cyclic frames the devices send to the rig: each one is watched for staleness."""
    return [f for f in db.received_by([db.controller]) if f.send_type == "Cyclic"]


def frame_signals(db: Database) -> dict[str, tuple[str, ...]]:
    """{feedback frame: the measurement keys it carries}, for Supervisor(frame_signals=)."""
    return {f.name: f.keys for f in feedback_frames(db)}


@dataclass(frozen=True)
class Finding:
    """One watchdog result: key (stable, for once-only events), level, text."""
    key: str
    level: str  # "fault" | "warning"
    text: str


class _Window:
    """Sum of counts over a sliding time window."""

    def __init__(self, width_s: float):
        self.width = width_s
        self.items: deque = deque()
        self.total = 0

    def add(self, t: float, n: int) -> int:
        if n > 0:
            self.items.append((t, n))
            self.total += n
        while self.items and self.items[0][0] <= t - self.width:
            self.total -= self.items.popleft()[1]
        return self.total


def status_value(st) -> int | None:
    """The status nibble as an int; None when it is no whole number >= 0 (NaN, inf, text:
    a broken frame, never a reason for int() to raise out of the cycle)."""
    if type(st) is int:
        return st if st >= 0 else None
    try:
        v = int(st)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if v >= 0 and v == st else None


def _count(x) -> int:
    if isinstance(x, dict):
        return int(sum(x.values()))
    return int(x or 0)


class Watchdogs:
    def __init__(self, cfg: WatchdogConfig, limits: Limits,
                 frame_signals: dict[str, Iterable[str]] | None = None,
                 plausibility: list[tuple[str, str, float]] | None = None,
                 status_bits: dict[str, int] | None = None, amps: tuple | None = None):
        """frame_signals: which measurement keys each frame carries (to tell which signals
        a stale frame takes away); plausibility: (shaft key, encoder key, encoder turns per
        shaft turn) pairs; status_bits: overrides AMP_STATUS_BITS; amps: the drives
        (default_amps())."""
        self.cfg, self.limits = cfg, limits
        self.frame_signals = {k: frozenset(v) for k, v in (frame_signals or {}).items()}
        self.plausibility = list(plausibility or [])
        self._plaus = tuple((shaft, enc, ratio, f"plaus:{shaft}")
                            for shaft, enc, ratio in self.plausibility)
        self.bits = dict(AMP_STATUS_BITS, **(status_bits or {}))
        self._overruns = _Window(cfg.window_s)
        self._bus_errors = _Window(cfg.window_s)
        self._rejects = _Window(cfg.reject_window_ms / 1000.0)
        self._prev: dict[str, int] = {}
        self._last_stall = 0.0
        self._since: dict[str, float] = {}
        self.stale_frames: set[str] = set()
        self._stale_sig: frozenset = frozenset()
        self._aged: set[str] = set()        # every frame ``ages`` has named so far
        # per amplifier: (name, status key, torque key, measured torque key, tracking floor,
        # persistence keys of "not enabled" and "torque does not follow")
        self.amps = tuple(amps) if amps is not None else default_amps()
        self._amps = tuple((a, f"{a}_status", f"T_{a}", f"T_{a}_act",
                            0.1 * limits.bands[f"T_{a}"].soft, f"en:{a}", f"track:{a}")
                           for a in self.amps)
        self._down_mask = sum(self.bits[k] for k in DOWN_BITS)
        # the windowed counters: (health key, window, budget, what)
        self._windowed = (("bus_errors", self._bus_errors, cfg.bus_error_budget, "bus errors"),
                          ("overruns", self._overruns, cfg.overrun_budget, "loop overruns"))
        self.counts = {"rejected": 0, "unknown_ids": 0, "bus_errors": 0, "overruns": 0,
                       "stalls": 0, "second_master": 0, "kernel_drops": 0}

    # -- helpers -----------------------------------------------------------------------
    def _delta(self, key: str, health: dict) -> int:
        x = health.get(key)
        now = x if type(x) is int else _count(x)      # (a plain count needs no _count)
        d = now - self._prev.get(key, 0)
        self._prev[key] = now
        return d if d > 0 else 0

    def _persist(self, key: str, bad: bool, t: float, hold_s: float) -> bool:
        """True once ``bad`` has held for hold_s (continuously)."""
        if not bad:
            self._since.pop(key, None)
            return False
        t0 = self._since.setdefault(key, t)
        return t - t0 >= hold_s

    def _set_stale(self, frames: set[str]) -> None:
        if frames != self.stale_frames:
            self.stale_frames = frames
            sig: set[str] = set()
            for f in frames:
                sig |= self.frame_signals.get(f, frozenset())
            self._stale_sig = frozenset(sig)

    def amp_down(self, meas: dict, amp: str) -> bool:
        """The amplifier reports fault, trip or watchdog (it delivers no torque)."""
        st = meas.get(f"{amp}_status")
        if st is None:
            return False
        v = status_value(st)
        return v is None or bool(v & self._down_mask)     # (no valid status: no torque)

    def signal_ok(self, meas: dict, *keys: str) -> bool:
        """Every key is measured and its frame is not stale (as of the last check)."""
        stale = self._stale_sig
        for k in keys:
            if meas.get(k) is None or k in stale:
                return False
        return True

    # -- the checks --------------------------------------------------------------------
    def check(self, t: float, meas: dict, ages: dict, health: dict, last_cmd: dict,
              enabled: dict[str, bool], active: bool) -> list[Finding]:
        """All findings of this cycle. ``active``: devices should be answering and the
        amplifiers enabled (ARMED, RUNNING, a stop in progress); otherwise only bus-off
        and counters are judged (a stall while idle harms nothing)."""
        cfg = self.cfg
        out: list[Finding] = []
        # bus and counters: always counted, judged when active (bus-off always)
        if health.get("bus_off"):
            out.append(Finding("bus_off", "fault", "CAN bus-off reported by the interface"))
        for key, window, budget, what in self._windowed:
            n = self._delta(key, health)
            if n:
                self.counts[key] += n
            # (an empty window without a new count has nothing to add or expire)
            total = window.add(t, n) if n or window.items else window.total
            if total > budget and active:
                out.append(Finding(key, "fault", f"{window.total} {what} in {cfg.window_s:g} s "
                                                 f"(budget {budget})"))
        stall = float(health.get("stall_s") or 0.0)
        if stall > 0 and stall != self._last_stall:
            self.counts["stalls"] += 1
            if stall * 1000.0 > cfg.stall_ms and active:
                out.append(Finding("stall", "fault", f"loop stalled {stall * 1000:.1f} ms "
                                                     f"(limit {cfg.stall_ms:g} ms)"))
            else:
                out.append(Finding("stall_short", "warning",
                                   f"loop stalled {stall * 1000:.1f} ms, tolerated "
                                   f"(limit {cfg.stall_ms:g} ms)"))
        self._last_stall = stall
        rej = health.get("rejected")
        n = self._delta("rejected", health)
        self.counts["rejected"] += n
        if n:
            reasons = self._reasons(rej)
            if self._rejects.add(t, n) >= cfg.reject_burst and active:
                out.append(Finding("reject_burst", "fault",
                                   f"burst of {self._rejects.total} rejected frames within "
                                   f"{cfg.reject_window_ms:g} ms ({reasons})"))
            else:
                out.append(Finding("rejected", "warning",
                                   f"rejected frame tolerated ({reasons}); "
                                   f"{self.counts['rejected']} so far"))
        elif self._rejects.items:
            self._rejects.add(t, 0)
        n = self._delta("unknown_ids", health)
        if n:
            self.counts["unknown_ids"] += n
            out.append(Finding("unknown_ids", "warning",
                               f"frames with unknown ids ignored; {self.counts['unknown_ids']} so far"))
        n = self._delta("second_master", health)
        if n:
            self.counts["second_master"] += n
            # another sender of the rig's own frames: the devices obey two masters
            out.append(Finding("second_master", "fault" if active else "warning",
                               f"{self.counts['second_master']} frame(s) with the rig's own "
                               "IDs from another sender on the bus (a second controller?)"))
        n = self._delta("kernel_drops", health)
        if n:
            self.counts["kernel_drops"] += n
            out.append(Finding("kernel_drops", "warning",
                               f"the kernel dropped {n} frame(s) for the rig's socket; "
                               f"{self.counts['kernel_drops']} so far"))
        # staleness: which frames are stale now (kept up to date in every state)
        stale = set()
        for name, (age, limit) in ages.items():
            if age is None or not age <= limit:
                stale.add(name)
                if active:
                    age_txt = "never received" if age is None or age == float("inf") else f"age {age * 1000:.1f} ms"
                    out.append(Finding(f"stale:{name}", "fault",
                                       f"frame {name} stale ({age_txt} > limit {limit * 1000:.1f} ms)"))
        aged = self._aged
        if ages.keys() != aged:         # (the usual case: the same frames every cycle)
            for name in sorted(aged.difference(ages)):
                stale.add(name)         # judged before, not now: as good as never received
                if active:
                    out.append(Finding(f"stale:{name}", "fault",
                                       f"frame {name} stale (no longer aged by the caller)"))
            aged.update(ages)
        self._set_stale(stale)
        if not active:
            self._since.clear()
            return out
        out += self._amplifiers(t, meas, last_cmd, enabled)
        out += self._plausible(t, meas)
        return out

    @staticmethod
    def _reasons(rej) -> str:
        if isinstance(rej, dict):
            return ", ".join(f"{k}: {v}" for k, v in sorted(rej.items()) if v) or "no reason given"
        return "no reason given"

    def _amplifiers(self, t: float, meas: dict, last_cmd: dict, enabled: dict) -> list[Finding]:
        out = []
        cfg, b, stale, since = self.cfg, self.bits, self._stale_sig, self._since
        down, en_bit = self._down_mask, b["enabled"]
        tracking, frac = cfg.tracking_ms > 0, cfg.tracking_frac
        for amp, skey, tk, akey, floor, en_key, track_key in self._amps:
            if skey in stale:
                continue
            st = meas.get(skey)
            v = status_value(st)        # (None too: a live amplifier of unknown state)
            if v is None:
                out.append(Finding(f"amp:{amp}", "fault", f"amplifier {amp} status {st!r} is "
                                                          "not a status nibble"))
                continue
            st = v
            on = enabled.get(amp)
            if st & down:
                what = ("tripped: hardware protection" if st & b["tripped"] else
                        "dropped torque: device watchdog" if st & b["watchdog"] else
                        "reports a fault")
                out.append(Finding(f"amp:{amp}", "fault", f"amplifier {amp} {what} (status 0x{st:x})"))
            elif on and not st & en_bit:
                if self._persist(en_key, True, t, cfg.arm_timeout_ms / 1000.0):
                    out.append(Finding(f"amp:{amp}", "fault",
                                       f"amplifier {amp} not enabled (status 0x{st:x})"))
                continue
            elif since and en_key in since:     # (_persist(en_key, False, ...))
                del since[en_key]
            # torque feedback follows the command
            if not tracking or not on:
                continue
            act, cmd = meas.get(akey), last_cmd.get(tk)
            if act is None or cmd is None or akey in stale:
                continue
            if abs(act - cmd) > floor + frac * abs(cmd):
                if self._persist(track_key, True, t, cfg.tracking_ms / 1000.0):
                    out.append(Finding(track_key, "fault",
                                       f"{tk}_act = {act:.4g} N m does not follow the command "
                                       f"{cmd:.4g} N m"))
            elif since and track_key in since:
                del since[track_key]
        return out

    def _plausible(self, t: float, meas: dict) -> list[Finding]:
        out = []
        cfg = self.cfg
        stale, since = self._stale_sig, self._since
        tol0, frac = cfg.plausibility_tol_rad_s, cfg.plausibility_frac
        for shaft, enc, ratio, key in self._plaus:
            a, e = meas.get(shaft), meas.get(enc)
            if a is None or e is None or shaft in stale or enc in stale:   # signal_ok
                if since:
                    since.pop(key, None)
                continue
            a, e = float(a), float(e) / ratio
            aa, ae = abs(a), abs(e)
            bad = abs(a - e) > tol0 + frac * (aa if aa > ae else ae)
            if (bad or since) and self._persist(key, bad, t, cfg.plausibility_ms / 1000.0):
                out.append(Finding(key, "fault", f"{shaft} = {a:.4g} rad/s implausible: {enc} "
                                                 f"says {e:.4g} rad/s at the shaft (stuck sensor?)"))
        return out
