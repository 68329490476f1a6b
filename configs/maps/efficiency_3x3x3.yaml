# A 3 x 3 x 3 efficiency and actuation-power map on the simulated rig (docs/procedures.md):
# `rig map configs/maps/efficiency_3x3x3.yaml --fast`, then `rig analyze LOG --map`.
# Short windows for a quick map; a type-approval-like map uses settle >= 5 s and
# record 5-15 s (EU 2017/2400 Annex VI), the defaults of rig/procedures/map.py.
name: efficiency_3x3x3
description: >
  Ratios 0.6, 1.0, 1.6; primary speeds 100, 150, 200 rad/s; loads 20, 40, 60 N m at the
  secondary shaft, within the belt's capacity at T_ms = 0.3 N m (15 kN) with margin 1.3.
ratios: [0.6, 1.0, 1.6]
speeds: [100, 150, 200]
T_load: [20, 40, 60]
T_ms: 0.3
margin: 1.3
settle: 1.0
record: 1.0
steady: {omega_p: 1.0, T_in: 2.0}
timeout: 15.0
shift_rate: 0.004
