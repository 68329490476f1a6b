"""Transmission test procedures on the rig (docs/procedures.md): efficiency and actuation-
power maps (map.py generates the sequence, analysis.py reduces the log), drive cycles with
road-load emulation (cycles.py: NEDC and CSV cycles; vehicle.py: the vehicle files;
strategy.py: the shift strategy; drive.py: the `drive_cycle` step of a sequence)."""
