# NEDC (UN ECE R83: 4 x ECE-15 + EUDC, 1180 s) with the rig emulating a compact car
# (configs/vehicles/compact.yaml) on the load motor, the driving motor as the engine under
# a driver model and the economy shift strategy (docs/procedures.md, "Drive cycles").
# rig run configs/sequences/nedc_compact.yaml --fast; then rig analyze LOG.
name: nedc_compact
description: >
  Clamp at T_ms = 0.3 N m (15 kN: 200 N m of belt capacity at LOW), then the NEDC with
  road-load emulation of the compact car; the transmission sees what it would see in the
  car (the rig has no launch clutch: at standstill the driveline stands).

initial: {r_g: 0.45, shift_rate: 0.005, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}

abort:
  - when: "abs(nu) > 0.05 and omega_p > 20"
    reason: "variator slip over 5 %"

steps:
  - name: at LOW ratio
    wait: {until: "r_g > 0.43 and r_g < 0.47", timeout: 0.5}
  - name: clamp
    ramp: {T_ms: 0.3, duration: 0.3}
  - name: clamp settle
    hold: 0.5
  - name: NEDC
    drive_cycle: {cycle: NEDC, vehicle: compact, strategy: economy}
