"""The sequence executor: ramps, holds, waits with timeouts, shifts, repeat, abort rules.

Pure and deterministic: time is given, so every figure here is exact.
"""
from pathlib import Path

import pytest

from controllers.gains import load_gains
from plant.config import ConfigError, Section
from plant.params import load_params
from rig.safety.limits import Limits
from rig.sequence import SequenceRunner, parse_sequence
from rig.sequence.setpoints import SETPOINTS

ROOT = Path(__file__).resolve().parents[1]
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()
DT = 1e-3


def runner(steps: str, head: str = "", dt: float = DT) -> SequenceRunner:
    text = "name: t\ninitial: {T_ms: 0.3}\n" + head + "steps:\n" + steps
    return SequenceRunner(parse_sequence(text, "x.yaml", LIMITS, PARAMS, gains=GAINS), dt)


def run_until(run: SequenceRunner, t_end: float, signals=None, dt: float = DT):
    """Step from 0 to t_end at dt; returns {time: setpoints}, all events, the last status."""
    out, events, k, st = {}, [], 0, None
    while k * dt <= t_end + 1e-12:
        t = k * dt
        sig = signals(t, run.setpoints) if callable(signals) else (signals or {})
        sp, ev, st = run.update(t, sig)
        out[round(t, 9)] = sp
        events += [f"{t:.3f} {e}" for e in ev]
        k += 1
    return out, events, st


def test_ramp_by_rate_values_and_exact_end():
    run = runner("  - {name: load, ramp: {T_load: 20, rate: 20}}\n  - {hold: 1}\n")
    sp, _, _ = run_until(run, 1.5)
    assert sp[0.0]["T_load"] == 0.0
    assert sp[0.25]["T_load"] == pytest.approx(5.0, abs=1e-9)
    assert sp[0.5]["T_load"] == pytest.approx(10.0, abs=1e-9)
    assert sp[1.0]["T_load"] == 20.0 and sp[1.5]["T_load"] == 20.0   # exactly the target


def test_ramp_by_duration_of_two_setpoints_after_a_hold():
    run = runner("  - {hold: 1}\n  - {name: both, ramp: {omega_p: 150, T_ms: 0.5, duration: 5}}\n"
                 "  - {hold: 1}\n")
    sp, _, _ = run_until(run, 7)
    assert sp[1.0]["omega_p"] == 0.0 and sp[1.0]["T_ms"] == 0.3
    assert sp[3.0]["omega_p"] == pytest.approx(60.0) and sp[3.0]["T_ms"] == pytest.approx(0.38)
    assert sp[6.0]["omega_p"] == 150.0 and sp[6.0]["T_ms"] == 0.5


def test_a_rounded_ramp_fades_its_rate_in_and_out_and_takes_round_longer():
    """`round: S` (rig.sequence.model.ramp_fraction): the ramp lasts its linear time plus
    S, its rate rises from 0 to the written rate and falls back to 0 at the end (the
    slope is continuous, its peak the rate), the path is the linear one's. The control:
    without `round` the rate is the written one up to the last cycle."""
    import numpy as np
    from rig.sequence import load_sequence
    seq = parse_sequence("name: t\ninitial: {T_ms: 0.3}\nsteps:\n"
                         "  - {name: down, ramp: {omega_p: 100, rate: 50, round: 0.5}}\n"
                         "  - {hold: 0.5}\n", "x.yaml", LIMITS, PARAMS, gains=GAINS)
    assert seq.steps[0].duration == pytest.approx(2.5) and seq.total == pytest.approx(3.0)
    assert "corners rounded over 0.5 s" in seq.steps[0].describe()

    def slopes(rounded: str):
        run = runner("  - {ramp: {omega_p: 100, rate: 50" + rounded + "}}\n  - {hold: 0.5}\n")
        sp, _, _ = run_until(run, 3.0)
        t = np.array(sorted(sp))
        w = np.array([sp[k]["omega_p"] for k in t])
        return t, w, np.diff(w) / DT
    t, w, a = slopes(", round: 0.5")
    assert w[0] == 0.0 and w[-1] == 100.0 and np.all(np.diff(w) >= 0)
    assert a.max() == pytest.approx(50.0, rel=1e-3)                  # the written rate
    assert a[0] < 0.1 and a[2499] < 0.1 and a[2500:].max() == 0.0   # fades in and out
    assert np.abs(np.diff(a)).max() < 0.5                             # no step in the rate
    assert w[np.searchsorted(t, 1.25)] == pytest.approx(50.0, abs=1e-6)  # symmetric
    _, _, a_lin = slopes("")
    assert a_lin[1999] == pytest.approx(50.0) and a_lin[2000:].max() == 0.0
    with pytest.raises(ConfigError, match=r"round: must be >= 0"):
        load_sequence("x.yaml", LIMITS, PARAMS, gains=GAINS,
                      text="name: t\nsteps:\n  - {ramp: {omega_p: 10, rate: 5, round: -1}}\n")


def test_set_is_immediate_and_all_setpoints_are_always_given():
    run = runner("  - {hold: 0.5}\n  - {name: s, set: {clamp_mode: slip, nu: 0.03}}\n  - {hold: 1}\n")
    sp, events, _ = run_until(run, 1)
    assert set(sp[0.0]) == set(SETPOINTS)
    assert sp[0.499]["clamp_mode"] == "open_loop"
    assert sp[0.5]["clamp_mode"] == "slip" and sp[0.5]["nu"] == 0.03
    assert "0.500 step 2/3 's' started" in events and "0.500 step 2/3 's' completed after 0.000 s" in events


def test_schedule_does_not_depend_on_dt():
    steps = ("  - {ramp: {omega_p: 100, rate: 30}}\n  - {hold: 0.3333}\n"
             "  - {ramp: {T_load: 40, duration: 0.777}}\n  - {hold: 1}\n")
    a, _, _ = run_until(runner(steps, dt=1e-3), 5.5, dt=1e-3)
    b, _, _ = run_until(runner(steps, dt=2.5e-4), 5.5, dt=2.5e-4)
    for t in (0.5, 3.3, 3.6, 3.9, 4.2, 5.5):
        assert a[t]["omega_p"] == pytest.approx(b[t]["omega_p"], abs=1e-9)
        assert a[t]["T_load"] == pytest.approx(b[t]["T_load"], abs=1e-9)


def test_wait_until_condition():
    run = runner("  - {name: w, wait: {until: 'omega_p > 148 and abs(nu) < 0.02', timeout: 10}}\n"
                 "  - {name: after, set: {T_load: 5}}\n")
    sig = lambda t, sp: {"omega_p": 100 + 20 * t, "nu": 0.01}      # > 148 from t = 2.4
    sp, events, st = run_until(run, 3, sig)
    assert sp[2.4]["T_load"] == 0 and sp[2.401]["T_load"] == 5
    assert "2.401 step 1/2 'w' completed after 2.401 s" in events
    assert st.completed


def test_wait_timeout_aborts_with_reason():
    run = runner("  - {name: w, wait: {until: 'omega_p > 148', timeout: 2}}\n  - {set: {T_load: 5}}\n")
    sp, events, st = run_until(run, 3, {"omega_p": 100.0})
    assert st.done and not st.completed
    assert st.abort_reason == "step 1/2 'w' timed out after 2 s waiting for 'omega_p > 148'"
    assert events[-1] == ("2.000 sequence 't' aborted in step 1/2 'w': " + st.abort_reason)
    assert sp[3.0]["T_load"] == 0        # the next step never ran


def test_wait_timeout_can_continue():
    run = runner("  - {name: w, wait: {until: 'omega_p > 148', timeout: 2, on_timeout: continue}}\n"
                 "  - {name: next, set: {T_load: 5}}\n")
    sp, events, st = run_until(run, 3, {"omega_p": 100.0})
    assert st.completed and sp[2.0]["T_load"] == 5 and sp[1.999]["T_load"] == 0
    assert ("2.000 step 1/2 'w' timed out after 2 s waiting for 'omega_p > 148'; continuing"
            in events)


def test_missing_or_bad_signal_never_satisfies_and_never_crashes():
    run = runner("  - {name: w, wait: {until: 'omega_p > 1', timeout: 1}}\n",
                 head="abort:\n  - {when: 'nu > 0.05', reason: slip}\n")
    _, _, st = run_until(run, 0.5, {"nu": "garbage", "omega_p": None})
    assert not st.done
    _, _, st = run_until(runner("  - {name: w, wait: {until: 'omega_p > 1', timeout: 1}}\n"), 2)
    assert st.abort_reason.startswith("step 1/1 'w' timed out")


def test_shift_passes_r_g_and_rate_and_waits_for_the_estimate():
    run = runner("  - {name: up, shift: {r_g: 2.0, rate: 0.002, timeout: 20}}\n  - {hold: 1}\n")
    step = run.seq.steps[0]
    # the estimate follows the commanded sheave speed through the kinematics
    from plant.kinematics import Kinematics
    kin = Kinematics(PARAMS)

    x0, x1 = kin.sheaves_for_ratio(0.5)[0], kin.sheaves_for_ratio(2.0)[0]

    def sig(t, sp):     # sheave at the commanded speed; r_g by the rigid inverse map
        x = min(x1, x0 + sp["shift_rate"] * t)
        return {"r_g": kin.ratio_from_servo(kin.servo_angles_for_sheaves(x, 0.0)[0])}
    sp, events, st = run_until(run, 8.5, sig, dt=0.01)
    assert sp[0.0]["r_g"] == 2.0 and sp[0.0]["shift_rate"] == 0.002   # passed at once
    done = next(e for e in events if "'up' completed" in e)
    t_done = float(done.split()[0])
    # arrives within tolerance 0.01 of 2.0 slightly before the full kinematic time
    assert step.duration - 0.2 < t_done <= step.duration + 0.011
    assert st.completed


def test_shift_timeout_aborts():
    run = runner("  - {name: up, shift: {r_g: 1.0, timeout: 3}}\n")
    _, _, st = run_until(run, 4, {"r_g": 0.5})
    assert st.abort_reason == ("step 1/1 'up' timed out after 3 s shifting to r_g 1 "
                               "(0.99 <= r_g <= 1.01)")


def test_repeat_runs_count_times():
    run = runner("  - name: cyc\n    repeat:\n      count: 3\n      steps:\n"
                 "        - {name: up, ramp: {T_load: 10, duration: 0.5}}\n"
                 "        - {name: down, ramp: {T_load: 0, duration: 0.5}}\n")
    sp, events, st = run_until(run, 3.2)
    starts = [e for e in events if e.endswith("started") and "step" in e]
    assert [e.split(" ", 1)[1] for e in starts] == [
        f"step {i}/6 'cyc {k}/3: {n}' started"
        for i, (k, n) in enumerate([(k, n) for k in (1, 2, 3) for n in ("up", "down")], 1)]
    assert [sp[t]["T_load"] for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)] == [10, 0, 10, 0, 10, 0]
    assert st.completed and st.elapsed == pytest.approx(3.0)


def test_abort_rule_fires_only_when_its_condition_holds():
    head = "abort:\n  - {when: 'abs(nu) > 0.05 and omega_p > 20', reason: belt slip}\n"
    run = runner("  - {hold: 10}\n", head=head)
    _, _, st = run_until(run, 1, {"nu": 0.2, "omega_p": 10.0})     # slow: not judged
    assert not st.done
    sp, ev, st = run.update(1.001, {"nu": -0.06, "omega_p": 50.0})
    assert st.done and st.abort_reason == "belt slip (abs(nu) > 0.05 and omega_p > 20)"
    assert ev == ["sequence 't' aborted in step 1/1 'hold': belt slip "
                  "(abs(nu) > 0.05 and omega_p > 20)"]
    # after the end the setpoints stay and nothing more happens
    sp2, ev2, st2 = run.update(2.0, {})
    assert sp2 == sp and ev2 == [] and st2.abort_reason == st.abort_reason


def test_abort_rule_on_a_setpoint():
    head = "abort:\n  - {when: 'set.omega_p > 50 and omega_p < 10', reason: shaft not turning}\n"
    run = runner("  - {ramp: {omega_p: 100, rate: 50}}\n  - {hold: 1}\n", head=head)
    _, _, st = run_until(run, 2, {"omega_p": 0.0})
    # set.omega_p passes 50 at t = 1.001; the rules judge the setpoints the rig follows,
    # i.e. those sent in the previous cycle, so the abort comes one cycle later
    assert st.abort_reason.startswith("shaft not turning") and st.elapsed == pytest.approx(1.002)


def test_status_progress_and_total():
    """One total for the whole run, the nominal one (a wait ends at once as planned):
    the bar's fraction is the position in that schedule, a wait that takes longer holds
    it, and the total never moves."""
    run = runner("  - {name: a, hold: 2}\n  - {name: w, wait: {until: 'omega_p > 1', timeout: 10}}\n"
                 "  - {name: b, hold: 3}\n")
    assert (run.seq.total, run.seq.longest, run.seq.schedule) == (5, 15, (0, 2, 2))
    _, _, st = run.update(0.0, {})
    assert (st.index, st.count, st.name, st.total, st.progress) == (0, 3, "a", 5, 0)
    _, _, st = run.update(1.0, {})
    assert st.progress == pytest.approx(0.2)
    _, _, st = run.update(3.0, {})
    assert (st.name, st.step_elapsed, st.total, st.progress) == ("w", 1.0, 5, 0.4)
    _, _, st = run.update(4.0, {"omega_p": 2.0})       # the wait ends 2 s late
    assert (st.name, st.total, st.progress) == ("b", 5, 0.4)
    _, _, st = run.update(5.5, {})
    assert (st.total, st.progress) == (5, 0.7)
    _, ev, st = run.update(7.0, {})
    assert st.completed and st.index == 3 and st.progress == 1.0 and st.total == 5
    assert st.elapsed == 7.0
    assert ev[-1] == "sequence 't' completed in 7.000 s"


def test_first_update_announces_the_sequence_and_time_may_start_anywhere():
    run = runner("  - {name: a, ramp: {T_load: 10, duration: 1}}\n")
    sp, ev, st = run.update(100.0, {})
    assert ev == ["sequence 't' started: 1 steps, nominal 1.0 s, at most 1.0 s", "step 1/1 'a' started"]
    sp, _, _ = run.update(100.5, {})
    assert sp["T_load"] == pytest.approx(5.0)
    sp, _, st = run.update(100.25, {})                  # time never runs backwards
    assert sp["T_load"] == pytest.approx(5.0) and st.elapsed == 0.5


def test_same_inputs_same_outputs():
    steps = "  - {ramp: {omega_p: 150, rate: 30}}\n  - {shift: {r_g: 1.0}}\n  - {hold: 1}\n"
    sig = lambda t, sp: {"r_g": min(1.0, 0.5 + 0.2 * t), "omega_p": 30 * t}
    a = run_until(runner(steps), 8, sig)
    b = run_until(runner(steps), 8, sig)
    assert a == b
