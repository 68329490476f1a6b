"""Replay of rig logs for offline validation (docs/replay.md).

    from rig.replay import ReplayLog, replay_controllers, replay_plant, replay_bus, export
    rep = replay_controllers("logs/run.mcap")           # {"identical": ..., "channels": ...}
    rep = replay_plant("logs/run.mcap", plot="fig8.png") # {"channels": {r_g: {rms, ...}}}
    rep = replay_bus("logs/run.mcap", "socketcan:can0", speed=1.0)
    rep = export("logs/run.mcap", "blf", "run.blf")
"""
from rig.replay.bus import replay_bus
from rig.replay.controllers import replay_controllers
from rig.replay.export import export
from rig.replay.logfile import ReplayLog
from rig.replay.plant import replay_plant

__all__ = ["ReplayLog", "replay_controllers", "replay_plant", "replay_bus", "export"]
