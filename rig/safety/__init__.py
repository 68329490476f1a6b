"""Safety: limits, the rig's state machine with watchdogs and the safe stop, fault injection.

Pure computation (no I/O, no clock): rig/ composes it into the cycle. Modules:
  limits.py      Limits.from_section(rig.yaml limits): clamp(cmd, meas), exceeded(meas, est)
  settings.py    WatchdogConfig / SafeStopConfig.from_section (watchdogs:, safe_stop:)
  watchdogs.py   stale frames, amplifier status, plausibility, overruns, stalls, bus;
                 frame_signals(db), health_from(endpoint.stats, cycle_info, bus_off)
  safestop.py    the belt-protecting stop profile
  supervisor.py  Supervisor.from_config(rig_section, dt, db, load_ratio):
                 d = update(t, meas, est, ages, health, requests); cmd = commands(d, ctrl, meas)
  faults.py      catalogue(), parse_inject("NAME@SECONDS"), Injector (hooks for the sim)
"""
