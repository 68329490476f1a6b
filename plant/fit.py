"""Fit of the unpublished inertias and stiffnesses to the paper's modal figures.

Why: the paper (section 3.3-3.4) gives the eigenfrequencies of its model at r_g0 = 1 but
not the parameter table.  This script is the provenance of the values marked "fitted"
in configs/plant/empact.yaml: it starts from physically plausible estimates (the
``PRIOR`` below, each with its reasoning) and moves the free ones, as log-parameters
within physical bounds, by scipy.optimize.least_squares against all targets at once:

* undamped elastic modes below 100 Hz: 6.9, 21.0, 24.9, 48.9, 75.7 Hz (section 3.3);
* the end of the root locus (nu -> 0, belt rigid, plant/modal.py): the primary-shaft
  mode at 32.7 Hz and the chain mode at 68.9 Hz (section 3.4);
* mode shapes (section 3.3, ``SHAPES``): the spring named by the paper holds the largest
  share of each mode's potential energy;
* the point where the real pair meets on the real axis, about 11 Hz (section 3.4), at
  half weight;
* a weak pull (weight ``PRIOR_WEIGHT`` per decade) towards the prior, so that the
  under-determined fit has one answer close to the physical estimates.

    python3 -m plant.fit            # print targets vs model
    python3 -m plant.fit --write    # also write the values into configs/plant/empact.yaml

Only plant/ code is used, so the fitted model is exactly the one the simulator runs.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from plant.linear import SPRINGS, assemble
from plant.modal import HIGH_HZ, real_pair_merge, rigid_belt_modes, undamped_modes
from plant.params import PlantParams, default_path, load_params

__all__ = ["FREE", "TARGET_UNDAMPED_HZ", "TARGET_RIGID_BELT_HZ", "with_values", "evaluate",
           "fit", "write_yaml", "main"]

TARGET_UNDAMPED_HZ = (6.9, 21.0, 24.9, 48.9, 75.7)     # section 3.3
TARGET_RIGID_BELT_HZ = {3: 32.7, 4: 68.9}               # section 3.4: 4th, 5th low mode
TARGET_MERGE_HZ = 11.0           # section 3.4: the real pair meets "at approximately 11 Hz"
MERGE_WEIGHT = 0.5               # it is "approximately": half the weight of a frequency

# Free parameter -> (section, lower bound, upper bound, prior and why).
FREE = {
    "J_d": ("inertia", 0.05, 0.6, 0.20, "267 Nm / 81 kW motor rotor (0.1-0.3) + converter pump"),
    "J_p": ("inertia", 0.015, 0.15, 0.05, "shaft + two sheaves of 2-3 kg at r <= 80 mm + turbine"),
    "J_s": ("inertia", 0.008, 0.10, 0.02, "shaft + two sheaves + final drive pinion"),
    "J_l": ("inertia", 0.05, 0.8, 0.20, "load motor rotor + fixed gear"),
    "J_mp": ("inertia", 1e-4, 1.5e-3, 4e-4, "3.5 Nm brushed DC servo rotor, 1-15 kg cm^2"),
    "J_ms": ("inertia", 1.5e-5, 2.5e-4, 6e-5, "0.6 Nm brushless servo rotor, 0.2-2.5 kg cm^2"),
    "J_spindle": ("inertia", 5e-4, 6e-3, 3e-3, "roller-screw nut, 2-3 kg, OD 80-90 mm"),
    "J_ring_s": ("inertia", 2e-3, 1.2e-2, 4e-3, "clamping ring with the large sprocket"),
    "J_ring_p": ("inertia", 1e-3, 1.5e-2, 5e-3, "ratio ring with the worm gear"),
    "k_worm": ("stiffness", 0.05, 200.0, 1.0, "worm, bearings, coupling at the servo"),
    "k_chain": ("stiffness", 50.0, 1e5, 1000.0, "chain span at the clamping ring"),
    "k_bearing_p": ("stiffness", 1e8, 1e9, 5e8, "thrust bearing, 1e8-1e9 N/m"),
    "k_bearing_s": ("stiffness", 1e8, 1e9, 5e8, "thrust bearing, 1e8-1e9 N/m"),
    "k_bend_p": ("stiffness", 5e5, 3e7, 3e6, "pulley tilt stiffness (shaft, bearings, sheave)"),
    "k_bend_s": ("stiffness", 5e5, 3e7, 3e6, "pulley tilt stiffness (shaft, bearings, sheave)"),
    "k_tc": ("stiffness", 200.0, 5000.0, 1000.0, "lock-up damper springs"),
    "k_ds": ("stiffness", 5e3, 3e5, 4e4, "driveshaft behind a 4:1 final drive"),
}
PRIOR_WEIGHT = 0.02          # residual per decade of departure from the prior
SHAPE_WEIGHT = 0.5           # residual per unit energy share below the required share
FIT_NOTE = "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4)"


def with_values(params: PlantParams, values: dict) -> PlantParams:
    """params with the named inertia/stiffness fields replaced."""
    groups: dict = {}
    for name, value in values.items():
        groups.setdefault(FREE[name][0], {})[name] = float(value)
    return replace(params, **{sec: replace(getattr(params, sec), **vals)
                              for sec, vals in groups.items()})


def evaluate(params: PlantParams) -> dict:
    """The fitted figures of a parameter set at r_g0 = 1."""
    lm = assemble(params, 1.0)
    m = undamped_modes(lm=lm)
    low = [i for i in range(m.rigid, len(m.hz)) if m.hz[i] < HIGH_HZ]
    belt = rigid_belt_modes(lm)
    belt_low = [f for f in belt[2:] if f < HIGH_HZ]
    merge = real_pair_merge(lm)
    return {"rigid": m.rigid, "undamped_hz": [float(m.hz[i]) for i in low],
            "high": int(np.sum(m.hz >= HIGH_HZ)), "rigid_belt_hz": [float(f) for f in belt_low],
            "energy": [m.energy[i] for i in low], "labels": [m.label(i) for i in low],
            "merge_hz": abs(merge[1]) / (2 * math.pi) if merge else None,
            "merge_c_br": merge[0] if merge else None}


# Section 3.3: the spring that must hold the largest share of each low mode, and the
# least share of it.  (6.9 Hz: the chain with bearings, belt and bending, so only a
# minimum; the mass coupling that moves 75.7 -> 68.9 Hz lets theta_s, hence the
# driveshaft, take part in the chain mode.)
SHAPES = ((None, "chain", 0.25), ("worm", "worm", 0.6), ("converter", "converter", 0.6),
          ("driveshaft", "driveshaft", 0.5), ("chain", "chain", 0.45))


def _shape_violations(ev: dict) -> list:
    """Amounts by which the low modes miss the shapes of section 3.3 (0 where they match)."""
    out = []
    for i, (largest, spring, least) in enumerate(SHAPES):
        e = np.abs(ev["energy"][i]) if i < len(ev["energy"]) else np.zeros(len(SPRINGS))
        j = SPRINGS.index(spring)
        out.append(max(0.0, least - e[j]))
        if largest is not None:
            out.append(max(0.0, float(np.max(e)) - e[SPRINGS.index(largest)]))
    return out


def _residuals(x: np.ndarray, base: PlantParams, names: list) -> np.ndarray:
    values = dict(zip(names, np.exp(x)))
    ev = evaluate(with_values(base, values))
    und, belt = ev["undamped_hz"], ev["rigid_belt_hz"]
    res = []
    for i, f in enumerate(TARGET_UNDAMPED_HZ):
        res.append(math.log(und[i] / f) if i < len(und) else 3.0)
    for i, f in TARGET_RIGID_BELT_HZ.items():
        res.append(math.log(belt[i] / f) if i < len(belt) else 3.0)
    res.append(len(und) - 5.0)
    res.append(MERGE_WEIGHT * math.log(ev["merge_hz"] / TARGET_MERGE_HZ) if ev["merge_hz"] else 3.0)
    res.extend(SHAPE_WEIGHT * v for v in _shape_violations(ev))
    for name, xi in zip(names, x):
        res.append(PRIOR_WEIGHT * (xi - math.log(FREE[name][3])) / math.log(10.0))
    return np.array(res)


def fit(base: PlantParams | None = None) -> tuple[dict, dict]:
    """(values, figures): the least-squares fit from the prior, and its figures."""
    base = base or load_params()
    names = list(FREE)
    x0 = np.log([FREE[n][3] for n in names])
    lo = np.log([FREE[n][1] for n in names])
    hi = np.log([FREE[n][2] for n in names])
    sol = least_squares(_residuals, x0, bounds=(lo, hi), args=(base, names),
                        x_scale=1.0, diff_step=1e-6, xtol=1e-12, ftol=1e-12, max_nfev=4000)
    values = dict(zip(names, np.exp(sol.x)))
    return values, evaluate(with_values(base, values))


def write_yaml(values: dict, path: Path | None = None) -> None:
    """Put the fitted values into the YAML, keeping its layout; source estimate, fit note."""
    path = Path(path or default_path())
    text = path.read_text(encoding="utf-8")
    for name, value in values.items():
        pat = re.compile(rf"^(\s+{re.escape(name)}:\s*\{{value: )[^,]+(, unit: [^,]+, source: )"
                         rf"[a-z]+(?:, note: \"[^\"]*\")?\}}", re.M)
        new, n = pat.subn(lambda m: f"{m.group(1)}{value:.5g}{m.group(2)}estimate, note: "
                                    f"\"{FIT_NOTE}; prior {FREE[name][3]:g}: {FREE[name][4]}\"}}",
                          text)
        if n != 1:
            raise SystemExit(f"{path}: cannot find the entry of {name}")
        text = new
    path.write_text(text, encoding="utf-8")


def _report(ev: dict) -> str:
    lines = ["mode                 target [Hz]   model [Hz]"]
    for t, f in zip(TARGET_UNDAMPED_HZ, ev["undamped_hz"]):
        lines.append(f"undamped             {t:10.1f}   {f:10.2f}   ({(f / t - 1) * 100:+.1f} %)")
    for i, t in TARGET_RIGID_BELT_HZ.items():
        f = ev["rigid_belt_hz"][i]
        lines.append(f"locus end (nu -> 0)  {t:10.1f}   {f:10.2f}   ({(f / t - 1) * 100:+.1f} %)")
    if ev["merge_hz"]:
        lines.append(f"real pair merge      {TARGET_MERGE_HZ:10.1f}   {ev['merge_hz']:10.2f}   "
                     f"(at c_br = {ev['merge_c_br']:.3g} N m s/rad)")
    lines.append(f"rigid-body modes {ev['rigid']}, modes above {HIGH_HZ:g} Hz {ev['high']}")
    for f, label in zip(ev["undamped_hz"], ev["labels"]):
        lines.append(f"  {f:6.2f} Hz: {label}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m plant.fit", description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="write the values into the YAML")
    args = ap.parse_args(argv)
    values, ev = fit()
    for name, value in values.items():
        print(f"{name:12s} {value:12.5g}   (prior {FREE[name][3]:g}, bounds "
              f"{FREE[name][1]:g}..{FREE[name][2]:g})")
    print(_report(ev))
    if args.write:
        write_yaml(values)
        print(f"written to {default_path()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
