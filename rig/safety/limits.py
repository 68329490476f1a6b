"""Soft and hard limits of the rig (configs/rig.yaml ``limits:``).

Soft limits shape what the rig does: a command over its soft limit is clamped (and the
supervisor warns once per episode); a measurement or estimate over its soft limit is a
warning. Hard limits end the run: a measurement or estimate over its hard limit starts
the safe stop. All values are magnitudes (the limit applies to |x|), SI units.

Channels and what they limit (command key / measured key):
  T_mp, T_ms [N m]  servo torque references / T_mp_act, T_ms_act
  T_d, T_l   [N m]  inverter torque references / T_d_act, T_l_act
  omega_p, omega_s, omega_d, omega_l [rad/s]  speeds (setpoint omega_p is checked too)
  F_s        [N]    estimated secondary clamping force (estimate F_s_est)
  nu         [-]    slip estimate, judged only while |omega_p| >= nu.omega_min
  power      [W]    |T_d omega_d|, |T_l omega_l| (commands clamped with the measured speed)
  r_g        [-]    ratio range a sequence may command: clamped to [min, max]
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from plant.config import ConfigError, Section

__all__ = ["Band", "Limits", "Exceeded", "Clamped", "ConfigError"]

# channel -> (unit, measured key or None, estimate key or None)
_CHANNELS = {
    "T_mp": ("N m", "T_mp_act", None),
    "T_ms": ("N m", "T_ms_act", None),
    "T_d": ("N m", "T_d_act", None),
    "T_l": ("N m", "T_l_act", None),
    "omega_p": ("rad/s", "omega_p", None),
    "omega_s": ("rad/s", "omega_s", None),
    "omega_d": ("rad/s", "omega_d", None),
    "omega_l": ("rad/s", "omega_l", None),
    "F_s": ("N", None, "F_s_est"),
    "nu": ("-", None, "nu"),
    "power": ("W", None, None),
}
# Commands (and setpoints) clamped symmetrically to +-soft.
_COMMAND_KEYS = ("T_mp", "T_ms", "T_d", "T_l", "omega_p")
# power is |torque * speed| of each motor: (torque command, measured torque, speed key)
_POWER = (("T_d", "T_d_act", "omega_d"), ("T_l", "T_l_act", "omega_l"))
NU_OMEGA_MIN_DEFAULT = 10.0  # rad/s: below this primary speed slip is not judged


@dataclass(frozen=True)
class Band:
    """One channel's soft and hard magnitude limits, soft <= hard."""
    soft: float
    hard: float
    unit: str


@dataclass(frozen=True)
class Clamped:
    """A command that was clamped: the key, what was asked and what is sent."""
    key: str
    asked: float
    sent: float
    limit: float
    what: str = "soft limit"

    def text(self) -> str:
        return f"{self.key} clamped from {self.asked:.6g} to {self.sent:.6g} ({self.what} {self.limit:g})"


@dataclass(frozen=True)
class Exceeded:
    """A measurement or estimate over a limit: name, value, limit, 'soft' or 'hard'."""
    name: str
    value: float
    limit: float
    kind: str
    unit: str = ""

    def text(self) -> str:
        u = f" {self.unit}" if self.unit and self.unit != "-" else ""
        return f"{self.name} = {self.value:.6g}{u} over its {self.kind} limit {self.limit:g}{u}"


class Limits:
    """The limits section, read once; pure methods, no state (episodes live in the supervisor)."""

    def __init__(self, bands: dict[str, Band], r_g_min: float, r_g_max: float,
                 nu_omega_min: float = NU_OMEGA_MIN_DEFAULT):
        self.bands = dict(bands)
        self.r_g_min, self.r_g_max = r_g_min, r_g_max
        self.nu_omega_min = nu_omega_min
        # the per-cycle checks, prepared once: (name, in meas?, key, band)
        self._checks = tuple((name, mkey is not None, mkey or ekey, self.bands[name])
                             for name, (unit, mkey, ekey) in _CHANNELS.items() if name != "power")
        # the per-cycle clamp, prepared once: (command key, soft limit, its motor's speed key)
        speed = {key: wkey for key, _, wkey in _POWER}
        self._clamps = tuple((key, self.bands[key].soft, speed.get(key)) for key in _COMMAND_KEYS)
        self._within = _within_source(self)
        namespace: dict = {}
        exec(compile(self._within, "<limits within>", "exec"), namespace)  # noqa: S102
        self.within = namespace["within"]

    @classmethod
    def from_section(cls, sec: Section) -> "Limits":
        """Read ``limits:``; every channel is required, unknown keys are refused."""
        bands: dict[str, Band] = {}
        nu_omega_min = NU_OMEGA_MIN_DEFAULT
        for name, (unit, _, _) in _CHANNELS.items():
            s = sec.section(name)
            soft = s.number("soft", unit=unit, min=0, positive=True)
            hard = s.number("hard", unit=unit, min=0, positive=True)
            if hard < soft:
                raise s.error("hard", f"hard limit {hard:g} is below the soft limit {soft:g}")
            if name == "nu":
                nu_omega_min = s.number("omega_min", unit="rad/s", min=0,
                                        default=NU_OMEGA_MIN_DEFAULT)
            s.done()
            bands[name] = Band(soft, hard, unit)
        r = sec.section("r_g")
        lo = r.number("min", min=0, positive=True)
        hi = r.number("max", min=0, positive=True)
        if hi <= lo:
            raise r.error("max", f"max {hi:g} must exceed min {lo:g}")
        r.done()
        sec.done()
        return cls(bands, lo, hi, nu_omega_min)

    # -- commands -------------------------------------------------------------------
    def clamp(self, cmd: dict, meas: dict | None = None) -> tuple[dict, list[Clamped]]:
        """Clamp a command/setpoint dict to the soft limits; returns (new dict, what was clamped).

        Torque and speed keys are clamped to +-soft, r_g to [min, max]; with ``meas`` the
        motor torque commands are further limited so |T omega| <= power.soft (W). Keys
        without a limit pass unchanged; the input dict is not modified.
        """
        out = dict(cmd)
        return out, self.clamp_into(out, meas)

    def clamp_into(self, out: dict, meas: dict | None = None) -> list[Clamped]:
        """``clamp`` on ``out`` itself (the caller's fresh dict): what was clamped."""
        clamped: list[Clamped] = []
        p_soft = self.bands["power"].soft
        for key, soft, wkey in self._clamps:
            asked = out.get(key)
            if asked is None:
                continue
            lim = soft
            w = abs(float(meas.get(wkey) or 0.0)) if meas and wkey is not None else 0.0
            if w > 0.0 and p_soft / w < lim:
                lim = p_soft / w
            if type(asked) is float and -lim <= asked <= lim:
                continue                        # (the usual case: nothing to clamp)
            shown, what = soft, "soft limit"
            if lim != soft:
                shown, what = p_soft, f"power soft limit at {w:.4g} rad/s, W:"
            v = float(asked)
            if not math.isfinite(v):
                _put(out, clamped, key, 0.0, lim, "not a number, sent 0; soft limit")
            elif v > lim or v < -lim or v != asked:
                _put(out, clamped, key, lim if v > lim else (-lim if v < -lim else v), shown,
                     what)
        if "r_g" in out and out["r_g"] is not None:
            v = float(out["r_g"])
            _put(out, clamped, "r_g", min(max(v, self.r_g_min), self.r_g_max),
                 self.r_g_max if v > self.r_g_max else self.r_g_min,
                 "ratio max" if v > self.r_g_max else "ratio min")
        return clamped

    def setpoint_error(self, key: str, value: float) -> str | None:
        """Why a sequence setpoint is out of range (None when fine): r_g, omega_p, T_ms."""
        if key == "r_g" and not self.r_g_min <= value <= self.r_g_max:
            return f"r_g = {value:g} outside the ratio range [{self.r_g_min:g}, {self.r_g_max:g}]"
        if key in self.bands and key in _COMMAND_KEYS and abs(value) > self.bands[key].soft:
            b = self.bands[key]
            return f"{key} = {value:g} {b.unit} over its soft limit {b.soft:g} {b.unit}"
        return None

    # -- measurements -----------------------------------------------------------------
    def exceeded(self, meas: dict, est: dict | None = None) -> list[Exceeded]:
        """Every soft and hard limit a measurement/estimate is over (hard ones included once).

        A value missing from the dicts (or None) is not judged: staleness is the
        watchdogs' job. Slip is judged only while |omega_p| >= nu_omega_min.
        """
        est = est or {}
        if self.within(meas, est):              # (the usual case: nothing over a limit)
            return []
        out: list[Exceeded] = []
        for name, in_meas, key, band in self._checks:
            value = meas.get(key) if in_meas else est.get(key)
            if value is None or abs(value) <= band.soft:   # (NaN fails <=: judged below)
                continue
            if name == "nu":
                w = meas.get("omega_p")
                if w is None or abs(w) < self.nu_omega_min:
                    continue
            self._judge(out, name, float(value), band)
        pb = self.bands["power"]
        for _, tkey, wkey in _POWER:
            T, w = meas.get(tkey), meas.get(wkey)
            if T is not None and w is not None and not abs(T * w) <= pb.soft:
                self._judge(out, f"power_{tkey[2]}", float(T) * float(w), pb)
        return out

    def hard_violations(self, meas: dict, est: dict | None = None) -> list[Exceeded]:
        """Only the hard-limit violations: each one starts the safe stop."""
        return [e for e in self.exceeded(meas, est) if e.kind == "hard"]

    @staticmethod
    def _judge(out: list, name: str, value: float, band: Band) -> None:
        a = abs(value)
        if a != a:  # NaN: a broken estimate is as bad as an excessive one
            out.append(Exceeded(name, value, band.hard, "hard", band.unit))
        elif a > band.hard:
            out.append(Exceeded(name, value, band.hard, "hard", band.unit))
        elif a > band.soft:
            out.append(Exceeded(name, value, band.soft, "soft", band.unit))


def _put(out: dict, clamped: list, key: str, value: float, limit: float, what: str) -> None:
    """A clamp of ``out[key]`` to ``value``, recorded in ``clamped`` (when it changes it)."""
    if value != out[key]:
        clamped.append(Clamped(key, float(out[key]), value, limit, what))
        out[key] = value


def _within_source(limits: Limits) -> str:
    """Source of ``within(meas, est) -> bool``: True when no value ``exceeded`` judges is
    over its soft limit (then it has nothing to report), False when one may be (NaN
    included; ``exceeded`` then judges them all). One straight line per check, the soft
    limits as literals: the check every cycle makes."""
    def lit(x: float) -> str:
        return repr(float(x)) if math.isfinite(x) else "1e999"     # (inf: no limit)

    # (a key missing from the dicts: KeyError, False, and exceeded() reads with .get)
    lines = ["def within(meas, est):", "  try:"]
    for name, in_meas, key, band in limits._checks:
        soft = lit(band.soft)
        lines.append(f"    v = {'meas' if in_meas else 'est'}[{key!r}]")
        lines.append(f"    if v is not None and not -{soft} <= v <= {soft}: return False")
    soft = lit(limits.bands["power"].soft)
    for _, tkey, wkey in _POWER:
        lines.append(f"    T, w = meas[{tkey!r}], meas[{wkey!r}]")
        lines.append(f"    if T is not None and w is not None and not -{soft} <= T * w <= {soft}:"
                     " return False")
    lines.append("  except KeyError:")
    lines.append("    return False")
    lines.append("  return True")
    return "\n".join(lines) + "\n"
