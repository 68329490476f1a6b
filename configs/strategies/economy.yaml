# Shift strategy for drive cycles: target ratio r_g over vehicle speed and demanded
# power, read by rig/procedures/strategy.py (bilinear between the grid points, held at
# the edges). The drive cycle evaluates it on the cycle's own speed and demand
# (m a + F_road) v, rate-limits it to the sheave speed shift_rate and holds it at
# standstill (no shifting of a belt that does not turn).
#
# Values: an economy engine line for the compact car (configs/vehicles/compact.yaml,
# omega_s = 11.73 v): the input speed the driving motor should run at is
# omega_e = 105 rad/s + 0.01 rad/(s W) x P, between 105 and 420 rad/s, and
# r_g = omega_s / omega_e within the rig's 0.45 .. 2.3 (limits.r_g). Low power runs in
# overdrive at low input speed, high power at higher input speed in underdrive.
name: economy
speeds: [0, 2, 4, 6, 8, 10, 12.5, 15, 17.5, 20, 25, 30, 35]               # m/s
powers: [-20000, 0, 2500, 5000, 10000, 15000, 20000, 30000, 40000]         # W at the wheels
r_g:                                      # one row per speed, one column per power
  - [0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450]   # v = 0 m/s
  - [0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450]   # v = 2 m/s
  - [0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450, 0.450]   # v = 4 m/s
  - [0.670, 0.670, 0.541, 0.454, 0.450, 0.450, 0.450, 0.450, 0.450]   # v = 6 m/s
  - [0.893, 0.893, 0.722, 0.605, 0.458, 0.450, 0.450, 0.450, 0.450]   # v = 8 m/s
  - [1.117, 1.117, 0.902, 0.757, 0.572, 0.460, 0.450, 0.450, 0.450]   # v = 10 m/s
  - [1.396, 1.396, 1.128, 0.946, 0.715, 0.575, 0.481, 0.450, 0.450]   # v = 12.5 m/s
  - [1.675, 1.675, 1.353, 1.135, 0.858, 0.690, 0.577, 0.450, 0.450]   # v = 15 m/s
  - [1.954, 1.954, 1.579, 1.324, 1.001, 0.805, 0.673, 0.507, 0.489]   # v = 17.5 m/s
  - [2.234, 2.234, 1.804, 1.513, 1.144, 0.920, 0.769, 0.579, 0.558]   # v = 20 m/s
  - [2.300, 2.300, 2.255, 1.891, 1.430, 1.150, 0.961, 0.724, 0.698]   # v = 25 m/s
  - [2.300, 2.300, 2.300, 2.270, 1.716, 1.380, 1.153, 0.869, 0.838]   # v = 30 m/s
  - [2.300, 2.300, 2.300, 2.300, 2.002, 1.610, 1.346, 1.013, 0.977]   # v = 35 m/s
