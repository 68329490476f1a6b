"""Everything a run reads from files, loaded and checked before the first frame is sent.

The rig configuration (configs/rig.yaml), the plant parameters, the controller gains and
the sequence (checked against the limits, the plant and the gains), and the bus load of
the configured frames. ``rig run``, ``rig sim``, the fault suite and the benches load
them here; a problem is one ConfigError / UserError line naming the file.
"""
from __future__ import annotations

from dataclasses import dataclass

from controllers.gains import load_gains
from plant.params import load_params
from rig.can.busload import check_bus_load
from rig.rigconfig import load_rig_config
from rig.sequence import load_sequence

__all__ = ["RunFiles", "load_run_files", "check_run_files"]


@dataclass(frozen=True)
class RunFiles:
    rc: object              # rig.rigconfig.RigConfig
    params: object          # plant.params.PlantParams
    gains: object | None    # controllers.gains.Gains (None: not needed, e.g. rig sim)
    seq: object | None      # rig.sequence.Sequence (None: not needed)

    @property
    def dt(self) -> float:
        return self.rc.loop.dt


def load_run_files(sequence: str | None = None, *, config: str | None = None,
                   gains: str | None = None, params: str | None = None,
                   with_gains: bool = True) -> RunFiles:
    """Load and check; ``sequence`` None (and ``with_gains`` False) for the simulator,
    which runs no sequence and no controllers."""
    rc = load_rig_config(config)
    prm = load_params(params)
    gns = load_gains(gains) if with_gains or gains or sequence else None
    return check_run_files(rc, prm, gns, sequence)


def check_run_files(rc, params, gains, sequence: str | None = None,
                    text: str | None = None) -> RunFiles:
    """The checks across loaded files: the sequence (at ``sequence``, or ``text`` under
    that name) against the limits, the plant and the gains, and the bus load of the
    configured frames. load_run_files and a campaign's check of its points
    (rig/campaign/spec.py, each distinct file loaded once) both end here."""
    seq = (load_sequence(sequence, rc.limits, params, gains=gains, text=text)
           if sequence is not None else None)
    check_bus_load(rc.can, rc.loop.dt)
    return RunFiles(rc, params, gains, seq)
