"""The campaign tests' sequence: clamp, spin up to 50 rad/s, a load step, settle, load
off, spin down (3 s of rig time a run, the shortest that loads the belt; the step
names are what the tests' parameter paths name)."""

SHORT_SEQ = """name: short
initial: {r_g: 0.5, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}
steps:
  - name: clamp
    ramp: {T_ms: 0.2, duration: 0.2}
  - name: spin up
    ramp: {omega_p: 50, rate: 50}
  - name: load on
    ramp: {T_load: 20, duration: 0.2}
  - name: settle
    hold: 0.4
  - name: load off
    ramp: {T_load: 0, duration: 0.2}
  - name: spin down
    ramp: {omega_p: 0, rate: 50}
"""
