# Does slip control keep |nu| under 5 % for a belt whose traction is anywhere in 0.6-1.3
# of the curves the controllers know, at loads of 20-200 N m, whatever open-loop clamping
# level it starts from and falls back to? 5 x 5 x 8 = 200 points, one lockstep run each
# (docs/campaigns.md: the command, the figures).
name: slip_robustness
description: slip control (nu 2 %) at LOW ratio, 150 rad/s, one load step, over traction x load x T_ms
sequence: ../sequences/slip_load.yaml
parameters:
  plant.traction.scale: {min: 0.6, max: 1.3, count: 5}    # the belt against the curves
  sequence.load on.T_load: {min: 20, max: 200, count: 5}  # N m at the secondary shaft
  sequence.clamp.T_ms: {min: 0.15, max: 0.5, count: 8}    # N m, open-loop clamping level
design: grid
metrics: [completed, reason, first_fault, max_nu_loaded, max_nu, mean_F_s, max_F_s,
          slip_work, r_g_error_max, max_T_mp, max_T_ms]
pass:
  - "completed == 1"
  - "max_nu_loaded < 0.05"
logs: failed
