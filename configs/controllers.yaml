# Controller gains of the Empact rig (paper section 5.1, plus slip control). SI units.
# Read by controllers/gains.py; an unknown key or a value out of range is an error.
# First tuning from the paper's numbers and plant/kinematics.py (see each comment);
# to be retuned on the closed-loop simulated rig.

ratio:                       # controllers/ratio.py: PID theta_mp -> T_mp (paper 5.1)
  kp: 0.5                    # N m/rad: 3.5 Nm at 7 rad of M_p = 0.45 mm of primary sheave
  ki: 2.5                    # N m/(rad s): integral zero at 5 1/s (below the loop's 30 rad/s)
  kd: 0.025                  # N m s/rad on omega_mp_ref - omega_mp (measured rate, no noise
                             # amplification); PD with J_mp ~ 5e-4 kg m^2: about 5 Hz, zeta 0.8,
                             # well below the 21 Hz worm mode
  tau_d: 0.002               # s, derivative filter (acts on the measured rate)
  T_mp_max: 3.5              # N m, continuous rating of M_p (paper section 2)
  T_mp_rate: 200             # N m/s: full torque in 17 ms
  ff_viscous: 0.0            # N m s/rad, times omega_mp_ref (none identified yet)
  ff_coulomb: 0.0            # N m, worm friction ff (none identified yet; the integrator
                             # carries it)
  ff_eps: 2.0                # rad/s, Coulomb ff ramps in over |omega_mp_ref| < ff_eps
  shift_rate_max: 0.01       # m/s, cap on the setpoint shift_rate (paper uses 0.002)
  trim_rate: 2.0             # 1/s, trim of theta_mp_ref on r_g_ref - r_g_est while not
                             # shifting (belt stretch, worm and bearing give): time
                             # constant 0.5 s, far below the 5 Hz servo loop
  trim_max: 0.1              # -, at most 10 % of ratio (r_g 2, 0.4 N m, 90 N m needs 4 %)
  trim_rate_shift: 2.0       # 1/s, the trim also runs while shifting: the stretch error
                             # grows to 1.3 % at r_g 2 (0.2 N m), the servo lag is 0.07 %;
                             # the shift ends on the ratio, not 1.3 % short of it
  trim_band_in: 0.001        # -, after a shift the trim runs until |r_g_ref - r_g_est| <
                             # 0.1 % of r_g_ref, then rests ...
  trim_band_out: 0.005       # -, ... until the error exceeds 0.5 %: an upward correction
                             # at held T_ms opens the secondary sheave against its spindle
                             # friction (upper hysteresis branch: 20.6 kN at 0.4 N m instead
                             # of the paper's 18 kN); a clamping step's belt stretch (0.17 %
                             # at r_g 2, 0.2 -> 0.4 N m) or a load step (0.4 % at 90 N m)
                             # stays inside the band
  hold_band: 0.3             # rad, hold mode (paper 5.2: the worm friction holds the ratio,
                             # T_mp ~ 0 while not shifting): reference at rest and |theta_mp
                             # error| < 0.3 rad (0.25 % of ratio at r_g 2, 0.1 % at 0.5) ...
  hold_delay: 0.2            # s, ... for 0.2 s: T_mp decays to zero ...
  hold_tau: 0.5              # s, ... with this time constant (slowly: a sudden drop lets the
                             # wound-up worm break away)
  hold_exit: 4.0             # rad, the PID re-engages above this error or when the reference
                             # moves (a trim outside its band moves it). Above T_mp_max /
                             # k_worm = 3.2 rad: the motor angle unwinds the worm spring
                             # (1.1 N m/rad) while the worm itself, and so the ratio, stays

clamping:                    # controllers/clamping.py (paper 5.1)
  K_v: 0.003                 # N m s/rad on omega_ms_ref - omega_ms: 10 rad/s lag -> 0.03 Nm
                             # (1.5 kN); damps the 6.9 Hz mode (J ~ 7e-5 kg m^2 at M_s:
                             # zeta ~ K_v / (2 J w) = 0.5), keeps M_s from sticking
  fb_margin: 3.0             # rad/s: the feedback takes at most K_v (|omega_ms_ref| + 3)
                             # away (0.01 N m at rest): a jump of M_s must not unclamp
  T_fric: 0.04               # N m: paper 5.2, 0.4 Nm gives 18 kN not 20 kN -> 2 kN of
                             # friction / 50 kN/Nm
  fric_eps: 2.0              # rad/s, friction ff ramps in over |omega_ms_ref| < fric_eps
                             # (the reference runs at up to about 35 rad/s while shifting)
  T_fric_ramp: 0.03          # N m: friction ff while the open-loop clamping torque ramps (the
                             # spindle travels to take up the force): 0.2 N m settles at
                             # 9.5 kN instead of 8.7 kN (paper 5.2: about 10 kN), the step
                             # to 0.4 N m at 18.9 kN (paper: 18 kN, not 20); at the full
                             # 0.04 N m these are 10.0 and 19.4 kN. Nothing at rest.
  ramp_eps: 0.05             # N m/s, complete above this ramp rate (the sequences ramp at
                             # 0.4 N m/s), linear below
  T_ms_min: 0.0              # N m, least secondary servo command
  T_ms_max: 0.6              # N m, continuous rating of M_s (paper section 2): ~30 kN
  rise: 20.0                 # N m/s: open-loop steps (0.2 -> 0.4 Nm) in 10 ms
  fall: 2.0                  # N m/s: the clamping force falls slower than it rises

slip:                        # controllers/slip.py: clamp_mode "slip" (conclusions, 3.4)
  # T_ms = T_base (1 + u) with T_base the feed-forward and u a PI on e = nu - nu_ref.
  # Quasi-static loop gain: d nu / d u = -g, g = mu/mu' of the traction curve at the slip
  # reference (plant/traction.py): 0.02-0.1 below the maximum, unbounded at it. The PI
  # acts on e/g, so the loop is kp_rel + 2 pi crossover_hz / s whatever the ratio and
  # the reference; 1 Hz is a decade below the 6.9 Hz actuation resonance (paper 3.3) and
  # kp_rel keeps the loop gain there small; the notch takes out what is left.
  crossover_hz: 1.0          # Hz, integral crossover of the slip loop
  kp_rel: 0.1                # -, proportional loop gain (HF): 0.1 at and above 6.9 Hz
  up_factor: 3.0             # -, 3x faster while nu > nu_ref: the slip must not run over
                             # the maximum while the loop catches up (friction makes F_s
                             # fall in steps)
  g_min: 0.005               # -, g below this is taken as g_min (references < 0.5 %)
  g_max: 0.05                # -, the slip reference is limited to where mu/mu' <= 0.05:
                             # there a 10 % drop of F_s costs 0.5 %-points of slip, mu is
                             # about 90 % of its maximum (stable side, paper 3.4): 1.5 %
                             # at r_g 0.5, 1.8 % at 1, 2.2 % at 2 (plant traction curves)
  u_min: -0.6                # -, the loop may lower T_ms to 40 % of the feed-forward
  u_max: 1.0                 # -, and raise it to 200 %
  fall: 0.5                  # N m/s, slowest release: 0.2 Nm (10 kN) in 0.4 s at most
  safety_factor: 1.5         # -, the feed-forward alone keeps mu at mu_max/1.5 (stable
                             # side), with the actuation friction (up to 20 % of F_s at low
                             # torque on the simulated rig) still below mu_max
  torque_source: max         # sensor | setpoint | max: T_s estimate from T_ds (sensor),
                             # the T_load setpoint, or the larger of the two
  tau_T: 0.05                # s, low-pass of the torque estimate (sensor noise and the
                             # driveline modes in T_ds: the ff must not flicker)
  tau_nu: 0.005              # s, low-pass of nu (32 Hz: 2 deg of phase at 1 Hz)
  notch_hz: 6.9              # Hz, lowest actuation resonance (paper 3.3); 0 = off
  notch_q: 0.7               # -, wide: the resonance moves with ratio and friction
  F_s_min: 4000              # N, clamping force floor in slip mode (0.08 Nm)
  nu_ref_max: 0.03           # -, slip references above this are clamped
  nu_gross: 0.035            # -, gross-slip guard: T_ms jumps to the open-loop value
  nu_release: 0.02           # -, the guard lets go once nu < 2 % ...
  hold_time: 0.5             # s, ... for 0.5 s (then the PI lowers T_ms again, bumpless)
  omega_p_min: 30.0          # rad/s, below this slip control hands back to open loop
  omega_p_hyst: 10.0         # rad/s, and takes over again above 40 rad/s
  nu_band: 0.0005            # -, slip error deadband of the PI: inside +-0.05 %-points the
                             # integrator rests (it wound T_ms down against a stuck spindle,
                             # which then broke away and let F_s fall in a step)
  t_pred: 0.05               # s, the guard also fires when nu + 50 ms x dnu/dt > nu_gross:
                             # at LOW the slip ran from 1.5 to 5 % in 150 ms (flat traction
                             # curve past its maximum, spindle stick-slip), faster than the
                             # 6.9 Hz actuation clamps up once nu itself crosses nu_gross
  tau_dnu: 0.02              # s, low-pass of dnu/dt (slip noise 0.02 %: 0.5 %/s of rate)

speed:                       # controllers/speed.py: PI omega_p -> T_d (paper 5.1)
  kp: 6.0                    # N m s/rad on the MOTOR speed omega_d (collocated: damps the
                             # 24.9 Hz converter mode; on omega_p it went unstable at 26.7 Hz):
                             # J 0.3-1.1 kg m^2 seen by the motor -> 1-3 Hz
  ki: 30.0                   # N m/rad on the primary speed omega_p: integral zero at 5 rad/s
  T_d_max: 267               # N m, driving motor maximum (paper section 2)
  T_d_rate: 5000             # N m/s
  omega_p_rate: 50           # rad/s^2, ramp of the speed setpoint (0 -> 150 rad/s in 3 s)
  accel_ff: 1.0              # -, T_d += accel_ff J(r_g) domega_ref/dt with J from the plant
                             # parameters (0.36 kg m^2 at r_g 0.5): the integrator does not
                             # carry the acceleration torque, so a ramp ends on its setpoint
  load_ff: 1.0               # -, T_d += load_ff * r_g * T_load_ramped (eq 17, lossless)

load:                        # controllers/speed.py: T_load -> load motor torque T_l
  T_load_rate: 200           # N m/s at the secondary shaft (20 -> 90 Nm in 0.35 s)
  T_l_max: 267               # N m, load motor maximum (paper section 2)

driver:                      # controllers/road_load.py: the driver on the driving motor
  # F = m a_ref + F_road(v_ref) + PI(v_ref - v) at the wheels (drive_mode driver). The
  # emulated vehicle is an integrator of mass m (1290 kg for configs/vehicles/compact.yaml):
  # kp/m = 1.9 rad/s of speed bandwidth, the integral zero at 0.6 rad/s below it; far below
  # the driveline modes (6.9 Hz and up, paper 3.3) and the road load's 3 Hz filter.
  kp: 2500                   # N s/m
  ki: 1500                   # N/m: a 5 % transmission loss (100 N at 2 kN) is taken up
                             # in about 1 s with 0.07 m/s of speed error
  F_max: 10000               # N, either way: 1290 kg at 7.8 m/s^2
  F_hold: 1500               # N, brake force of a standing vehicle (0.12 g)
  eta_ff: 0.95               # -, transmission efficiency assumed by the feed-forward
                             # (the maps measure 0.90-0.97): less left to the integral
  T_d_rate: 3000             # N m/s, driving torque rate (a 100 N m step in 33 ms)

road_load:                   # controllers/road_load.py: the load motor as the vehicle
  # The virtual vehicle integrates the driveshaft torque; the load motor holds the shaft
  # on it: T_load = LP(T_s) - J_L dw_v/dt + kp (w_l - w_v) + ki int(w_s - w_v).
  kp: 10.0                   # N m s/rad on the load motor's speed (collocated, as the
                             # driving motor's speed loop): J_L 0.25 kg m^2 -> 24 rad/s
  ki: 20.0                   # N m/rad on the secondary shaft speed: zero at 2 rad/s
  tau_ff: 0.005              # s, each of two low-passes on the fed-forward driveshaft
                             # torque: 16 Hz, 0.1 of it left at the 48.9 Hz driveshaft mode
  v_eps: 0.1                 # m/s, below this speed the driver's feed-forward of rolling
                             # resistance fades linearly to zero
