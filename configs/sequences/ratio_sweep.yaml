# Ratio sweep at constant speed and light load: LOW -> OD and back, twice, with a dwell
# at each ratio (traction and actuation behaviour over the whole ratio range).
name: ratio_sweep
description: >
  At omega_p = 150 rad/s, T_load = 20 N m and T_ms = 0.3 N m (F_s about 15 kN) shift
  0.5 -> 1.0 -> 1.5 -> 2.2 and back to 0.5 at 2 mm/s, dwelling 2 s at each ratio; twice.

initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
  - when: "omega_p > 180"
    reason: "primary speed 20 % over the 150 rad/s of the test"

steps:
  # the rig must stand at the ratio the sequence starts from (no shifting at standstill)
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.3, duration: 0.5}
  - name: clamp settle
    hold: 1.0
  - name: spin up
    ramp: {omega_p: 150, rate: 30, round: 0.5}
  - name: load on
    ramp: {T_load: 20, rate: 20}
  - name: settle
    hold: 2.0
  - name: sweep
    repeat:
      count: 2
      steps:
        - {name: to 1.0, shift: {r_g: 1.0, rate: 0.002}}
        - {name: dwell 1.0, hold: 2.0}
        - {name: to 1.5, shift: {r_g: 1.5, rate: 0.002}}
        - {name: dwell 1.5, hold: 2.0}
        - {name: to 2.2, shift: {r_g: 2.2, rate: 0.002}}
        - {name: dwell 2.2, hold: 2.0}
        - {name: to 0.5, shift: {r_g: 0.5, rate: 0.002}}
        - {name: dwell 0.5, hold: 2.0}
  - name: load off
    ramp: {T_load: 0, rate: 50}
  - name: spin down
    ramp: {omega_p: 0, rate: 30, round: 0.5}
  - name: standstill                      # the rounded ramp ends at rest: the rig's stop
    wait: {until: "abs(omega_p) < 0.2", timeout: 5}   # starts once the rig is there
