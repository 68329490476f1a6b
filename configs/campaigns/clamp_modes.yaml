# Open-loop clamping against slip control over traction x load: 2 x 5 x 5 = 50 runs of
# the slip_load sequence. With --logs all its logs are the 50 of the replay campaign in
# docs/campaigns.md (a slip gain changed: exactly the slip-control logs change).
name: clamp_modes
description: open-loop clamping vs slip control at LOW ratio, 150 rad/s, over traction x load
sequence: ../sequences/slip_load.yaml
parameters:
  sequence.initial.clamp_mode: {values: [open_loop, slip]}
  plant.traction.scale: {min: 0.6, max: 1.3, count: 5}
  sequence.load on.T_load: {min: 20, max: 200, count: 5}
metrics: [completed, reason, max_nu_loaded, mean_F_s, slip_work, max_T_ms]
pass:
  - "completed == 1"
  - "max_nu_loaded < 0.05"
logs: all
