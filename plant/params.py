"""Typed, validated plant parameters from configs/plant/empact.yaml.

Why: every number of the model has one home (the YAML), one unit (SI) and a named
provenance (paper, derived, estimate), so a reviewer can tell a paper figure from a guess,
and a typo or a value in the wrong unit stops the program with FILE:LINE: KEY.

Each parameter in the YAML is a mapping ``{value: X, unit: U, source: S, note: N}``; read it
with :func:`param`, which checks that ``unit`` is the SI unit the code expects (so
``unit: mm`` is refused rather than silently off by 1000), ``source`` is one of
paper|derived|estimate, ``value`` is in range, and nothing else is in the mapping.
Modules that own a section (plant/traction.py, plant/variator.py, plant/friction.py)
provide ``XParams.from_section(sec)`` and use the same :func:`param`; :func:`load_params`
calls them when their section is in the file.

Overlays. A file with a top-level ``overlay:`` section holds only some entries; the rest
come from the file its ``overlay.base`` names (``default``: :func:`default_path`; a
relative path is relative to the overlay; the base may itself be an overlay)::

    overlay:
      base: default
      note: "rig identify ... (what made these values)"
    traction:
      curves:
        MED:
          mu_max: {value: 0.052, unit: "1", source: fitted, note: "..."}

An overlay replaces whole entries and adds none (a key the base lacks is an error naming
the overlay's line); the merged tree is then read like any parameter file, so a value out
of range is refused with the overlay's FILE:LINE. ``source_text`` of parameters read from
an overlay is the merged file (plant/config.py's reader gives the same parameters from
it alone), so a log that attaches it replays without the base. :func:`with_values`
replaces entries of loaded parameters (a fit's trial values); :func:`overlay_text` writes
an overlay.
"""
from __future__ import annotations

import functools
import importlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from plant.config import (ConfigError, LineDict, LineList, Section, config_path, load_yaml,
                          loads_yaml, plain)

__all__ = ["SOURCES", "param", "Geometry", "Actuation", "Driveline", "Inertia", "Stiffness",
           "Damping", "PlantParams", "load_params", "default_path", "with_values", "entries",
           "overlay_text", "OVERLAY"]

# fitted = identified from rig logs (rig identify, docs/identification.md)
SOURCES = ("paper", "derived", "estimate", "fitted")
OVERLAY = "overlay"          # the top-level section that makes a file an overlay
_OVERLAY_DEPTH = 8           # overlays on overlays: more is a cycle


def default_path() -> Path:
    """The default plant parameters: plant/empact.yaml of the configuration directory
    (plant.config.config_dir)."""
    return config_path("plant", "empact.yaml")


def param(sec: Section, key: str, unit: str, *, min: float | None = None,
          max: float | None = None, positive: bool = False,
          choices: tuple | None = None) -> float:
    """One parameter ``{value, unit, source, note}`` of section ``sec``, as a float [unit]."""
    raw = sec.raw(key)
    if not isinstance(raw, dict):
        raise sec.error(key, "expected a mapping {value: ..., unit: ..., source: "
                             "paper|derived|estimate, note: ...}")
    entry = sec.section(key)
    got_unit = entry.raw("unit")
    if not isinstance(got_unit, str):
        got_unit = str(got_unit)
    if got_unit != unit:
        raise entry.error("unit", f"expected unit '{unit}', got '{got_unit}'")
    raw_value = entry.data.get("value")
    if isinstance(raw_value, str):                 # PyYAML reads 6.0e6 (no sign) as text
        try:
            entry.data["value"] = float(raw_value)
        except ValueError:
            pass
    value = entry.number("value", unit=unit, min=min, max=max, positive=positive)
    entry.string("source", choices=SOURCES)
    entry.string("note", default="")
    entry.done()
    if choices is not None and value not in choices:
        raise entry.error("value", f"must be one of {', '.join(f'{c:g}' for c in choices)}; "
                                   f"got {value:g}")
    return value


def _read(cls, sec: Section, specs: dict) -> Any:
    """Build dataclass ``cls`` from ``sec`` with specs {field: (unit, bounds dict)}."""
    values = {name: param(sec, name, unit, **bounds) for name, (unit, bounds) in specs.items()}
    sec.done()
    return cls(**values)


_POS = {"positive": True}
_SIGN = {"choices": (-1.0, 1.0)}
_NONNEG = {"min": 0.0}


@dataclass(frozen=True)
class Geometry:
    """Variator geometry of eqs 11-12 [m, rad]."""
    a: float       # shaft distance [m]
    R0: float      # running radius at r_g = 1 [m]
    L0: float      # belt length, L0 = 2 a + 2 pi R0 [m]
    beta: float    # pulley wedge angle [rad]

    SPECS = {"a": ("m", {"min": 0.05, "max": 0.5}), "R0": ("m", {"min": 0.01, "max": 0.2}),
             "L0": ("m", {"min": 0.1, "max": 2.0}), "beta": ("rad", {"min": 0.05, "max": 0.5})}

    @classmethod
    def from_section(cls, sec: Section) -> "Geometry":
        g = _read(cls, sec, cls.SPECS)
        L0 = 2 * g.a + 2 * math.pi * g.R0
        if abs(g.L0 - L0) > 1e-6:
            raise sec.error("L0", f"L0 = {g.L0:.9g} m but 2 a + 2 pi R0 = {L0:.9g} m "
                                  "(paper, below eq 11); they must agree within 1 um")
        g = replace(g, L0=L0)       # exactly, so that x_p = x_s = 0 is r_g = 1
        if 2 * g.R0 >= g.a:
            raise sec.error("R0", "2 R0 must be smaller than the shaft distance a")
        return g


@dataclass(frozen=True)
class Actuation:
    """Empact actuation chain (eqs 1-10) [-, m/rad]."""
    s: float                 # spindle pitch [m/rad]
    z: float                 # annulus/sun radius ratio [-]
    spindle_sign_p: float    # +1: primary spindle pitch +s (eq 9)
    spindle_sign_s: float    # -1: secondary spindle pitch -s (eq 10)
    axial_dir_s: float       # -1: secondary sheave closes in the negative global direction
    worm_ratio: float        # M_p turns per ratio-ring turn [-]
    planetary_ratio: float   # 16 [-]
    chain_ratio: float       # 4 [-]

    SPECS = {"s": ("m/rad", {"min": 1e-5, "max": 1e-2}), "z": ("1", {"min": 1.1, "max": 10.0}),
             "spindle_sign_p": ("1", _SIGN), "spindle_sign_s": ("1", _SIGN),
             "axial_dir_s": ("1", _SIGN), "worm_ratio": ("1", {"min": 1.0, "max": 200.0}),
             "planetary_ratio": ("1", {"min": 1.0, "max": 200.0}),
             "chain_ratio": ("1", {"min": 0.1, "max": 20.0})}

    @property
    def ms_ratio(self) -> float:
        """M_s turns per secondary-annulus turn (1:16 then 1:4 = 64)."""
        return self.planetary_ratio * self.chain_ratio

    @classmethod
    def from_section(cls, sec: Section) -> "Actuation":
        return _read(cls, sec, cls.SPECS)


@dataclass(frozen=True)
class Driveline:
    """Test set-up gears (Figure 2) [-]."""
    final_drive_ratio: float   # secondary shaft turns per driveshaft turn
    fixed_gear_ratio: float    # load motor turns per driveshaft turn

    SPECS = {"final_drive_ratio": ("1", {"min": 0.1, "max": 20.0}),
             "fixed_gear_ratio": ("1", {"min": 0.1, "max": 20.0})}

    @property
    def load_ratio(self) -> float:
        """theta_l per theta_s when the driveshaft is rigid: fixed_gear / final_drive."""
        return self.fixed_gear_ratio / self.final_drive_ratio

    @classmethod
    def from_section(cls, sec: Section) -> "Driveline":
        return _read(cls, sec, cls.SPECS)


_J = "kg m^2"


@dataclass(frozen=True)
class Inertia:
    """Rigid-body inertias of section 3.2 [kg m^2, kg]; every set has equal dimensions."""
    J_d: float          # driving motor rotor + torque converter pump side
    J_p: float          # primary shaft, both sheaves, turbine side, sun lp excluded
    J_s: float          # secondary shaft, both sheaves, final drive pinion
    J_l: float          # load motor rotor + fixed gear, at the load motor
    J_mp: float         # primary servo rotor (3.5 Nm brushed DC)
    J_ms: float         # secondary servo rotor (0.6 Nm brushless)
    J_planetary: float  # 1:16 planetary reduction, at its input (the servo)
    J_sprocket: float   # small sprocket and chain, at the planetary output
    J_worm: float       # worm shaft
    J_ring_p: float     # ratio ring: annulus rp with the worm gear
    J_ring_s: float     # secondary clamping ring: annulus rs with the large sprocket
    J_annulus: float    # annulus ls (meshes with the ratio ring)
    J_sun: float        # one sun gear
    J_spindle: float    # rotating spindle part on suns rp and ls
    J_planet: float     # one planet, about its own axis
    m_planet: float     # one planet [kg] (orbital motion)
    n_planets: float    # planets per set [-]
    r_sun: float        # sun pitch radius [m]; planet orbit r_sun (z + 1)/2
    J_carrier: float    # one combined carrier (two sets) per shaft
    m_sheave_p: float   # primary movable sheave [kg]
    m_sheave_s: float   # secondary movable sheave [kg]
    m_nut: float        # spindle nut with thrust bearing ring [kg]
    J_bend_p: float     # primary pulley bending (tilt) inertia
    J_bend_s: float     # secondary pulley bending (tilt) inertia

    SPECS = {**{k: (_J, {"min": 1e-8, "max": 10.0}) for k in (
        "J_d", "J_p", "J_s", "J_l", "J_mp", "J_ms", "J_planetary", "J_sprocket", "J_worm",
        "J_ring_p", "J_ring_s", "J_annulus", "J_sun", "J_spindle", "J_planet", "J_carrier",
        "J_bend_p", "J_bend_s")},
             "m_planet": ("kg", {"min": 0.0, "max": 10.0}),
             "n_planets": ("1", {"min": 1.0, "max": 12.0}),
             "r_sun": ("m", {"min": 0.005, "max": 0.2}),
             "m_sheave_p": ("kg", {"min": 0.05, "max": 20.0}),
             "m_sheave_s": ("kg", {"min": 0.05, "max": 20.0}),
             "m_nut": ("kg", {"min": 0.0, "max": 20.0})}

    @classmethod
    def from_section(cls, sec: Section) -> "Inertia":
        return _read(cls, sec, cls.SPECS)


@dataclass(frozen=True)
class Stiffness:
    """Eight of the nine springs of section 3.2 [N m/rad, N/m]; the ninth, the belt, is
    EA / L0 with EA from the variator section (one value for eq 24 and eq 14)."""
    k_worm: float       # worm and bearings, between M_p and the worm, at the servo [N m/rad]
    k_chain: float      # chain, at the secondary annulus [N m/rad]
    k_bearing_p: float  # primary thrust bearing, on x_np [N/m]
    k_bearing_s: float  # secondary thrust bearing, on x_ns [N/m]
    k_bend_p: float     # primary pulley bending [N m/rad]
    k_bend_s: float     # secondary pulley bending [N m/rad]
    k_tc: float         # torque converter in lock-up [N m/rad]
    k_ds: float         # driveshaft, on the driveshaft angle [N m/rad]

    SPECS = {"k_worm": ("N m/rad", _POS), "k_chain": ("N m/rad", _POS),
             "k_bearing_p": ("N/m", _POS), "k_bearing_s": ("N/m", _POS),
             "k_bend_p": ("N m/rad", _POS), "k_bend_s": ("N m/rad", _POS),
             "k_tc": ("N m/rad", _POS), "k_ds": ("N m/rad", _POS)}

    @classmethod
    def from_section(cls, sec: Section) -> "Stiffness":
        return _read(cls, sec, cls.SPECS)


@dataclass(frozen=True)
class Damping:
    """Viscous losses of eq 15: spring dampers c = tau k, and body/bearing viscosity."""
    tau_worm: float     # [s] each spring's damper is tau times its stiffness
    tau_chain: float
    tau_belt: float
    tau_bearing: float  # both thrust bearings
    tau_bend: float     # both pulleys
    tau_tc: float
    tau_ds: float
    b_d: float          # driving motor bearings [N m s/rad]
    b_l: float          # load motor bearings and fixed gear
    b_p: float          # primary shaft bearings
    b_s: float          # secondary shaft bearings and final drive
    b_mp: float         # primary servo rotor
    b_ms: float         # secondary servo rotor
    b_spindle: float    # each spindle, on the sun-to-shaft rotation

    SPECS = {**{k: ("s", {"min": 0.0, "max": 0.1}) for k in (
        "tau_worm", "tau_chain", "tau_belt", "tau_bearing", "tau_bend", "tau_tc", "tau_ds")},
             **{k: ("N m s/rad", _NONNEG) for k in (
        "b_d", "b_l", "b_p", "b_s", "b_mp", "b_ms", "b_spindle")}}

    @classmethod
    def from_section(cls, sec: Section) -> "Damping":
        return _read(cls, sec, cls.SPECS)


@dataclass(frozen=True)
class Stops:
    """Mechanical end stops of the sheaves' stroke [-, m, N/m, N s/m]: the primary's axial
    travel ends where the ratio is r_g_min or r_g_max (plant/kinematics.py maps them to
    x_p), the secondary's secondary_margin further (so it can still clamp there);
    beyond, a stiff spring k and damper c push back, never pull. Not part of the paper's
    model (section 5.1 covers the operating range); the test rig's mechanical limits, with
    estimates from model-reference.md (stroke r_g 0.4-2.5) in configs/plant/empact.yaml."""
    r_g_min: float
    r_g_max: float
    secondary_margin: float
    k: float
    c: float

    SPECS = {"r_g_min": ("1", {"min": 0.2, "max": 1.0}), "r_g_max": ("1", {"min": 1.0, "max": 5.0}),
             "secondary_margin": ("m", {"min": 0.0, "max": 0.02}),
             "k": ("N/m", {"min": 1e6, "max": 1e11}), "c": ("N s/m", {"min": 0.0, "max": 1e7})}

    @classmethod
    def from_section(cls, sec: Section) -> "Stops":
        return _read(cls, sec, cls.SPECS)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs; ``source_text`` is the YAML as read (for logs)."""
    geometry: Geometry
    actuation: Actuation
    driveline: Driveline
    inertia: Inertia
    stiffness: Stiffness
    damping: Damping
    traction: Any = None
    variator: Any = None
    friction: Any = None
    actuators: Any = None
    stops: Any = None
    source_text: str = field(default="", repr=False, compare=False)
    path: str = ""


# Sections owned by other modules: YAML key -> (module, class with from_section).
_OWNED = {"traction": ("plant.traction", "TractionParams"),
          "variator": ("plant.variator", "VariatorParams"),
          "friction": ("plant.friction", "FrictionParams"),
          "actuators": ("plant.actuators", "ActuatorParams")}


def _owned_section(root: Section, key: str) -> Any:
    if not root.has(key):
        return None
    module, cls_name = _OWNED[key]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        raise root.error(key, f"section '{key}' needs {module.replace('.', '/')}.py, "
                              "which is not installed") from None
    return getattr(mod, cls_name).from_section(root.section(key))


def load_params(path: str | Path | None = None, text: str | None = None) -> PlantParams:
    """Read and validate the plant parameters (default: configs/plant/empact.yaml), or an
    overlay of them (module docstring).

    ``text`` replaces the file content (tests, logs replayed with their embedded YAML);
    ``path`` then only names it in messages. Raises ConfigError naming FILE:LINE: KEY.
    """
    path = Path(path) if path is not None else default_path()
    if text is None:
        data = load_yaml(path)                 # file errors become ConfigError there
        text = path.read_text(encoding="utf-8")
    else:
        data = loads_yaml(text, str(path))
    if isinstance(data, dict) and OVERLAY in data:
        data, text = _overlaid(data, path, 0)
    return _from_data(data, path, text)


def _from_data(data, path: Path, text: str) -> PlantParams:
    root = Section(data, str(path))
    parts: dict = {
        "geometry": Geometry.from_section(root.section("geometry")),
        "actuation": Actuation.from_section(root.section("actuation")),
        "driveline": Driveline.from_section(root.section("driveline")),
        "inertia": Inertia.from_section(root.section("inertia")),
        "stiffness": Stiffness.from_section(root.section("stiffness")),
        "damping": Damping.from_section(root.section("damping")),
    }
    for key in _OWNED:
        parts[key] = _owned_section(root, key)
    parts["stops"] = Stops.from_section(root.section("stops")) if root.has("stops") else None
    root.done()
    return PlantParams(**parts, source_text=text, path=str(path))


# -- overlays ---------------------------------------------------------------------------

def _overlaid(data, path: Path, depth: int) -> tuple:
    """(merged data, merged text) of the overlay ``data`` read from ``path``."""
    ov = Section(data, str(path)).section(OVERLAY)
    base = ov.string("base")
    note = ov.string("note", default="")
    ov.done()
    if depth >= _OVERLAY_DEPTH:
        raise ov.error("base", f"overlays nested more than {_OVERLAY_DEPTH} deep (does one "
                               "name itself?)")
    base_path = default_path() if base == "default" else Path(base)
    if not base_path.is_absolute():
        base_path = path.parent / base_path
    if not base_path.is_file():
        raise ov.error("base", f"no parameter file {base_path}")
    base_data = load_yaml(base_path)
    if isinstance(base_data, dict) and OVERLAY in base_data:
        base_data, _ = _overlaid(base_data, base_path, depth + 1)
    if not isinstance(base_data, dict):
        raise ov.error("base", f"{base_path} holds no mapping of parameters")
    merged = _tree_copy(base_data, default=str(base_path))
    _merge(merged, {k: v for k, v in data.items() if k != OVERLAY}, data, str(path),
           str(base_path), "")
    header = [f"plant parameters: {base_path} with the overlay {path} merged "
              "(plant/params.py)"] + ([note] if note else [])
    return merged, _dump(merged, header)


def _merge(base, over: dict, over_node, file: str, base_file: str, where: str) -> None:
    """Replace the entries of ``base`` that ``over`` (keys and lines of ``over_node``)
    names; a parameter mapping ({value: ...}) or any non-mapping is replaced whole."""
    lines = getattr(over_node, "key_lines", {})
    for key, value in over.items():
        kp = f"{where}.{key}" if where else str(key)
        line = lines.get(key, getattr(over_node, "line", None))
        if not isinstance(base, dict) or key not in base:
            raise ConfigError(f"not in the base file {base_file}: an overlay replaces "
                              "entries and adds none", file, line, kp)
        old = base[key]
        if (isinstance(value, dict) and isinstance(old, dict) and "value" not in value
                and "value" not in old):
            _merge(old, value, value, file, base_file, kp)
            continue
        base[key] = _tree_copy(value, file)
        if isinstance(base, LineDict):
            base.key_lines = {**getattr(base, "key_lines", {}), key: line}
            base.key_files = {**(base.key_files or {}), key: file}


def _tree_copy(node, file: str | None = None, default: str | None = None):
    """A copy of a loaded YAML tree with its lines, every mapping its own (a YAML alias
    shares one; an overlay of one of them must not change the other); ``file`` marks
    the copied mappings as read from that file, ``default`` those that name none."""
    if isinstance(node, dict):
        out = LineDict((k, _tree_copy(v, file, default)) for k, v in node.items())
        out.line = getattr(node, "line", None)
        out.key_lines = dict(getattr(node, "key_lines", {}))
        out.file = file or getattr(node, "file", None) or default
        kf = getattr(node, "key_files", None)
        out.key_files = dict(kf) if kf else None
        return out
    if isinstance(node, list):
        out = LineList(_tree_copy(v, file, default) for v in node)
        out.line = getattr(node, "line", None)
        out.item_lines = list(getattr(node, "item_lines", []))
        return out
    return node


def _dump(data, header: list) -> str:
    """YAML text of a parameter tree (values exact: floats by repr), one flow mapping per
    entry, ``header`` as comment lines."""
    head = "".join(f"# {h}\n" for h in header)
    return head + yaml.dump(plain(data), Dumper=_DUMPER, sort_keys=False,
                            default_flow_style=None, width=1 << 30, allow_unicode=True)


# libyaml's emitter where PyYAML has it (10x faster; the same safe representer)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


@functools.lru_cache(maxsize=8)
def _parsed(text: str, label: str):
    """The YAML tree of a parameter text, parsed once (a fit sets values on copies of it
    hundreds of times)."""
    return loads_yaml(text, label)


def _entry_at(data, keys: tuple, label: str) -> dict:
    node = data
    for i, k in enumerate(keys):
        if not isinstance(node, dict) or k not in node:
            raise ConfigError(f"no entry {'.'.join(keys[:i + 1])}", label)
        node = node[k]
    if not isinstance(node, dict) or "value" not in node:
        raise ConfigError(f"{'.'.join(keys)} is not a parameter entry {{value: ...}}", label)
    return node


def entries(params: PlantParams, keys: list) -> dict:
    """{key path (tuple): its entry {value, unit, source, note}} of loaded parameters."""
    label = params.path or "plant parameters"
    data = _parsed(params.source_text, label)
    return {tuple(k): dict(_entry_at(data, tuple(k), label)) for k in keys}


def with_values(params: PlantParams, values: dict, source: str = "fitted",
                notes: dict | None = None) -> PlantParams:
    """``params`` with the entries at the key paths of ``values`` ({("traction", "curves",
    "MED", "mu_max"): 0.05, ...}) set to those values, ``source`` and, where ``notes``
    has one for the path, that note; read again by the one reader (ranges checked:
    ConfigError naming the entry)."""
    label = params.path or "plant parameters"
    data = _tree_copy(_parsed(params.source_text, label))
    for keys, value in values.items():
        keys = tuple(keys)
        entry = _entry_at(data, keys, label)
        entry["value"] = float(value)
        entry["source"] = source
        if notes and keys in notes:
            entry["note"] = notes[keys]
    return _from_data(data, Path(label), _dump(data, [f"{label} with {len(values)} "
                                                      f"entries set ({source})"]))


def overlay_text(base: str, items: dict, note: str = "", header: list | None = None) -> str:
    """An overlay file (module docstring): ``base`` its base ("default" or a path),
    ``items`` {key path: entry {value, unit, source, note}}; ``header``: comment lines."""
    doc: dict = {OVERLAY: {"base": base, "note": note} if note else {"base": base}}
    for keys, entry in items.items():
        node = doc
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = dict(entry)
    return _dump(doc, header or [])
