# Rig configuration: bus, loop, limits, watchdogs, simulated devices. SI units throughout.
# Each section is read by the module named beside it; an unknown key is an error.

bus:                        # rig/can/config.py (BusConfig), used by rig/can/bus.py
  bitrate: 1000000          # bit/s, classic CAN (SocketCAN sets it with `ip link`, not here)
  fd: false
  data_bitrate: 5000000     # bit/s, CAN FD data phase (used only with fd: true)
  max_load_pct: 80          # a frame set over this worst-case load is refused at start
  dbc: empact.dbc           # the CAN database, relative to this file
  options: {}               # extra keyword arguments for python-can's Bus(), per interface,
                            # e.g. {udp_multicast: {port: 43114}}

frames:                     # rig/can/config.py: per-frame rate [Hz] (default: the DBC's
                            # GenMsgCycleTime) and staleness limit [ms] (default 4 periods;
                            # 0 = not checked: the e-stop frame only, a cyclic frame is
                            # always aged); optional phase [cycles]. `rig bus-load` shows
                            # the worst-case load (58.95 % of 1 Mbit/s with these rates).
  SERVO_CMD:     {rate_hz: 1000, stale_ms: 5}   # RIG -> both servo amplifiers
  AMP_P_FB:      {rate_hz: 1000, stale_ms: 5}   # primary servo feedback
  AMP_S_FB:      {rate_hz: 1000, stale_ms: 5}   # secondary servo feedback
  SHAFT_SPEED:   {rate_hz: 1000, stale_ms: 5}   # omega_p, omega_s
  INV_CMD:       {rate_hz: 200,  stale_ms: 20}  # RIG -> both inverters (5 ms inverter cycle)
  INV_D_FB:      {rate_hz: 200,  stale_ms: 20}  # driving motor inverter + encoder
  INV_L_FB:      {rate_hz: 200,  stale_ms: 20}  # load motor inverter + encoder
  TORQUE:        {rate_hz: 100,  stale_ms: 40}  # T_in, T_ds, T_lm
  RIG_HEARTBEAT: {rate_hz: 100,  stale_ms: 20}  # the controller heartbeat; devices
                                                # time out after sim.device_watchdog_ms
  ESTOP:         {rate_hz: 20,   stale_ms: 0}   # sent while pressed (IfActive), not aged

loop:                       # rig/loop.py
  dt: 0.001                 # s, fixed step of the real-time loop
  spin_us: 200              # us, sleep until deadline - spin_us, then spin
  sched_fifo_priority: 80   # 0 = do not ask for SCHED_FIFO
  cpu: 1                    # CPU to pin the loop to; -1 = no pinning
  mlockall: true
  freeze_gc: true
  stall_resync_ms: 5        # ms late: skip the missed cycles instead of catching up

limits:                     # rig/safety: soft limits clamp and warn, hard limits stop
  T_mp:    {soft: 3.5,  hard: 6.0}       # N m, primary servo torque (3.5 continuous)
  T_ms:    {soft: 0.6,  hard: 0.9}       # N m, secondary servo torque (0.6 continuous)
  T_d:     {soft: 250,  hard: 267}       # N m, driving motor torque
  T_l:     {soft: 250,  hard: 267}       # N m, load motor torque
  omega_p: {soft: 450,  hard: 500}       # rad/s, primary shaft speed
  omega_s: {soft: 450,  hard: 500}       # rad/s, secondary shaft speed
  omega_d: {soft: 500,  hard: 525}       # rad/s, driving motor speed
  omega_l: {soft: 500,  hard: 525}       # rad/s, load motor speed
  F_s:     {soft: 30000, hard: 33000}    # N, estimated secondary clamping force
  nu:      {soft: 0.04, hard: 0.05}      # -, variator slip (when shafts turn)
  r_g:     {min: 0.45, max: 2.3}         # -, ratio range a sequence may command
  power:   {soft: 81000, hard: 90000}    # W, driving or load motor mechanical power

watchdogs:                  # rig/safety
  overrun_budget: 50        # loop overruns tolerated in any 1 s window
  stall_ms: 50              # a single stall longer than this is a fault
  slip_floor: 0.03          # -, above this a fast-rising slip is gross slip (rig/safety/slipwatch.py)
  slip_rate_per_s: 0.3      # 1/s, ... rising faster than this over slip_window_ms
  slip_window_ms: 5
  slip_floor_ms: 20         # ms, ... or staying above slip_floor this long
  slip_omega_min: 30        # rad/s, the slip watch judges the slip above this speed
  slip_hold_ms: 3           # ms, nu over its hard limit this long is a fault (one noisy
                            # sample is none)

safe_stop:                  # rig/safety: ramp torques out, keep clamping, then release
  torque_ramp_Nm_per_s: 400 # N m/s, load and drive torque ramp to zero
  shaft_torque_zero_Nm: 5   # N m, below this the shafts are taken to carry no torque
  hold_T_ms: 0.3            # N m, least secondary servo torque kept while torque flows
  timeout_s: 5              # s, release anyway (and report a fault) after this
  unclamped_ramp_Nm_per_s: 4000  # N m/s, the ramp once the secondary servo reports itself
                            # down (no clamping left: every cycle of torque slips the belt)
  clamp_rise_Nm_per_s: 10   # N m/s, T_ms raised to the stop's hold at this rate (a step
                            # overshoots the clamping force)
  slip_T_ms: 0.45           # N m, the slip profile's clamping: F_s with the servo's overshoot
                            # under limits.F_s.hard (docs/faults.md)
  slip_ramp_Nm_per_s: 4000  # N m/s, the slip profile's drive and load torque ramp (faster
                            # rings the driveline at high load: docs/faults.md)
  sensor_T_ms: 0.45         # N m, the clamping held when the slip estimate is not trusted

sim:                        # rig/sim: the simulated devices
  device_watchdog_ms: 20    # no valid command or heartbeat for this long: lost_link reaction
  lost_link:                # each device's reaction to a lost link (torque_off | hold |
                            # keep_torque), chosen so that the belt stays clamped:
    AMP_P: hold             # the primary servo's own position loop holds the ratio (hold:)
    AMP_S: keep_torque      # the secondary servo keeps its last torque (clamping kept)
    INV_D: torque_off       # the driving and load motors drop their torque
    INV_L: torque_off
  hold: {kp: 0.5, kd: 0.025, T_max: 3.5}  # the hold reaction's PD on the motor angle:
                            # N m/rad, N m s/rad, N m (the ratio loop's PD, M_p's rating)
  noise:                    # standard deviation of sensor noise, in the signal's unit
    omega_p: 0.02
    omega_s: 0.02
    T_in: 0.2
    T_ds: 0.3
    T_lm: 0.3
  seed: 1                   # noise seed: lockstep runs are reproducible
