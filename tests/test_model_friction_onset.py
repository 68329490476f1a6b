"""Regression: a sliding onset of the worm mesh must not kick the belt slack (plant/model.py).

The paper's validation run with slip control (configs/sequences/paper_validation_slip.yaml,
the rig's controllers and gains) reaches, at about t = 6.8 s (r_g 0.5, omega_p 150 rad/s, T_ms 0.08 N m, F_s 4.3 kN), a
slow sliding onset of the worm mesh whose LuGre slope falls (the sigma1 term of a
bristle beyond its steady state). With that negative tangent in the step matrix the
linearly implicit step approached its pole (1 + kappa m -> 0): the ratio ring jumped to
10 rad/s within one step, the sheaves to 10 mm/s and the belt went slack (dL 0.057 ->
-0.104 mm, F_s 4.3 kN -> 0 within 10 ms). Physically dL moves at most a few mm/s.
"""
import random
from pathlib import Path

from controllers.gains import load_gains
from controllers.rig_controllers import RigControllers
from plant.config import Section
from plant.model import Actuation, Plant
from support.plant import PARAMS

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3
MAX_DL_RATE = 0.02      # m/s: no actuation moves the belt elongation faster than this
NOISE = {"omega_p": 0.02, "omega_s": 0.02, "T_in": 0.2, "T_ds": 0.3, "T_lm": 0.3}


def _noisy(m, rng):
    """Seeded sensor noise of configs/rig.yaml's size (the run that showed the jump)."""
    for k, s in NOISE.items():
        m[k] += rng.gauss(0.0, s)
    return m


def test_slip_controlled_validation_run_keeps_the_belt_elongation_continuous():
    from rig.safety.limits import Limits
    from rig.sequence import SequenceRunner, parse_sequence

    gains = load_gains()
    limits = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
    path = ROOT / "configs" / "sequences" / "paper_validation_slip.yaml"
    seq = parse_sequence(path.read_text(), path.name, limits, PARAMS, gains=gains)
    assert seq.initial["clamp_mode"] == "slip" and seq.initial["nu"] == 0.02
    runner = SequenceRunner(seq, dt=DT)
    plant = Plant(PARAMS, dt=DT, r_g=0.5, omega_p=0.0)
    ctl = RigControllers(gains, PARAMS, DT)
    rng = random.Random(1)
    meas = _noisy(plant.sensors, rng)
    ctl.reset(meas)
    t, prev, worst, clamped, slip_loop = 0.0, plant.truth, (0.0, 0.0), 0, []
    while t < 8.0:
        est = ctl.est.update(meas)
        sp, _, status = runner.update(t, dict(meas, r_g=est.r_g, nu=est.nu, F_s_est=est.F_s))
        assert not status.done, status.abort_reason
        cmd, internal = ctl.update(meas, sp)
        if internal["clamp_mode"] == 1.0:           # the slip loop sets T_ms
            slip_loop.append(t)
        plant.step(Actuation(T_mp=cmd["T_mp"], T_ms=cmd["T_ms"], T_d=cmd["T_d"], T_l=cmd["T_l"]))
        meas = _noisy(plant.sensors, rng)
        t += DT
        tr = plant.truth
        rate = abs(tr["dL"] - prev["dL"]) / DT
        worst = max(worst, (rate, t))
        if prev["F_s"] > 2e3:
            clamped += 1
            # F_s continuous: no step loses more than 10 % of the clamping force
            assert tr["F_s"] > 0.9 * prev["F_s"], (t, prev["F_s"], tr["F_s"])
        prev = tr
    assert worst[0] < MAX_DL_RATE, worst
    assert clamped > 3000                 # the run was clamped for most of its 8 s
    # the slip loop was in charge over the sliding onset of the worm (at about 6.8 s)
    assert len(slip_loop) > 1000 and min(slip_loop) < 6.0 and max(slip_loop) > 7.9
    assert min(plant._m) >= 0.0           # no negative friction tangent in the matrix
