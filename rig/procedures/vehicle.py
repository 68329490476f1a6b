"""Vehicle files (configs/vehicles/*.yaml): the car a drive cycle's road-load emulation
plays, every number with its unit and provenance as in the plant parameters.

    name: compact
    description: ...
    vehicle:
      m_vehicle: {value: 1290, unit: kg, source: estimate, note: "..."}
      f0, f1, f2, r_wheel, i_final (grade optional)

The keys are the setpoints of rig/sequence/setpoints.py (VEHICLE) that the drive cycle
sets before its profile; their ranges are checked there (rig/sequence/bounds.py) and
here by plant.params.param (unit text, finite numbers).
"""
from __future__ import annotations

from pathlib import Path

from plant.config import Section, config_path, did_you_mean, load_yaml
from plant.params import param
from rig.sequence.setpoints import SETPOINTS, VEHICLE

__all__ = ["load_vehicle", "resolve", "vehicle_dir"]

def vehicle_dir() -> Path:
    """The shipped vehicles: vehicles/ of the configuration directory (plant.config)."""
    return config_path("vehicles")
_UNITS = {"m_vehicle": "kg", "f0": "N", "f1": "N s/m", "f2": "N s^2/m^2", "r_wheel": "m",
          "i_final": "1", "grade": "rad"}


def resolve(name: str, base: Path, folder: Path) -> Path:
    """A file a sequence names: a bare name (no folder, no suffix) is ``folder/NAME.yaml``
    (the shipped ones), anything else a path relative to ``base`` (the sequence's folder)."""
    p = Path(name)
    if p.suffix == "" and len(p.parts) == 1:
        return folder / f"{name}.yaml"
    return p if p.is_absolute() else base / p


def load_vehicle(path: str | Path) -> tuple[str, dict]:
    """(name, {setpoint: value}) of a vehicle file; ConfigError naming file, line, key."""
    path = Path(path)
    root = Section(load_yaml(path), str(path))
    name = root.string("name")
    root.string("description", default="")
    veh = root.section("vehicle")
    for key in veh.keys():
        if key not in _UNITS:
            raise veh.error(key, f"unknown vehicle parameter '{key}'"
                                 f"{did_you_mean(key, _UNITS)}; a vehicle has "
                                 f"{', '.join(_UNITS)}")
    out = {}
    for key in VEHICLE:
        out[key] = param(veh, key, _UNITS[key], min=0.0)
    if veh.has("grade"):
        out["grade"] = param(veh, "grade", _UNITS["grade"])
    for key in ("m_vehicle", "r_wheel", "i_final"):
        if not out[key] > 0:
            raise veh.error(key, f"{key} must be > 0 {SETPOINTS[key].unit}".rstrip())
    veh.done()
    root.done()
    return name, out

