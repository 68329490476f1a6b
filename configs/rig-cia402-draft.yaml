# PROPOSED rig configuration with CiA 402 drives (issue 14, phase 1): the servo
# amplifiers and inverters speak CANopen CiA 402, the measurement modules keep their DBC
# frames, on two CAN ports. Not yet loadable by `rig run` (phase 2 hooks `buses:`,
# `canopen:` and `drives:` into rig/rigconfig.py); rig.canopen.config.drives_from_section
# reads those sections and rig.canopen.layout.bus_reports gives the load per bus.
# Layout and arithmetic: docs/canopen.md "Buses". SI units throughout.

buses:                      # rig/canopen/config.py: each CAN port (rig.can.config.BusConfig
                            # keys); --bus drives=socketcan:can0,sensors=socketcan:can1
  drives:                   # the two servo amplifiers, 1 kHz with SYNC
    bitrate: 1000000
    max_load_pct: 60        # worst case at the rates below: 58.09 %
    dbc: empact.dbc
  sensors:                  # shaft speeds, torque sensors, e-stop; the inverters at 200 Hz
    bitrate: 1000000
    max_load_pct: 60        # worst case at the rates below: 28.94 %
    dbc: empact.dbc

canopen:                    # rig/canopen/config.py
  master_node_id: 127       # the rig's node id: its heartbeat 0x77F is what the drives'
                            # consumer heartbeat 0x1016 watches
  heartbeat_ms: 10          # the rig's heartbeat on every bus with a drive
  sync_hz:                  # SYNC (0x080) produced by the rig's loop, per bus
    drives: 1000            # the servos' CST cycle
    sensors: 200            # the inverters' CST cycle (5 ms, as INV_CMD today)
  timeouts:                 # the start-up (rig/canopen/startup.py)
    boot_ms: 2000           # NMT reset communication -> boot-up message
    sdo_ms: 100             # SDO request -> answer
    state_ms: 500           # a CiA 402 transition, NMT start -> heartbeat OPERATIONAL

drives:                     # rig/canopen/config.py; EDS paths relative to this file
  AMP_P:                    # primary servo M_p: brushed DC, 3.5 N m continuous
    profile: cia402
    bus: drives
    node_id: 1
    eds: eds/AMP_P.eds
    mode: 10                # cyclic synchronous torque
    lost_link: hold         # 0x6007 = 3 quick stop, 0x605A = 6: stays in Quick stop
                            # active holding the motor angle: the ratio stays
    heartbeat_ms: 20        # 0x1017 (the TPDOs' ages tell a silent drive sooner)
    consumer_heartbeat_ms: 20   # 0x1016: no rig heartbeat for 20 ms -> lost_link
    rpdo_timeout_ms: 20     # 0x1400:05: no RPDO for 20 ms -> lost_link
    emcy_inhibit_ms: 50     # 0x1015
    scaling:
      rated_torque_mNm: 3500      # 0x6076: 1 per mille = 3.5 mN m
      max_torque_permille: 1714   # 0x6072: 6.0 N m (limits.T_mp.hard)
      encoder: [16384, 1]         # 0x608F: 4096-line encoder, quadrature
      gear: [1, 1]                # 0x6091: position at the motor shaft (theta_mp)
      feed: [16384, 1]            # 0x6092: 0x6064 counts encoder increments
      velocity_unit: position_units_per_s
    rpdo:
      - {map: [controlword, target_torque]}              # 0x201, 4 bytes, every SYNC
    tpdo:
      - {map: [position_actual, velocity_actual], every: 1}   # 0x181, 8 bytes, 1 kHz
      - {map: [statusword, torque_actual], every: 4}          # 0x281, 4 bytes, 250 Hz
  AMP_S:                    # secondary (clamping) servo M_s: BLDC, 0.6 N m continuous
    profile: cia402
    bus: drives
    node_id: 2
    eds: eds/AMP_S.eds
    mode: 10
    lost_link: keep_torque  # 0x6007 = 0 no action: the last target torque stays (clamped)
    heartbeat_ms: 20
    consumer_heartbeat_ms: 20
    rpdo_timeout_ms: 20
    emcy_inhibit_ms: 50
    scaling:
      rated_torque_mNm: 600       # 1 per mille = 0.6 mN m (about 30 N of clamping force)
      max_torque_permille: 1500   # 0.9 N m (limits.T_ms.hard)
      encoder: [16384, 1]
      gear: [1, 1]
      feed: [16384, 1]
      velocity_unit: position_units_per_s
    rpdo:
      - {map: [controlword, target_torque]}
    tpdo:
      - {map: [position_actual, velocity_actual], every: 1}
      - {map: [statusword, torque_actual], every: 4}
  INV_D:                    # driving motor inverter: 267 N m, 525 rad/s
    profile: cia402
    bus: sensors
    node_id: 3
    eds: eds/INV_D.eds
    mode: 10                # CST on the sensors bus's 200 Hz SYNC
    lost_link: torque_off   # 0x6007 = 2 disable voltage
    heartbeat_ms: 20
    consumer_heartbeat_ms: 20
    rpdo_timeout_ms: 20     # 4 RPDO periods
    emcy_inhibit_ms: 50
    scaling:
      rated_torque_mNm: 267000    # 1 per mille = 0.267 N m
      max_torque_permille: 1000   # 267 N m (limits.T_d.hard)
      encoder: [65536, 1]         # 16-bit resolver
      gear: [1, 1]
      feed: [65536, 1]
      velocity_unit: position_units_per_s
    rpdo:
      - {map: [controlword, target_torque]}              # 0x203, 200 Hz
    tpdo:
      - {map: [position_actual, velocity_actual], every: 1}   # 0x183, 200 Hz
      - {map: [statusword, torque_actual], every: 1}          # 0x283, 200 Hz
  INV_L:                    # load motor inverter
    profile: cia402
    bus: sensors
    node_id: 4
    eds: eds/INV_L.eds
    mode: 10
    lost_link: torque_off
    heartbeat_ms: 20
    consumer_heartbeat_ms: 20
    rpdo_timeout_ms: 20
    emcy_inhibit_ms: 50
    scaling:
      rated_torque_mNm: 267000
      max_torque_permille: 1000
      encoder: [65536, 1]
      gear: [1, 1]
      feed: [65536, 1]
      velocity_unit: position_units_per_s
    rpdo:
      - {map: [controlword, target_torque]}
    tpdo:
      - {map: [position_actual, velocity_actual], every: 1}
      - {map: [statusword, torque_actual], every: 1}

frames:                     # rig/can/config.py: the DBC frames still in use, with their bus
  SHAFT_SPEED:   {rate_hz: 1000, stale_ms: 5,  bus: sensors}   # omega_p, omega_s
  TORQUE:        {rate_hz: 100,  stale_ms: 40, bus: sensors}   # T_in, T_ds, T_lm
  ESTOP:         {rate_hz: 20,   stale_ms: 0,  bus: sensors}   # the button module (the
                            # drives' safe torque off inputs are wired to the button)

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

safe_stop:                  # rig/safety: ramp torques out, keep clamping, then release
  torque_ramp_Nm_per_s: 400 # N m/s, load and drive torque ramp to zero
  shaft_torque_zero_Nm: 5   # N m, below this the shafts are taken to carry no torque
  hold_T_ms: 0.3            # N m, least secondary servo torque kept while torque flows
  timeout_s: 5              # s, release anyway (and report a fault) after this
  unclamped_ramp_Nm_per_s: 4000  # N m/s, the ramp once the secondary servo reports itself
                            # down (no clamping left: every cycle of torque slips the belt)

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
