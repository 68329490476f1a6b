"""Controller gains from configs/controllers.yaml, typed and range-checked.

Why a reader of its own: the gains are retuned often and by hand; a typo or a value in
the wrong unit must stop the program with FILE:LINE: KEY, never run a loop with a default
the operator did not mean. The YAML goes through plant/config.py (safe loading, unknown
keys refused); ``Gains.source_text`` keeps the file as read so a log can embed it.

One section per controller (the names are the keys of configs/controllers.yaml):
ratio, clamping, slip, speed, load, and the vehicle emulation's driver and road_load
(optional: a file without them, such as an older log's, gets the defaults below).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from plant.config import ConfigError, Section, config_path, load_yaml, loads_yaml

from controllers.pid import PIDGains

__all__ = ["Gains", "RatioGains", "ClampingGains", "SlipGains", "SpeedGains", "LoadGains",
           "DriverGains", "RoadLoadGains", "load_gains", "default_path", "ConfigError"]

INF = math.inf


def default_path() -> Path:
    """The default gains: controllers.yaml of the configuration directory
    (plant.config.config_dir)."""
    return config_path("controllers.yaml")


@dataclass(frozen=True)
class RatioGains:
    """controllers/ratio.py: PID on theta_mp -> T_mp, rate-limited ratio reference."""
    kp: float            # N m/rad
    ki: float            # N m/(rad s)
    kd: float            # N m s/rad, on (omega_mp_ref - omega_mp)
    tau_d: float         # s
    T_mp_max: float      # N m
    T_mp_rate: float     # N m/s
    ff_viscous: float    # N m s/rad, times omega_mp_ref
    ff_coulomb: float    # N m, in the direction of omega_mp_ref
    ff_eps: float        # rad/s, |omega_mp_ref| at which the Coulomb term is complete
    shift_rate_max: float  # m/s, cap on the setpoint shift_rate (primary sheave speed)
    trim_rate: float     # 1/s, integral trim of theta_mp_ref on r_g_ref - r_g_est (0 = off)
    trim_max: float      # -, largest trim, in ratio
    trim_band_in: float = 0.0   # -, relative ratio error at which the trim rests ...
    trim_band_out: float = 0.0  # -, ... and at which it runs again (0, 0: always on)
    trim_rate_shift: float = 0.0  # 1/s, trim rate while the reference moves (0 = off)
    hold_band: float = 0.0      # rad, |theta_mp error| to enter the hold mode (0 = off)
    hold_exit: float = 0.0      # rad, |theta_mp error| that re-engages the PID
    hold_delay: float = 0.2     # s, reference constant this long before a hold
    hold_tau: float = 0.5       # s, time constant of the T_mp decay in the hold

    @classmethod
    def from_section(cls, sec: Section) -> "RatioGains":
        g = cls(kp=sec.number("kp", unit="N m/rad", min=0.0),
                ki=sec.number("ki", unit="N m/(rad s)", min=0.0),
                kd=sec.number("kd", unit="N m s/rad", min=0.0),
                tau_d=sec.number("tau_d", unit="s", min=0.0, max=1.0),
                T_mp_max=sec.number("T_mp_max", unit="N m", positive=True, max=10.0),
                T_mp_rate=sec.number("T_mp_rate", unit="N m/s", positive=True),
                ff_viscous=sec.number("ff_viscous", unit="N m s/rad", min=0.0),
                ff_coulomb=sec.number("ff_coulomb", unit="N m", min=0.0, max=5.0),
                ff_eps=sec.number("ff_eps", unit="rad/s", positive=True),
                shift_rate_max=sec.number("shift_rate_max", unit="m/s", positive=True,
                                          max=0.1),
                trim_rate=sec.number("trim_rate", unit="1/s", min=0.0, max=20.0),
                trim_max=sec.number("trim_max", unit="-", min=0.0, max=0.2),
                trim_band_in=sec.number("trim_band_in", unit="-", min=0.0, max=0.05,
                                        default=0.0),
                trim_band_out=sec.number("trim_band_out", unit="-", min=0.0, max=0.05,
                                         default=0.0),
                trim_rate_shift=sec.number("trim_rate_shift", unit="1/s", min=0.0,
                                           max=20.0, default=0.0),
                hold_band=sec.number("hold_band", unit="rad", min=0.0, max=50.0,
                                     default=0.0),
                hold_exit=sec.number("hold_exit", unit="rad", min=0.0, max=50.0,
                                     default=0.0),
                hold_delay=sec.number("hold_delay", unit="s", min=0.0, max=10.0,
                                      default=0.2),
                hold_tau=sec.number("hold_tau", unit="s", min=0.0, max=60.0, default=0.5))
        if g.trim_band_out < g.trim_band_in:
            raise sec.error("trim_band_out", f"must be at least trim_band_in "
                            f"({g.trim_band_in:g})")
        if g.hold_band > 0.0 and g.hold_exit < g.hold_band:
            raise sec.error("hold_exit", f"must be at least hold_band ({g.hold_band:g} rad)")
        sec.done()
        return g

    def pid(self) -> PIDGains:
        return PIDGains(kp=self.kp, ki=self.ki, kd=self.kd, tau_d=self.tau_d,
                        u_min=-self.T_mp_max, u_max=self.T_mp_max, rate_max=self.T_mp_rate)


@dataclass(frozen=True)
class ClampingGains:
    """controllers/clamping.py: open-loop T_ms + velocity feedback + friction ff."""
    K_v: float           # N m s/rad, T_ms += K_v (omega_ms_ref - omega_ms)
    fb_margin: float     # rad/s, that term >= -K_v (|omega_ms_ref| + fb_margin)
    T_fric: float        # N m, Coulomb friction ff in the direction of omega_ms_ref
    fric_eps: float      # rad/s, |omega_ms_ref| at which the friction ff is complete
    T_ms_min: float      # N m, least command (keeps the belt clamped)
    T_ms_max: float      # N m
    rise: float          # N m/s, rate at which the base torque may rise
    fall: float          # N m/s, rate at which the base torque may fall
    T_fric_ramp: float = 0.0   # N m, friction ff while the open-loop base torque ramps
    ramp_eps: float = 0.1      # N m/s, base-torque rate at which that ff is complete

    @classmethod
    def from_section(cls, sec: Section) -> "ClampingGains":
        g = cls(K_v=sec.number("K_v", unit="N m s/rad", min=0.0, max=1.0),
                fb_margin=sec.number("fb_margin", unit="rad/s", min=0.0, max=1000.0),
                T_fric=sec.number("T_fric", unit="N m", min=0.0, max=0.6),
                fric_eps=sec.number("fric_eps", unit="rad/s", positive=True),
                T_ms_min=sec.number("T_ms_min", unit="N m", min=0.0, max=0.6),
                T_ms_max=sec.number("T_ms_max", unit="N m", positive=True, max=2.0),
                rise=sec.number("rise", unit="N m/s", positive=True),
                fall=sec.number("fall", unit="N m/s", positive=True),
                T_fric_ramp=sec.number("T_fric_ramp", unit="N m", min=0.0, max=0.6,
                                       default=0.0),
                ramp_eps=sec.number("ramp_eps", unit="N m/s", positive=True, default=0.1))
        if g.T_ms_min >= g.T_ms_max:
            raise sec.error("T_ms_min", f"must be below T_ms_max ({g.T_ms_max:g} N m)")
        sec.done()
        return g


TORQUE_SOURCES = ("sensor", "setpoint", "max")


@dataclass(frozen=True)
class SlipGains:
    """controllers/slip.py: clamping mode 'slip' (PI on nu around a torque feed-forward)."""
    crossover_hz: float  # Hz, slip loop crossover (integral action, scheduled on mu/mu')
    kp_rel: float        # -, proportional part as a loop gain (kp mu/mu'): small at 6.9 Hz
    up_factor: float     # -, the PI acts this much faster while nu > nu_ref (clamp up fast)
    g_min: float         # -, bounds of the scheduling variable g = mu/mu' ...
    g_max: float         # -, ... and the slip reference is limited to where g <= g_max
    u_min: float         # -, least relative correction (T_ms >= (1 + u_min) T_base)
    u_max: float         # -, largest relative correction
    fall: float          # N m/s, fastest decrease of T_ms the slip loop may ask
    safety_factor: float  # -, feed-forward F_s = sf T_s cos(beta) / (2 mu_max R_s)
    torque_source: str   # sensor | setpoint | max: where the T_s estimate comes from
    tau_T: float         # s, low-pass of the torque estimate
    tau_nu: float        # s, low-pass of the slip estimate
    notch_hz: float      # Hz, notch on the correction (0 = off): 6.9 Hz resonance
    notch_q: float       # -, notch quality (width f0/q)
    F_s_min: float       # N, clamping force floor in slip mode
    nu_ref_max: float    # -, the slip reference is clamped to [0, nu_ref_max]
    nu_gross: float      # -, gross-slip guard: above this T_ms jumps to open loop
    nu_release: float    # -, guard released once nu stays below this ...
    hold_time: float     # s, ... for this long
    omega_p_min: float   # rad/s, below this slip control hands back to open loop
    omega_p_hyst: float  # rad/s, it takes over again above omega_p_min + hyst
    nu_band: float = 0.0   # -, slip error deadband of the PI (stick-slip hunting; 0 = off)
    t_pred: float = 0.0    # s, the guard also fires when nu + t_pred dnu/dt > nu_gross
    tau_dnu: float = 0.02  # s, low-pass of the slip rate dnu/dt

    @classmethod
    def from_section(cls, sec: Section) -> "SlipGains":
        g = cls(crossover_hz=sec.number("crossover_hz", unit="Hz", positive=True, max=5.0),
                kp_rel=sec.number("kp_rel", unit="-", min=0.0, max=1.0),
                up_factor=sec.number("up_factor", unit="-", min=1.0, max=10.0),
                g_min=sec.number("g_min", unit="-", positive=True, max=1.0),
                g_max=sec.number("g_max", unit="-", positive=True, max=1.0),
                u_min=sec.number("u_min", unit="-", min=-0.95, max=0.0),
                u_max=sec.number("u_max", unit="-", min=0.0, max=10.0),
                fall=sec.number("fall", unit="N m/s", positive=True),
                safety_factor=sec.number("safety_factor", unit="-", min=0.5, max=5.0),
                torque_source=sec.string("torque_source", choices=TORQUE_SOURCES),
                tau_T=sec.number("tau_T", unit="s", min=0.0, max=1.0),
                tau_nu=sec.number("tau_nu", unit="s", min=0.0, max=0.1),
                notch_hz=sec.number("notch_hz", unit="Hz", min=0.0, max=400.0),
                notch_q=sec.number("notch_q", unit="-", positive=True, max=20.0),
                F_s_min=sec.number("F_s_min", unit="N", min=0.0, max=30000.0),
                nu_ref_max=sec.number("nu_ref_max", unit="-", positive=True, max=0.1),
                nu_gross=sec.number("nu_gross", unit="-", positive=True, max=0.2),
                nu_release=sec.number("nu_release", unit="-", positive=True, max=0.2),
                hold_time=sec.number("hold_time", unit="s", min=0.0, max=60.0),
                omega_p_min=sec.number("omega_p_min", unit="rad/s", positive=True),
                omega_p_hyst=sec.number("omega_p_hyst", unit="rad/s", min=0.0),
                nu_band=sec.number("nu_band", unit="-", min=0.0, max=0.005, default=0.0),
                t_pred=sec.number("t_pred", unit="s", min=0.0, max=0.5, default=0.0),
                tau_dnu=sec.number("tau_dnu", unit="s", min=0.0, max=0.5, default=0.02))
        if g.g_min >= g.g_max:
            raise sec.error("g_min", f"must be below g_max ({g.g_max:g})")
        if g.nu_ref_max >= g.nu_gross:
            raise sec.error("nu_ref_max", f"must be below nu_gross ({g.nu_gross:g})")
        if g.nu_release >= g.nu_gross:
            raise sec.error("nu_release", f"must be below nu_gross ({g.nu_gross:g})")
        sec.done()
        return g

    def pid(self) -> PIDGains:
        """The PI on the scaled error e/g (g = mu/mu'): its loop gain is kp_rel + w_c/s.

        error = nu - nu_ref: more slip than wanted -> more clamping (positive u)."""
        return PIDGains(kp=self.kp_rel, ki=2.0 * math.pi * self.crossover_hz,
                        u_min=self.u_min, u_max=self.u_max)


@dataclass(frozen=True)
class SpeedGains:
    """controllers/speed.py: PI omega_p -> T_d with a load feed-forward."""
    kp: float            # N m s/rad, on the motor speed omega_d (collocated)
    ki: float            # N m/rad, on the primary speed omega_p
    T_d_max: float       # N m
    T_d_rate: float      # N m/s
    omega_p_rate: float  # rad/s^2, ramp of the speed reference
    load_ff: float       # -, T_d += load_ff r_g T_load (eq 17 with the ramped load)
    accel_ff: float = 0.0  # -, T_d += accel_ff J(r_g) domega_ref/dt (0: off)

    @classmethod
    def from_section(cls, sec: Section) -> "SpeedGains":
        g = cls(kp=sec.number("kp", unit="N m s/rad", min=0.0),
                ki=sec.number("ki", unit="N m/rad", min=0.0),
                T_d_max=sec.number("T_d_max", unit="N m", positive=True, max=267.0),
                T_d_rate=sec.number("T_d_rate", unit="N m/s", positive=True),
                omega_p_rate=sec.number("omega_p_rate", unit="rad/s^2", positive=True),
                load_ff=sec.number("load_ff", unit="-", min=0.0, max=1.5),
                accel_ff=sec.number("accel_ff", unit="-", min=0.0, max=1.5, default=0.0))
        sec.done()
        return g

    def pid(self) -> PIDGains:
        """The integral part (on omega_p); the proportional part acts on omega_d
        (controllers/speed.py)."""
        return PIDGains(kp=0.0, ki=self.ki, u_min=-self.T_d_max, u_max=self.T_d_max,
                        rate_max=self.T_d_rate)


@dataclass(frozen=True)
class LoadGains:
    """controllers/speed.py: T_load setpoint (secondary shaft) -> load motor torque T_l."""
    T_load_rate: float   # N m/s at the secondary shaft, ramp of the load setpoint
    T_l_max: float       # N m at the load motor

    @classmethod
    def from_section(cls, sec: Section) -> "LoadGains":
        g = cls(T_load_rate=sec.number("T_load_rate", unit="N m/s", positive=True),
                T_l_max=sec.number("T_l_max", unit="N m", positive=True, max=267.0))
        sec.done()
        return g


@dataclass(frozen=True)
class DriverGains:
    """controllers/road_load.py Driver: PI on vehicle speed -> force at the wheels -> T_d."""
    kp: float = 2500.0       # N s/m
    ki: float = 1500.0       # N/m
    F_max: float = 10000.0   # N, largest demanded force either way (drive or brake)
    F_hold: float = 1500.0   # N, brake force of a standing vehicle
    eta_ff: float = 0.95     # -, transmission efficiency the feed-forward divides by
    T_d_rate: float = 3000.0  # N m/s, rate of the driving torque

    @classmethod
    def from_section(cls, sec: Section) -> "DriverGains":
        d = cls()
        g = cls(kp=sec.number("kp", unit="N s/m", min=0.0, default=d.kp),
                ki=sec.number("ki", unit="N/m", min=0.0, default=d.ki),
                F_max=sec.number("F_max", unit="N", positive=True, max=1e5, default=d.F_max),
                F_hold=sec.number("F_hold", unit="N", min=0.0, max=1e5, default=d.F_hold),
                eta_ff=sec.number("eta_ff", unit="-", min=0.5, max=1.0, default=d.eta_ff),
                T_d_rate=sec.number("T_d_rate", unit="N m/s", positive=True,
                                    default=d.T_d_rate))
        sec.done()
        return g


@dataclass(frozen=True)
class RoadLoadGains:
    """controllers/road_load.py RoadLoad: the load motor holds the shaft on the virtual
    vehicle (speed loop at the secondary shaft) with the measured torque fed forward."""
    kp: float = 6.0          # N m s/rad, on the load motor's speed (at the secondary shaft)
    ki: float = 60.0         # N m/rad, on the secondary shaft speed
    tau_ff: float = 0.01     # s, each of the two low-passes on the fed-forward torque
    v_eps: float = 0.1       # m/s, the driver's road-load feed-forward at standstill

    @classmethod
    def from_section(cls, sec: Section) -> "RoadLoadGains":
        d = cls()
        g = cls(kp=sec.number("kp", unit="N m s/rad", min=0.0, default=d.kp),
                ki=sec.number("ki", unit="N m/rad", min=0.0, default=d.ki),
                tau_ff=sec.number("tau_ff", unit="s", min=0.0, max=1.0, default=d.tau_ff),
                v_eps=sec.number("v_eps", unit="m/s", positive=True, max=2.0, default=d.v_eps))
        sec.done()
        return g


@dataclass(frozen=True)
class Gains:
    """All controller gains; ``source_text`` is the YAML as read (for the log)."""
    ratio: RatioGains
    clamping: ClampingGains
    slip: SlipGains
    speed: SpeedGains
    load: LoadGains
    driver: DriverGains = DriverGains()
    road_load: RoadLoadGains = RoadLoadGains()
    source_text: str = field(default="", repr=False, compare=False)
    path: str = ""

    @classmethod
    def from_text(cls, text: str, path: str = "<controllers.yaml>") -> "Gains":
        """Gains from YAML text; ``path`` only names it in messages. ConfigError on bad input."""
        root = Section(loads_yaml(text, path), path)
        g = cls(ratio=RatioGains.from_section(root.section("ratio")),
                clamping=ClampingGains.from_section(root.section("clamping")),
                slip=SlipGains.from_section(root.section("slip")),
                speed=SpeedGains.from_section(root.section("speed")),
                load=LoadGains.from_section(root.section("load")),
                driver=DriverGains.from_section(root.section("driver", default_empty=True)),
                road_load=RoadLoadGains.from_section(root.section("road_load",
                                                                  default_empty=True)),
                source_text=text, path=path)
        root.done()
        return g


def load_gains(path: str | Path | None = None) -> Gains:
    """Read configs/controllers.yaml (or ``path``); ConfigError names FILE:LINE: KEY."""
    path = Path(path) if path is not None else default_path()
    load_yaml(path)                              # file errors become ConfigError there
    return Gains.from_text(path.read_text(encoding="utf-8"), str(path))
