# A steady minute at speed and load: for loop timing (rig bench loop) and soak checks.
name: steady_60s
description: >
  Clamp at T_ms = 0.3 N m, spin up to 120 rad/s, 30 N m load, hold for 60 s, then load
  off and speed down.

initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"

steps:
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.3, duration: 0.5}
  - name: spin up
    ramp: {omega_p: 120, rate: 40, round: 0.5}
  - name: load on
    ramp: {T_load: 30, duration: 1.0}
  - name: steady
    hold: 60
  - name: load off
    ramp: {T_load: 0, rate: 60}
  - name: spin down
    ramp: {omega_p: 0, rate: 40, round: 0.5}
  - name: standstill                      # the rounded ramp ends at rest: the rig's stop
    wait: {until: "abs(omega_p) < 0.2 and abs(omega_s) < 0.2", timeout: 5}   # starts there
