"""configs/rig.yaml, read once: each section by the module that owns it.

bus + frames -> rig/can/config.py; loop -> rig/rt.py; limits, watchdogs, safe_stop ->
rig/safety; sim -> rig/sim/devices.py. A top-level key nobody reads is an error.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from plant.config import ConfigError, Section
from rig.can.config import CanConfig, default_config_path
from rig.rt import LoopConfig
from rig.safety.limits import Limits
from rig.safety.settings import SafeStopConfig, WatchdogConfig
from rig.sim.devices import SimConfig



@dataclass(frozen=True)
class RigConfig:
    path: str
    text: str
    can: CanConfig
    loop: LoopConfig
    limits: Limits
    watchdogs: WatchdogConfig
    safe_stop: SafeStopConfig
    sim: SimConfig


def load_rig_config(path: str | Path | None = None) -> RigConfig:
    path = Path(path) if path else default_config_path()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", str(path)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"cannot read: not UTF-8 text ({exc.reason} at byte {exc.start})",
                          str(path)) from None
    root = Section.from_text(text, str(path))
    cfg = RigConfig(
        path=str(path), text=text,
        can=CanConfig.from_section(root),
        loop=LoopConfig.from_section(root.section("loop", default_empty=True)),
        limits=Limits.from_section(root.section("limits")),
        watchdogs=WatchdogConfig.from_section(root.section("watchdogs")),
        safe_stop=SafeStopConfig.from_section(root.section("safe_stop")),
        sim=SimConfig.from_section(root.section("sim", default_empty=True)),
    )
    root.done()
    _check_stop(cfg, root)
    return cfg


def _check_stop(cfg: RigConfig, root: Section) -> None:
    """The safe stop must be able to do what it is configured to: hold the clamping it
    names (within the T_ms limit, which would clamp it) and ramp the largest torque the
    limits allow to zero before its timeout releases the clamping anyway."""
    ss, sec = cfg.safe_stop, root.section("safe_stop")
    t_ms = cfg.limits.bands["T_ms"].soft
    if ss.hold_T_ms > t_ms:
        raise sec.error("hold_T_ms", f"{ss.hold_T_ms:g} N m is above the T_ms limit of "
                                     f"{t_ms:g} N m (limits.T_ms), which would clamp it")
    worst = max(cfg.limits.bands[k].soft for k in ("T_d", "T_l"))
    ramp_s = worst / ss.torque_ramp_Nm_per_s
    if ramp_s >= ss.timeout_s:
        raise sec.error("torque_ramp_Nm_per_s", f"{ss.torque_ramp_Nm_per_s:g} N m/s takes "
                        f"{ramp_s:.3g} s to ramp {worst:g} N m (limits.T_d, T_l) to zero: not "
                        f"within timeout_s = {ss.timeout_s:g} s, after which the clamping is "
                        f"released anyway")
