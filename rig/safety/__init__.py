"""Safety: limits, the rig's state machine with watchdogs and the safe stop.

Pure computation (no I/O, no clock): rig/cycle.py composes it into the update. Modules:
  limits.py      Limits.from_section(rig.yaml limits): clamp(cmd, meas), exceeded(meas, est)
  settings.py    WatchdogConfig / SafeStopConfig.from_section (watchdogs:, safe_stop:)
  watchdogs.py   stale frames, amplifier status, plausibility, overruns, stalls, bus;
                 frame_signals(db)
  safestop.py    the belt-protecting stop profile
  supervisor.py  Supervisor.from_config(rig_section, dt, db, load_ratio):
                 d = update(t, meas, est, ages, health, requests); cmd = commands(d, ctrl, meas)
The faults the rig handles and their injection are rig/faults/.
"""
