"""The slip watch (rig/safety/slipwatch.py): gross slip at its onset, a slip (the median
of its last 3 samples) above the floor that rises faster than the rate, or that stays above
the floor for the hold time; never noise under the floor, a short excursion, or a belt
that barely turns."""
import math

from hypothesis import given, settings, strategies as st

from rig.safety.slipwatch import SlipWatch

DT = 1e-3
FLOOR, RATE, WINDOW, HOLD, N = 0.03, 1.0, 0.005, 0.02, 3


def watch():
    return SlipWatch(floor=FLOOR, rate_per_s=RATE, window_s=WINDOW, omega_min=10.0,
                     hold_s=HOLD, n=N)


def run(w, nus, omega=150.0):
    return [w.update(k * DT, nu, omega) for k, nu in enumerate(nus)]


def mean(nus, k):
    """The watch's estimate at sample k: the median of the last N |nu|."""
    return sorted(abs(x) for x in nus[k - N + 1:k + 1])[N // 2]


def first(found):
    return next((i for i, f in enumerate(found) if f), None)


def test_a_fast_rise_is_found_on_the_first_cycle_its_mean_is_over_the_floor():
    nus = [0.02 + 0.0015 * k for k in range(30)]          # 1.5 /s: a point in 6.7 ms
    found = run(watch(), nus)
    k = first(found)
    assert k is not None and mean(nus, k) > FLOOR >= mean(nus, k - 1) - 1e-12
    assert "rising" in found[k] and "gross slip" in found[k]


def test_a_slow_rise_is_found_by_the_hold_not_by_the_rate():
    nus = [0.02 + 0.0005 * k for k in range(80)]          # 0.5 /s
    found = run(watch(), nus)
    k = first(found)
    above = next(i for i in range(N - 1, len(nus)) if mean(nus, i) > FLOOR)
    assert k == above + round(HOLD / DT), (k, above)
    assert "for 20 ms" in found[k]


def test_a_slow_excursion_over_the_floor_shorter_than_the_hold_is_no_gross_slip():
    up = [0.028 + 0.0005 * k for k in range(11)]          # 0.5 /s to 3.3 %
    nus = [0.028] * 10 + up + [0.033] * 3 + up[::-1] + [0.028] * 20   # ~16 ms over
    assert first(run(watch(), nus)) is None
    nus = [0.028] * 10 + up + [0.033] * 30                # over the floor to the end
    found = run(watch(), nus)
    above = next(i for i in range(N - 1, len(nus)) if mean(nus, i) > FLOOR)
    assert first(found) == above + round(HOLD / DT) and "for 20 ms" in found[first(found)]


def test_one_noisy_sample_is_dropped():
    nus = [0.02] * 20 + [0.05] + [0.02] * 20              # a single spike of 5 %
    assert first(run(watch(), nus)) is None
    nus = [0.02] * 20 + [0.05, 0.05] + [0.02] * 20        # two samples: a rise, found
    assert first(run(watch(), nus)) == 21


def test_a_belt_that_barely_turns_and_missing_estimates_reset_the_watch():
    w = watch()
    nus = [0.02 + 0.0015 * k for k in range(40)]
    assert not any(w.update(k * DT, nu, 5.0) for k, nu in enumerate(nus))  # under omega_min
    assert w.update(0.1, math.nan, 150.0) is None and w.update(0.101, None, 150.0) is None
    # after a reset the watch needs N samples and a full window again
    w = watch()
    run(w, [0.04] * 10)
    w.update(0.0105, None, 150.0)
    assert w.update(0.011, 0.06, 150.0) is None


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 0.028), st.lists(st.floats(-0.002, 0.002), min_size=60, max_size=60))
def test_noise_under_the_floor_never_counts(base, noise):
    assert first(run(watch(), [base + e for e in noise])) is None


@settings(max_examples=200, deadline=None)
@given(st.floats(1.2, 20.0))
def test_every_rise_faster_than_the_rate_is_found_within_a_window_of_the_floor(rate):
    nus = [0.01 + rate * DT * k for k in range(400)]
    k = first(run(watch(), nus))
    assert k is not None
    assert FLOOR < mean(nus, k) <= FLOOR + rate * WINDOW * 1.2 + 1e-9
