"""Pure control computation: no I/O, no clock, no imports from rig/.

    from controllers.gains import load_gains              # configs/controllers.yaml
    from controllers.rig_controllers import RigControllers
    ctl = RigControllers(load_gains(), params, dt=1e-3)   # params: plant.params.load_params()
    ctl.reset(meas)                                       # bumpless start
    commands, internals = ctl.update(meas, setpoints)     # every cycle

Modules: pid (discrete PID), filters (rate limiter, low-pass, notch), estimate (r_g, nu,
F_s shared with safety and replay), ratio (reference, trim, servo PID), clamping (open
loop + velocity feedback + friction ff, modes), slip (slip control), speed (primary speed
and load), gains (the YAML reader), rig_controllers (the composite), bench (timings).
"""
