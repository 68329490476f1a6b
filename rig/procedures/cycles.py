"""Drive cycles: vehicle speed over time. NEDC built in from its definition, any other
cycle (WLTC, FTP-75, a measured one) from a CSV file through the profile reader.

NEDC (UN ECE Regulation No. 83, Annex 4a, Appendix 1; also 70/220/EEC as amended by
98/69/EC): four elementary urban cycles (ECE-15, 195 s each) and one extra-urban cycle
(EUDC, 400 s), 1180 s, 11.0 km, 120 km/h at most, 33.6 km/h on average. Each is written
here as its table of operations: (duration [s], speed at the end [km/h]), the speed
linear within an operation (acceleration, steady speed, deceleration, idling, and the
gear changes of a manual gearbox, at constant speed except the ECE's last, 35 -> 32 km/h).
"""
from __future__ import annotations

from rig.sequence.profile import Series

__all__ = ["ECE15", "EUDC", "BUILT_IN", "built_in", "segments_series", "KMH"]

KMH = 1.0 / 3.6       # m/s per km/h

# ECE-15 elementary urban cycle, operations 1-25 of the regulation's table
ECE15 = ((11, 0), (4, 15), (8, 15), (2, 10), (3, 0), (21, 0), (5, 15), (2, 15), (5, 32),
         (24, 32), (8, 10), (3, 0), (21, 0), (5, 15), (2, 15), (9, 35), (2, 35), (8, 50),
         (12, 50), (8, 35), (13, 35), (2, 32), (7, 10), (3, 0), (7, 0))
# EUDC extra-urban cycle, operations 1-21
EUDC = ((20, 0), (5, 15), (2, 15), (9, 35), (2, 35), (8, 50), (2, 50), (13, 70), (50, 70),
        (8, 50), (69, 50), (13, 70), (50, 70), (35, 100), (30, 100), (20, 120), (10, 120),
        (16, 80), (8, 50), (10, 0), (20, 0))
BUILT_IN = {"NEDC": ECE15 * 4 + EUDC, "ECE15": ECE15, "EUDC": EUDC}


def segments_series(ops, name: str = "") -> Series:
    """The cycle of operations ``ops`` ((duration s, end speed km/h), from standstill) as
    a Series of v_vehicle [m/s] at the operations' corners."""
    t, v = [0.0], [0.0]
    for duration, speed in ops:
        t.append(t[-1] + float(duration))
        v.append(float(speed) * KMH)
    return Series(tuple(t), {"v_vehicle": tuple(v)}, (), name)


def built_in(name: str) -> Series:
    """A built-in cycle by name (BUILT_IN: NEDC, ECE15, EUDC). KeyError if unknown."""
    return segments_series(BUILT_IN[name], name)
