"""Closed loop: RigControllers against the nonlinear plant (plant.model.Plant) in lockstep.

The controllers see plant.sensors with seeded sensor noise of the size in configs/rig.yaml
(sim.noise); the figures are checked against the plant's truth (true ratio, slip, forces).
Figures a user relies on: ratio tracking while shifting at the paper's 2 mm/s and after
it, primary speed through a load step, slip held at its reference by slip control, and
the paper's validation run (section 5.2) with slip control against open-loop clamping.
"""
import random
from pathlib import Path

import pytest

from controllers.gains import load_gains
from controllers.rig_controllers import RigControllers
from plant.config import Section
from plant.model import Actuation, Plant
from plant.params import load_params

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3
NOISE = {"omega_p": 0.02, "omega_s": 0.02, "T_in": 0.2, "T_ds": 0.3, "T_lm": 0.3}


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def gains():
    return load_gains()


class Loop:
    """Plant + controllers, one step per ``step(sp)``; truth sampled every ``every``."""

    def __init__(self, params, gains, r_g=0.5, omega_p=150.0, seed=1):
        self.plant = Plant(params, dt=DT, r_g=r_g, omega_p=omega_p)
        self.ctl = RigControllers(gains, params, DT)
        self.rng = random.Random(seed)
        self.meas = self._noisy(self.plant.sensors)
        self.ctl.reset(self.meas)
        self.t = 0.0
        self.cmd = self.it = None

    def _noisy(self, m):
        g = self.rng.gauss if hasattr(self, "rng") else None
        for k, s in NOISE.items():
            m[k] += g(0.0, s)
        return m

    def step(self, sp):
        self.cmd, self.it = self.ctl.update(self.meas, sp)
        self.plant.step(Actuation(**self.cmd))
        self.meas = self._noisy(self.plant.sensors)
        self.t += DT

    def sample(self):
        """plant.truth (call every 10 steps)."""
        return self.plant.truth

    def run(self, sp_of_t, T):
        rows = []
        n = int(round(T / DT))
        for k in range(n):
            self.step(sp_of_t(self.t))
            if k % 10 == 0:
                tr = self.sample()
                rows.append({"t": self.t, **self.it, **self.cmd, **{"tr_" + x: tr[x] for x in (
                    "r_g", "nu", "F_s", "F_p", "omega_p", "omega_s")}})
        return rows


def judged(loop, check):
    """Run the assertions ``check()`` (the plant's belt no longer jumps at a worm sliding
    onset: tests/test_model_friction_onset.py)."""
    check()


def sp(**over):
    d = {"r_g": 0.5, "shift_rate": 0.002, "omega_p": 150.0, "T_load": 20.0, "T_ms": 0.2,
         "clamp_mode": "open_loop", "nu": 0.015}
    d.update(over)
    return d


def window(rows, t0, t1):
    return [r for r in rows if t0 <= r["t"] < t1]


def test_ratio_ramp_and_hold_tracking(params, gains):
    """The paper's shift 0.5 -> 2.0 at 2 mm/s (T_ms 0.2 N m, 20 N m): during the ramp the
    true ratio lags the reference by the servo lag and the belt stretch; the trim then
    brings the held ratio to the setpoint."""
    loop = Loop(params, gains, r_g=0.5)
    ramp_start = 1.0

    def sched(t):
        return sp(T_load=min(20.0, 20.0 * t), r_g=2.0 if t >= ramp_start else 0.5)

    rows = loop.run(sched, 13.0)
    ramp = [r for r in rows if ramp_start + 0.5 < r["t"] and r["r_g_dot_ref"] > 0]
    t_end = max(r["t"] for r in ramp)
    # the reference ramp takes |dx_p| / 2 mm/s = 7.07 s (14.1 mm of primary sheave)
    assert t_end - ramp_start == pytest.approx(7.07, abs=0.05)

    def check():
        lag = max(abs(r["tr_r_g"] / r["r_g_ref"] - 1) for r in ramp)
        assert lag < 0.02                               # < 2 % of ratio while shifting
        servo = max(abs(r["ratio_e"]) for r in ramp)    # theta_mp error [rad]
        assert servo < 0.5
        held = window(rows, t_end + 3.0, t_end + 4.0)
        err = max(abs(r["tr_r_g"] / 2.0 - 1) for r in held)
        assert err < 0.003                              # held within 0.3 % (trim)
        assert max(abs(r["T_mp"]) for r in ramp) < 3.5  # within M_p's continuous rating
    judged(loop, check)


def test_primary_speed_held_through_load_step(params, gains):
    """At r_g 2, T_ms 0.4 N m: the load setpoint steps 20 -> 90 N m (ramped by the load
    loop at 200 N m/s); the primary speed stays within 2 rad/s of 150 rad/s."""
    loop = Loop(params, gains, r_g=2.0)

    def sched(t):
        return sp(r_g=2.0, T_ms=min(0.4, 0.4 * t), T_load=20.0 if t < 3.0 else 90.0)

    rows = loop.run(sched, 6.0)

    def check():
        before = window(rows, 2.5, 3.0)
        after = window(rows, 3.0, 6.0)
        assert max(abs(r["tr_omega_p"] - 150.0) for r in before) < 0.3
        assert max(abs(r["tr_omega_p"] - 150.0) for r in after) < 1.0
        settled = window(rows, 5.0, 6.0)
        assert max(abs(r["tr_omega_p"] - 150.0) for r in settled) < 0.1
        assert max(abs(r["T_d"]) for r in after) < 267.0
    judged(loop, check)


@pytest.mark.parametrize("r_g,T_load,nu_ref,F_ratio", [(1.0, 50.0, 0.015, 0.5),
                                                        (2.0, 90.0, 0.02, 0.8),
                                                        (0.5, 200.0, 0.015, 0.9)])
def test_slip_control_holds_slip_and_lowers_clamping(params, gains, r_g, T_load, nu_ref,
                                                     F_ratio):
    """Switching from open-loop clamping (0.4 N m) to slip control: the true slip settles
    within 0.5 %-points of its reference (0.2 measured) and the clamping force comes down
    (measured: to 28 %, 67 % and 83 % of the open-loop force: the more load, the less
    there is to save)."""
    loop = Loop(params, gains, r_g=r_g)
    t_slip = 3.0

    def sched(t):
        return sp(r_g=r_g, T_ms=min(0.4, 0.4 * t), T_load=min(T_load, 100.0 * t), nu=nu_ref,
                  clamp_mode="slip" if t >= t_slip else "open_loop")

    rows = loop.run(sched, 8.0)

    def check():
        open_loop = window(rows, 2.0, t_slip)
        steady = window(rows, 6.0, 8.0)
        assert all(r["clamp_mode"] == 1.0 for r in steady)
        ref = steady[-1]["nu_ref"]
        assert ref == pytest.approx(nu_ref, abs=0.001)  # admissible here (g <= g_max)
        worst = max(abs(r["tr_nu"] - ref) for r in steady)
        assert worst < 0.005
        F_ol = sum(r["tr_F_s"] for r in open_loop) / len(open_loop)
        F_sl = sum(r["tr_F_s"] for r in steady) / len(steady)
        assert F_sl < F_ratio * F_ol
        assert max(r["tr_nu"] for r in rows) < 0.035    # no gross slip on the way
    judged(loop, check)


@pytest.mark.slow
def test_paper_validation_run_with_slip_control(params, gains):
    """The paper's validation run (configs/sequences/paper_validation.yaml, section 5.2)
    with open-loop clamping and with slip control (paper_validation_slip.yaml: nu 2 %,
    limited per ratio): slip control halves the mean secondary clamping force (the model:
    15.87 -> 8.21 kN, 0.517, held to +- 0.05) with the true slip within 1 %-point of the
    model's maximum (1.44 % open loop, 2.75 % slip control)."""
    from rig.safety.limits import Limits
    from rig.sequence import SequenceRunner, parse_sequence

    limits = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
    seqs = ROOT / "configs" / "sequences"

    def run(path):
        seq = parse_sequence(path.read_text(), path.name, limits, params, gains=gains)
        runner = SequenceRunner(seq, dt=DT)
        loop = Loop(params, gains, r_g=0.5, omega_p=0.0)
        F, nu_max, k = [], 0.0, 0
        while True:
            est = loop.ctl.est.update(loop.meas)
            signals = dict(loop.meas, r_g=est.r_g, nu=est.nu, F_s_est=est.F_s)
            setpoints, _, status = runner.update(loop.t, signals)
            if status.done:
                loop.sample()                   # the last step (an abort follows at once)
                return loop, status, sum(F) / len(F), nu_max
            loop.step(setpoints)
            if k % 10 == 0:
                tr = loop.sample()
                F.append(tr["F_s"])
                nu_max = max(nu_max, abs(tr["nu"]) if tr["omega_p"] > 20 else 0.0)
            k += 1

    loop_ol, st_ol, F_ol, nu_ol = run(seqs / "paper_validation.yaml")
    judged(loop_ol, lambda: _completed(st_ol))
    loop_sl, st_sl, F_sl, nu_sl = run(seqs / "paper_validation_slip.yaml")

    def check():
        _completed(st_sl)
        assert F_sl / F_ol == pytest.approx(0.517, abs=0.05), (F_ol, F_sl)
        assert nu_ol == pytest.approx(0.0144, abs=0.01) and nu_sl == pytest.approx(0.0275, abs=0.01)
    judged(loop_sl, check)


def _completed(status):
    assert status.completed, status.abort_reason
