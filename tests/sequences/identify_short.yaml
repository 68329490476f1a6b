# A short run for the identification tests (tests/test_identify_*.py): steady load at
# r_g = 0.5, a shift up to r_g = 1.0 (near Figure 4's MED curve) at T_ms = 0.2 N m, more
# clamping and load there, a shift back at T_ms = 0.4 N m (the spindle friction at two
# clamping forces: its Coulomb and load-dependent parts apart), steady load at 0.5, a
# stop. The loads use 40-45 % of the traction (75-80 % with the curves halved): slip the
# sensor noise does not hide. About 17 s of rig time; r_g never goes above 1.1, so
# Figure 4's OD curve (r_g 2.26) is never used: a parameter these logs cannot show.
name: identify_short
description: >
  Clamp at T_ms = 0.2 N m, spin up to 100 rad/s, 50 N m of load at r_g = 0.5, shift to
  r_g = 1.0 at 4 mm/s, T_ms 0.4 N m and 80 N m there, shift back to 0.5, load off, stop.

initial: {r_g: 0.5, shift_rate: 0.004, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"
  - when: "omega_p > 130"
    reason: "primary speed 30 % over the 100 rad/s of the test"

steps:
  - {name: at LOW ratio, wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}}
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.3}}
  - {name: spin up, ramp: {omega_p: 100, rate: 50}}
  - {name: load 50, ramp: {T_load: 50, duration: 0.3}}
  - {name: hold at 0.5, hold: 1.5}
  - {name: shift up, shift: {r_g: 1.0, rate: 0.004, timeout: 3}}
  - {name: hold at 1.0, hold: 0.5}
  - {name: clamp 0.4, ramp: {T_ms: 0.4, duration: 0.3}}
  - {name: load 80, ramp: {T_load: 80, duration: 0.3}}
  - {name: hold at 1.0 loaded, hold: 1.5}
  - {name: shift down, shift: {r_g: 0.5, rate: 0.004, timeout: 3}}
  - {name: hold at 0.5 loaded, hold: 1.5}
  - {name: load off, ramp: {T_load: 0, rate: 200}}
  - {name: spin down, ramp: {omega_p: 0, rate: 50}}
  - {name: standstill, wait: {until: "abs(omega_p) < 2", timeout: 0.8}}
