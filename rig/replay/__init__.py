"""Replay of rig logs for offline validation (docs/replay.md).

    from rig.replay import ReplayLog, replay_controllers, replay_plant, replay_bus, export
    rep = replay_controllers("logs/run.mcap")           # {"identical": ..., "channels": ...}
    rep = replay_plant("logs/run.mcap", plot="fig8.png") # {"channels": {r_g: {rms, ...}}}
    rep = replay_bus("logs/run.mcap", "socketcan:can0", speed=1.0)
    rep = export("logs/run.mcap", "blf", "run.blf")
"""
from importlib import import_module

from rig.replay.export import export
from rig.replay.logfile import ReplayLog

__all__ = ["ReplayLog", "replay_controllers", "replay_plant", "replay_bus", "export"]

# imported on first use: a log's configuration alone (rig report) does not load the
# controllers, the plant model and the buses
_WHERE = {"replay_controllers": "rig.replay.controllers", "replay_plant": "rig.replay.plant",
          "replay_bus": "rig.replay.bus"}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'rig.replay' has no attribute {name!r}")
