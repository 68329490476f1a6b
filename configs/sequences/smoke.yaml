# Quick check of the whole chain: spin-up, a short shift, a load step, a controlled stop.
# At most 15 s of rig time including spin-up (about 12 s expected, 14.5 s at worst).
name: smoke
description: >
  Clamp at T_ms = 0.2 N m, spin up to 100 rad/s, 20 N m load, shift r_g 0.5 -> 0.8 at
  2 mm/s, a 20 N m load step, then load off and speed down (the rig's stop releases
  the clamping once the shafts carry no torque).

initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
  - when: "omega_p > 130"
    reason: "primary speed 30 % over the 100 rad/s of the test"

steps:
  # the rig must stand at the ratio the sequence starts from (no shifting at standstill)
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.2, duration: 0.3}
  - name: clamp settle
    hold: 0.5
  - name: spin up
    ramp: {omega_p: 100, rate: 50, round: 0.3}   # 2.3 s
  - name: load on
    ramp: {T_load: 20, duration: 0.5}
  - name: settle
    hold: 1.0
  - name: shift
    shift: {r_g: 0.8, rate: 0.002, timeout: 4}     # 5.1 mm: about 2.6 s
  - name: settle after shift
    hold: 1.0
  - name: load step
    set: {T_load: 40}
  - name: settle after step
    hold: 1.5
  - name: load off
    ramp: {T_load: 0, rate: 100}
  - name: spin down
    ramp: {omega_p: 0, rate: 50, round: 0.3}
  - name: standstill                      # the rounded ramp ends at rest: the rig's stop
    wait: {until: "abs(omega_p) < 0.2", timeout: 0.5}   # starts once the rig is there
