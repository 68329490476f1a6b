"""The fixed-step loop: absolute deadlines, stall resync, overruns, lockstep determinism.

No test depends on real timing: RealClock runs on a fake time source whose sleeps
overshoot by an injected jitter and whose cycles take an injected work time.
"""
import random
import subprocess
import sys
from pathlib import Path

import pytest

from plant.config import ConfigError, Section
from rig import rt
from rig.loop import CycleInfo, LockstepClock, Loop, LoopConfig, RealClock, run

MS = 1_000_000
ROOT = Path(__file__).resolve().parents[1]


class FakeTime:
    """A monotonic clock in ns: each read advances ``tick`` ns (a spin makes progress);
    a sleep wakes ``jitter()`` ns after its target; ``work(ns)`` burns time."""

    def __init__(self, start=10_000 * MS, tick=100, jitter=lambda: 0):
        self.t, self.tick, self.jitter = start, tick, jitter
        self.sleeps = []

    def now(self):
        self.t += self.tick
        return self.t

    def sleep_until(self, target):
        self.sleeps.append(target)
        self.t = max(self.t, target) + self.jitter()

    def work(self, ns):
        self.t += ns


def make(ft, dt=1e-3, spin_us=200, resync_ms=5.0):
    clock = RealClock(dt, spin_us, now=ft.now, sleep_until=ft.sleep_until)
    return Loop(clock, stall_resync_ms=resync_ms)


def record(loop, ft, n, work_ns=50_000, stall_at=None, stall_ns=0):
    """Run n cycles, each taking work_ns (one takes stall_ns more); keep a copy of each
    cycle's info and the fake time at which its work started."""
    seen = []

    def cycle(info: CycleInfo):
        d = info.as_dict()
        d["start"] = ft.t
        seen.append(d)
        ft.work(work_ns + (stall_ns if info.cycle == stall_at else 0))
        return True

    stats = loop.run(cycle, max_cycles=n)
    return seen, stats


def test_resync_after_40ms_stall_skips_without_burst():
    ft = FakeTime()
    loop = make(ft)
    seen, stats = record(loop, ft, 300, stall_at=100, stall_ns=40 * MS)
    # the stalled cycle ran past its next deadline: one overrun, reported on the next cycle
    assert stats["overruns"] == 1
    after = seen[101]
    assert after["overrun"] is True and after["overruns"] == 1
    # 40 deadlines of 1 ms passed during the stall: all skipped, counted, reported
    assert stats["missed"] == 40 == after["skipped"] == after["missed"]
    assert stats["stalls"] == 1
    assert 39_000 <= after["stall_us"] <= 40_000
    assert after["lateness_us"] == pytest.approx(after["stall_us"])
    assert seen[102]["skipped"] == 0 and seen[102]["stall_us"] == 0.0
    # no catch-up burst: after the stall every cycle is one step after the previous one,
    # on a new grid anchored at the wake-up
    grid0 = after["t_ns"]
    for k, c in enumerate(seen[101:], start=0):
        assert c["t_ns"] == grid0 + k * MS
    starts = [c["start"] for c in seen[101:]]
    assert min(b - a for a, b in zip(starts, starts[1:])) >= MS - 1000
    # before the stall: the original grid
    t0 = seen[0]["t_ns"]
    assert all(c["t_ns"] == t0 + k * MS for k, c in enumerate(seen[:101]))
    # the rig clock jumped by the stall: the watchdogs see it in t
    assert after["t"] - seen[100]["t"] == pytest.approx(0.04 + 0.00005, abs=2e-5)


def test_small_lateness_is_caught_up_on_the_original_grid():
    ft = FakeTime()
    loop = make(ft, resync_ms=5.0)
    seen, stats = record(loop, ft, 50, stall_at=10, stall_ns=3 * MS)
    # the late cycle and the two catch-up cycles after it each end past their next deadline
    assert stats["missed"] == 0 and stats["stalls"] == 0 and stats["overruns"] == 3
    t0 = seen[0]["t_ns"]
    assert [c["t_ns"] - t0 for c in seen] == [k * MS for k in range(50)]
    assert seen[11]["lateness_us"] > 2000          # late, run at once, then caught up
    assert seen[20]["lateness_us"] < 10


def test_deadlines_are_absolute_no_drift_over_10000_cycles():
    rnd = random.Random(7)
    ft = FakeTime(jitter=lambda: rnd.randrange(0, 400_000))   # sleeps overshoot up to 400 us
    loop = make(ft, spin_us=200)
    work = [rnd.randrange(10_000, 300_000) for _ in range(10_000)]
    starts, t_ns = [], []

    def cycle(info):
        t_ns.append(info.t_ns)
        starts.append(ft.t)
        ft.work(work[info.cycle])
        return True

    stats = loop.run(cycle, max_cycles=10_000)
    t0 = t_ns[0]
    assert t_ns == [t0 + k * MS for k in range(10_000)]
    # each wake-up is at or after its deadline and within the jitter of it: no drift
    late = [s - d for s, d in zip(starts, t_ns)]
    assert min(late) >= 0 and max(late) < 400_000 + 10_000
    assert stats["missed"] == 0 and stats["overruns"] == 0
    assert ft.t - t0 < 10_001 * MS
    # the sleeper was always asked for deadline - spin_us, an absolute time
    assert len(ft.sleeps) > 9000
    assert set(ft.sleeps) <= {d - 200_000 for d in t_ns}
    assert 0 < stats["lateness_us_p50"] <= stats["lateness_us_p99"] <= stats["lateness_us_max"]


def test_stop_on_false_and_stop_method():
    ft = FakeTime()
    loop = make(ft)
    stats = loop.run(lambda info: info.cycle < 9)
    assert stats["cycles"] == 10
    loop2 = make(FakeTime())
    stats = loop2.run(lambda info: loop2.stop() if info.cycle == 4 else True)
    assert stats["cycles"] == 5


def test_lockstep_is_deterministic_and_exact():
    def one_run():
        clock = LockstepClock(1e-3, fast=True)
        out = []
        state = {"x": 0.0}

        def cycle(info):
            state["x"] += 0.5 * state["x"] * 1e-3 + info.t
            out.append((info.cycle, info.t_ns, info.t, info.lateness_us, info.compute_us,
                        info.overrun, info.missed, state["x"]))
            return True
        stats = run(cycle, clock, max_cycles=2000)
        return out, stats

    a, sa = one_run()
    b, sb = one_run()
    assert a == b
    assert [x[1] for x in a] == [k * MS for k in range(2000)]
    assert all(x[3] == 0 and x[4] == 0 and x[5] is False for x in a)
    assert sa["overruns"] == 0 and sa["missed"] == 0 and sa["cycles"] == 2000
    assert sa["wall_compute_us_mean"] > 0         # wall time still measured for benches


def test_lockstep_paced_reanchors_after_a_wall_stall():
    ft = FakeTime()
    clock = LockstepClock(1e-3, fast=False, stall_resync_ms=5,
                          wall_now=ft.now, wall_sleep_until=ft.sleep_until)
    ts = []

    def cycle(info):
        ts.append(info.t_ns)
        ft.work(30 * MS if info.cycle == 5 else 10_000)
        return True
    run(cycle, clock, max_cycles=20)
    assert ts == [k * MS for k in range(20)]      # simulated time never skips
    # after the 30 ms wall stall the pacing waits again (no burst of unpaced cycles)
    assert len(ft.sleeps) >= 17


def test_lockstep_paced_times_itself_on_the_wall_and_says_how_far_it_fell_behind():
    """Paced, the cycle's lateness and compute are the wall's (what /rig/timing logs of a
    paced run), and a run whose cycles take longer than dt falls behind, re-anchors and
    counts it; overruns and missed deadlines stay the simulated clock's (none), as the
    supervisor judges them and the run's course must not depend on the machine."""
    ft = FakeTime()
    clock = LockstepClock(1e-3, fast=False, stall_resync_ms=5,
                          wall_now=ft.now, wall_sleep_until=ft.sleep_until)
    loop = Loop(clock, stall_resync_ms=5, wall_ns=ft.now)
    seen = []

    def cycle(info):
        seen.append((info.t_ns, info.lateness_us, info.compute_us, info.overruns, info.missed))
        ft.work(300_000 if info.cycle < 10 else 1_500_000)    # 0.3 ms, then 1.5 ms a cycle
        return True
    stats = loop.run(cycle, max_cycles=40)
    assert [x[0] for x in seen] == [k * MS for k in range(40)]   # simulated time exact
    assert all(x[1] < 1 for x in seen[1:10])                     # on time while it keeps up
    assert seen[5][2] == pytest.approx(300, abs=1)               # the wall's compute [us]
    assert seen[20][2] == pytest.approx(1500, abs=1)
    assert max(x[1] for x in seen[10:]) > 4000                   # up to 5 ms late, then ...
    assert stats["behind_s"] > 0.01 and stats["paced"]           # ... re-anchored: behind
    assert all(x[3] == 0 and x[4] == 0 for x in seen)
    assert stats["overruns"] == 0 and stats["lateness_us_max"] > 4000
    fast = Loop(LockstepClock(1e-3, fast=True)).run(lambda info: True, max_cycles=5)
    assert fast["behind_s"] == 0 and not fast["paced"] and fast["lateness_us_max"] == 0


def test_loop_config_from_rig_yaml_and_refusals():
    cfg = LoopConfig.from_section(Section.load(ROOT / "configs/rig.yaml").section("loop"))
    assert cfg == LoopConfig(dt=0.001, spin_us=200, sched_fifo_priority=80, cpu=1,
                             mlockall=True, freeze_gc=True, stall_resync_ms=5)
    assert cfg.dt_ns == MS
    with pytest.raises(ConfigError, match=r"r.yaml:2: loop.spinus: unknown key"):
        LoopConfig.from_section(Section.from_text("loop:\n  spinus: 3\n", "r.yaml").section("loop"))
    with pytest.raises(ConfigError, match="spin_us: must be shorter than dt"):
        LoopConfig.from_section(Section.from_text(
            "loop:\n  dt: 0.001\n  spin_us: 1500\n", "r.yaml").section("loop"))
    with pytest.raises(ConfigError, match="stall_resync_ms: must be at least dt"):
        LoopConfig.from_section(Section.from_text(
            "loop:\n  dt: 0.01\n  stall_resync_ms: 5\n", "r.yaml").section("loop"))


def test_loop_from_config_builds_the_right_clock():
    cfg = LoopConfig(dt=0.002, stall_resync_ms=10)
    assert isinstance(Loop.from_config(cfg).clock, RealClock)
    lp = Loop.from_config(cfg, lockstep=True)
    assert isinstance(lp.clock, LockstepClock) and lp.dt_ns == 2 * MS
    assert lp.run(lambda i: True, max_cycles=3)["cycles"] == 3


def test_sleep_until_ns_is_absolute():
    import time
    target = time.monotonic_ns() + 2 * MS
    rt.sleep_until_ns(target)
    assert time.monotonic_ns() >= target
    rt.sleep_until_ns(target - 10 * MS)            # a passed deadline returns at once


def test_realtime_setup_degrades_with_one_line_each(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(rt.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(rt.os, "sched_setaffinity", refuse)
    cfg = LoopConfig(sched_fifo_priority=80, cpu=0, mlockall=False, freeze_gc=False)
    st = rt.apply_realtime(cfg)
    try:
        assert any(m.startswith("rt: SCHED_FIFO priority 80 not applied: not permitted")
                   for m in st.messages)
        assert any(m.startswith("rt: pinning to CPU 0 not applied") for m in st.messages)
        assert all("\n" not in m for m in st.messages)
    finally:
        st.restore()
    st = rt.apply_realtime(LoopConfig(sched_fifo_priority=0, cpu=100_000, mlockall=False,
                                      freeze_gc=False))
    st.restore()
    assert any("CPU 100000 is not available" in m for m in st.messages)


def test_realtime_setup_applies_and_restores_in_a_child():
    """In a child process: whatever is permitted is applied, the rest is one line each,
    and restore() puts gc and the scheduler back."""
    code = (
        "import gc, os\n"
        "from rig.rt import LoopConfig, apply_realtime\n"
        "st = apply_realtime(LoopConfig(sched_fifo_priority=10, cpu=0, mlockall=True,"
        " freeze_gc=True))\n"
        "assert not gc.isenabled()\n"
        "n = len(st.applied) + len(st.messages)\n"
        "st.restore()\n"
        "assert gc.isenabled() and os.sched_getscheduler(0) == os.SCHED_OTHER\n"
        "print(n, '|'.join(st.applied), '|'.join(st.messages))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[0]) >= 5     # five settings, each applied or reported
