# The validation run of Klaassen et al. (2008), section 5.2 and Figure 8, from standstill.
# Format: README.md, section "Sequences". Check it with `rig check` before running it.
name: paper_validation
description: >
  Paper section 5.2: at omega_p = 150 rad/s, T_load = 20 N m and T_ms = 0.2 N m (F_s about
  10 kN) shift r_g from 0.5 to 2.0 at 2 mm/s primary sheave speed, raise T_ms to 0.4 N m
  (F_s about 18 kN, not 20, because of the actuation friction), raise the load to 90 N m,
  shift back to 0.5 and raise the load to 200 N m. A spin-up from standstill comes first
  (clamping before any torque), a controlled stop last (load off, then speed down; the
  rig's stop releases the clamping once the shafts carry no torque).

initial:
  r_g: 0.5                  # the ratio the run starts from (the rig stands at LOW)
  shift_rate: 0.002         # m/s primary sheave speed, the paper's 2 mm/s
  clamp_mode: open_loop     # 5.2: clamping by open-loop secondary servo torque
  omega_p: 0
  T_load: 0
  T_ms: 0

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 % (the paper's run stays well below)"
  - when: "omega_p > 180"
    reason: "primary speed 20 % over the 150 rad/s of the test"

steps:
  # -- spin-up: clamp first, then speed, then load ---------------------------------------
  # the rig must stand at the ratio the sequence starts from (no shifting at standstill)
  - name: at LOW ratio
    wait: {until: "r_g > 0.48 and r_g < 0.52", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.2, duration: 0.5}      # F_s about 10 kN before any torque flows
  - name: clamp settle
    hold: 1.0
  - name: spin up
    ramp: {omega_p: 150, rate: 30, round: 0.5}   # rad/s^2: 5.5 s to 150 rad/s
  - name: reach speed
    wait: {until: "omega_p > 145", timeout: 3}
  - name: load on
    ramp: {T_load: 20, rate: 20}          # N m/s: 1 s
  - name: settle
    hold: 3.0

  # -- section 5.2 ------------------------------------------------------------------------
  - name: shift up
    shift: {r_g: 2.0, rate: 0.002, timeout: 15}   # 14.1 mm of primary sheave: about 7.1 s
  - name: clamp 0.4
    ramp: {T_ms: 0.4, duration: 0.5}      # F_s about 18 kN (friction), 20 kN friction-free
  - name: settle at 0.4 N m
    hold: 3.0
  - name: load 90
    ramp: {T_load: 90, duration: 1.0}     # only now: at r_g 2 the belt carries ~70 N m at 10 kN
  - name: settle at 90 N m
    hold: 3.0
  - name: shift down
    shift: {r_g: 0.5, rate: 0.002, timeout: 15}
  - name: settle at LOW
    hold: 3.0
  - name: load 200
    ramp: {T_load: 200, duration: 1.0}
  - name: settle at 200 N m
    hold: 4.0

  # -- controlled stop: load off, then speed down; the clamping stays on: the rig's stop
  #    releases it once the shafts carry no torque (rig/safety) -------------------------------
  - name: load off
    ramp: {T_load: 0, rate: 100}          # N m/s: 2 s
  - name: spin down
    ramp: {omega_p: 0, rate: 30, round: 0.5}   # 5.5 s, at rest at its end
  - name: standstill                      # the rounded ramp ends at rest: the rig's stop
    wait: {until: "abs(omega_p) < 0.2", timeout: 5}   # starts once the rig is there
