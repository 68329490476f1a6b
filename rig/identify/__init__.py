"""`rig identify`: model parameters fitted to rig logs (docs/identification.md).

    recording  a log read once: the devices' torques per step, the logged measurements
    residual   the model driven by a recording (rig.replay.plant's path), the weighted
               residual against the measurements, evaluated in parallel processes
    traction   the model-free traction estimate from steady windows (mu against slip)
    run        the whole identification: read, fit (plant/identify.py), report, overlay
    plots      Figure 8 before and after, and the traction points over the curves

`rig bench --json identify` is bench/identify.py.
"""
