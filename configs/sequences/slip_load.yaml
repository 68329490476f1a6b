# Slip control under one load step at LOW ratio: the sequence of the slip-robustness
# campaign (configs/campaigns/slip_robustness.yaml), which varies its load (the step
# 'load on'), its open-loop clamping level T_ms (the step 'clamp': the torque slip
# control starts from, hands back to below 30 rad/s and jumps to on gross slip) and the
# belt's traction. About 12 s of rig time, the safe stop included.
name: slip_load
description: >
  At r_g 0.5 clamp to T_ms = 0.3 N m (open loop), spin up to 150 rad/s, hand the clamping
  to slip control (nu 2 %), load to 100 N m, hold 3 s, load off, speed down.

initial:
  r_g: 0.5
  shift_rate: 0.002
  clamp_mode: slip          # slip control above 40 rad/s (slip.omega_p_min + hyst)
  nu: 0.02
  omega_p: 0
  T_load: 0
  T_ms: 0

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
  - when: "omega_p > 180"
    reason: "primary speed 20 % over the 150 rad/s of the test"

steps:
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.3, duration: 0.3}
  - name: spin up
    ramp: {omega_p: 150, rate: 50}        # 3 s
  - name: load on
    ramp: {T_load: 100, duration: 1.0}
  - name: loaded
    hold: 3.0
  - name: load off
    ramp: {T_load: 0, duration: 1.0}
  - name: spin down
    ramp: {omega_p: 0, rate: 50}          # 3 s
  - name: standstill
    wait: {until: "abs(omega_p) < 2", timeout: 2}
