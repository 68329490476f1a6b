# The fault suite's sequence (rig faults --suite, tests/test_faults_injected.py): the rig
# at speed and under load, short, so that every catalogue fault gets one run of its own.
# The suite injects 4.7 s after the start, in "loaded" (the shift ends at about 4.4 s).
# The speed change under load after it lets a stuck speed sensor show (a frozen value
# equal to the true speed is harmless and undetectable). 80 N m at the secondary is some
# 40 % of what the belt carries here, so a traction loss to 0.3 (gross_slip) must slip.
name: faults
description: >
  Clamp at T_ms = 0.3 N m (F_s about 15 kN), spin up to 150 rad/s, 80 N m load at the
  secondary shaft, shift r_g 0.5 -> 0.6 at 2 mm/s, hold loaded (the suite's faults come
  here), slow down to 120 rad/s under load, take the load off; the rig's stop then ends
  the run at speed with no torque.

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
    ramp: {T_ms: 0.3, duration: 0.2}
  - name: spin up
    ramp: {omega_p: 150, rate: 50}        # 3 s
  - name: load on
    ramp: {T_load: 80, duration: 0.4}
  - name: shift
    shift: {r_g: 0.6, rate: 0.002, timeout: 3}
  - name: loaded
    hold: 0.6
  - name: slow down under load
    ramp: {omega_p: 120, rate: 50}        # 0.6 s
  - name: loaded at 120
    hold: 0.3
  - name: load off
    ramp: {T_load: 0, duration: 0.4}
  - name: no torque
    hold: 0.2
