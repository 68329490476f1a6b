"""Configuration files for tests, made from the shipped ones (no tests here).

``rig_config_with(tmp_dir, sim={"noise": {...}, "seed": 7})`` writes a copy of
configs/rig.yaml with those sections' keys replaced (its DBC path made absolute) and
checks that the project's reader takes it.

``params_without(tmp_dir, friction=("worm",))`` writes a copy of configs/plant/empact.yaml
without those LuGre elements (plant/friction.py: an element not in the file is not in the
model) and checks, through the project's own reader, that the copy holds every other
element and not these; the path goes to ``Session(params=...)`` or ``rig run --params``.
The copy is made from the parsed document (plant/config.py's loader), not by editing text,
so a reformatted YAML file cannot make the removal silently miss.
"""
from __future__ import annotations

from pathlib import Path

import yaml

from plant.config import load_yaml, plain
from plant.params import default_path, load_params
from rig.can.config import default_config_path
from rig.rigconfig import load_rig_config


def params_without(out_dir: Path, friction: tuple = (), source: Path | None = None) -> Path:
    """A parameter file without the friction elements named (KeyError for an unknown name)."""
    source = Path(source) if source is not None else default_path()
    doc = plain(load_yaml(source))
    elements = doc["friction"]["elements"]
    for name in friction:
        del elements[name]
    path = Path(out_dir) / f"{source.stem}-without-{'-'.join(friction) or 'nothing'}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    full, cut = load_params(source), load_params(path)
    left = set(full.friction.names) - set(friction)
    assert set(cut.friction.names) == left, (cut.friction.names, friction)
    assert cut.inertia == full.inertia and cut.variator == full.variator   # nothing else moved
    return path


def rig_config_with(out_dir: Path, name: str = "rig.yaml", **sections) -> Path:
    """configs/rig.yaml with the keys of ``sections`` ({section: {key: value}}) replaced."""
    doc = plain(load_yaml(default_config_path()))
    doc["bus"]["dbc"] = str(Path(default_config_path()).parent / doc["bus"]["dbc"])
    for section, keys in sections.items():
        doc[section].update(keys)
    path = Path(out_dir) / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    load_rig_config(path)                       # the copy is a valid configuration
    return path
