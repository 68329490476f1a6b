# Load steps at r_g = 1 (MED) and constant speed: the response of slip, speeds and the
# clamping force to torque steps, up to about 70 % of the belt's torque capacity.
name: load_steps
description: >
  At omega_p = 150 rad/s, r_g = 1.0 and T_ms = 0.4 N m (F_s about 18 kN; the belt carries
  about 180 N m at r_g 1) step the load 20 -> 50 -> 80 -> 110 -> 130 N m and back to 20,
  3 s at each level.

initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
  - when: "omega_p > 180 or omega_p < 100 and set.omega_p >= 150"
    reason: "primary speed far from the 150 rad/s of the test"

steps:
  # the rig must stand at the ratio the sequence starts from (no shifting at standstill)
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.2, duration: 0.5}
  - name: clamp settle
    hold: 1.0
  - name: spin up
    ramp: {omega_p: 150, rate: 30, round: 0.5}
  - name: load on
    ramp: {T_load: 20, rate: 20}
  - name: to MED
    shift: {r_g: 1.0, rate: 0.002}
  - name: clamp 0.4
    ramp: {T_ms: 0.4, duration: 0.5}
  - name: settle
    hold: 2.0
  - {name: step 50, set: {T_load: 50}}
  - {name: at 50, hold: 3.0}
  - {name: step 80, set: {T_load: 80}}
  - {name: at 80, hold: 3.0}
  - {name: step 110, set: {T_load: 110}}
  - {name: at 110, hold: 3.0}
  - {name: step 130, set: {T_load: 130}}
  - {name: at 130, hold: 3.0}
  - {name: back to 20, set: {T_load: 20}}
  - {name: at 20, hold: 3.0}
  - name: load off
    ramp: {T_load: 0, rate: 50}
  - name: spin down
    ramp: {omega_p: 0, rate: 30, round: 0.5}
  - name: standstill                      # the rounded ramp ends at rest: the rig's stop
    wait: {until: "abs(omega_p) < 0.2", timeout: 5}   # starts once the rig is there
