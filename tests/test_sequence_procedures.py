"""The procedure step kinds of a sequence: steady, record, profile (and the profile CSV
reader), load-time checks with one-line messages, the executor's behaviour; property
tests (hypothesis) for the CSV reader and the sliding-window spread. No plant runs here
(about 10 s)."""
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from controllers.gains import load_gains
from plant.config import ConfigError, Section
from plant.params import load_params
from rig.cli import main
from rig.safety.limits import Limits
from rig.sequence import SequenceRunner, load_sequence, parse_sequence
from rig.sequence.model import parse_record_event, record_event
from rig.sequence.profile import parse_csv

ROOT = Path(__file__).resolve().parents[1]
LIMITS = Limits.from_section(Section.load(ROOT / "configs" / "rig.yaml").section("limits"))
PARAMS = load_params()
GAINS = load_gains()
HEAD = "name: t\ninitial: {r_g: 1.0, T_ms: 0.3}\nsteps:\n"
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def parse(text: str, file: str = "x.yaml"):
    return parse_sequence(text, file, LIMITS, PARAMS, gains=GAINS)


def refused(text: str, file: str = "x.yaml") -> str:
    with pytest.raises(ConfigError) as e:
        parse(text, file)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def run_all(seq, signals_at, t_end: float, dt: float = 1e-3):
    """Step a runner at dt; (setpoints per step index k, events with their time)."""
    run = SequenceRunner(seq, dt)
    events, sps = [], {}
    k = 0
    while k * dt <= t_end:
        t = k * dt
        sp, ev, status = run.update(t, signals_at(t))
        sps[k] = sp
        events += [(round(t, 6), e) for e in ev]
        if status.done:
            break
        k += 1
    return sps, events, status


# -- steady -------------------------------------------------------------------------------
def test_steady_waits_until_every_spread_is_within_its_tolerance_for_the_window():
    seq = parse(HEAD + "  - {name: s, steady: {until: {omega_p: 1.0, T_in: 2.0}, for: 2.0, "
                       "timeout: 20}}\n  - {hold: 1}\n")
    step = seq.steps[0]
    assert step.kind == "steady" and step.steady == (("omega_p", 1.0), ("T_in", 2.0))
    assert step.duration == 2.0 and step.timeout == 20.0 and step.on_timeout == "abort"

    def signals(t):   # omega_p settles exponentially; T_in is steady from the start
        return {"omega_p": 100.0 * (1 - math.exp(-t / 0.5)), "T_in": 10.0}
    _, events, status = run_all(seq, signals, 30)
    done = [t for t, e in events if "'s' completed" in e][0]
    # spread over [t - 2, t] = 100 e^{-t/0.5} (e^{4} - 1) <= 1  ->  t = 0.5 ln(100 (e^4 - 1))
    assert done == pytest.approx(0.5 * math.log(100 * (math.exp(4) - 1)), abs=2e-3)
    assert status.completed


def test_steady_times_out_and_continues_or_aborts_with_the_spreads_named():
    noisy = lambda t: {"omega_p": 100 + 3 * math.sin(20 * t), "T_in": 5.0}   # noqa: E731
    seq = parse(HEAD + "  - {name: s, steady: {until: {omega_p: 1.0}, for: 1.0, timeout: 3, "
                       "on_timeout: continue}}\n  - {record: {name: W, duration: 1}}\n")
    _, events, status = run_all(seq, noisy, 10)
    text = [e for _, e in events if "timed out" in e][0]
    assert "timed out after 3 s waiting for steady (omega_p spread 6 within 1)" in text
    assert text.endswith("continuing") and status.completed
    start = [parse_record_event(e) for _, e in events if e.startswith("record start")][0]
    assert start == ("start", {"name": "W", "start": 3.0, "planned": 1.0, "steady": False})
    seq = parse(HEAD + "  - {name: s, steady: {until: {omega_p: 1.0}, for: 1.0, timeout: 3}}\n")
    _, _, status = run_all(seq, noisy, 10)
    assert status.done and not status.completed and "waiting for steady" in status.abort_reason


def test_steady_window_restarts_after_a_missing_or_nan_sample():
    seq = parse(HEAD + "  - {name: s, steady: {until: {T_in: 1.0}, for: 1.0, timeout: 9}}\n")

    def signals(t):
        if 0.5 <= t < 0.51:
            return {"T_in": math.nan}
        return {} if 1.2 <= t < 1.7 else {"T_in": 1.0}
    _, events, _ = run_all(seq, signals, 9)
    done = [t for t, e in events if "'s' completed" in e][0]
    assert done == pytest.approx(2.7, abs=2e-3)      # one full second after the gap


@FAST
@given(st.lists(st.floats(-50, 50, allow_nan=False), min_size=2, max_size=300),
       st.integers(1, 60), st.floats(0.1, 30))
def test_steady_is_the_brute_force_sliding_spread(values, window_cycles, tol):
    """The monotonic deques give max - min over the last window of cycles exactly: the
    step ends at the first cycle where the brute-force spread is within tolerance."""
    dt = 1e-3
    window = window_cycles * dt
    seq = parse(HEAD + f"  - {{name: s, steady: {{until: {{T_in: {tol!r}}}, for: {window!r}, "
                       f"timeout: 1000}}}}\n")
    run = SequenceRunner(seq, dt)
    got = None
    for k, v in enumerate(values):
        _, _, status = run.update(k * dt, {"T_in": v})
        if status.done:
            got = k
            break
    want = None
    for k in range(len(values)):
        if k < window_cycles:
            continue                       # the window is not filled yet
        last = values[k - window_cycles:k + 1]
        if max(last) - min(last) <= tol:
            want = k
            break
    assert got == want


# -- record -------------------------------------------------------------------------------
def test_record_marks_its_window_with_two_parseable_events():
    seq = parse(HEAD + "  - {hold: 0.25}\n  - {name: P12 window, record: {name: P12, "
                       "duration: 5}}\n  - {hold: 1}\n")
    assert seq.steps[1].kind == "record" and seq.steps[1].record == "P12"
    _, events, status = run_all(seq, lambda t: {}, 10)
    recs = [(t, parse_record_event(e)) for t, e in events if parse_record_event(e)]
    assert recs == [(0.25, ("start", {"name": "P12", "start": 0.25, "planned": 5.0,
                                      "steady": None})),
                    (5.25, ("end", {"name": "P12", "start": 0.25, "planned": 5.0,
                                    "steady": None, "end": 5.25, "duration": 5.0}))]
    assert status.completed


def test_record_cut_by_an_abort_says_so():
    seq = parse("name: t\nabort:\n  - {when: 'omega_p > 10', reason: too fast}\nsteps:\n"
                "  - {record: {name: W, duration: 5}}\n")
    _, events, _ = run_all(seq, lambda t: {"omega_p": 20.0 if t >= 1.0 else 0.0}, 10)
    end = [parse_record_event(e)[1] for _, e in events if e.startswith("record end")][0]
    assert end["duration"] == 1.0 and end["cut"].startswith("aborted: too fast")


@FAST
@given(st.text(min_size=1, max_size=60).filter(lambda s: s.strip() and s.isprintable()),
       st.floats(0, 1e6), st.one_of(st.none(), st.booleans()))
def test_record_event_text_round_trips(name, start, steady):
    payload = {"name": name, "start": start, "steady": steady}
    text = record_event("start", payload)
    assert parse_record_event(text) == ("start", payload)
    assert parse_record_event("record start of something else") is None
    assert parse_record_event(f"step 1/2 '{text}' started") is None


def test_record_names_are_unique_after_unrolling_repeat():
    seq = parse(HEAD + "  - name: cyc\n    repeat: {count: 2, steps: [{record: {name: W, "
                       "duration: 1}}]}\n")
    assert [s.record for s in seq.steps] == ["cyc 1/2: W", "cyc 2/2: W"]
    msg = refused(HEAD + "  - {name: a, record: {name: W, duration: 1}}\n"
                         "  - {name: b, record: {name: W, duration: 1}}\n")
    assert msg == ("x.yaml:5: steps[1] 'b': record name 'W' is used twice (first by "
                   "steps[0] 'a'): a window must be told apart")


# -- profile ------------------------------------------------------------------------------
def write(tmp_path, text, name="p.csv"):
    (tmp_path / name).write_text(text)
    return tmp_path / "s.yaml"


def test_profile_interpolates_linearly_from_its_first_sample(tmp_path):
    seqf = write(tmp_path, "# a comment\ntime_s,tl,other\n10,0,x\n11,10,y\n13,-10,z\n")
    seqf.write_text(HEAD + "  - {name: p, profile: {file: p.csv, columns: {t: time_s, "
                           "T_load: tl}, scale: {T_load: 2}}}\n  - {hold: 1}\n")
    seq = load_sequence(seqf, LIMITS, PARAMS, gains=GAINS)
    step = seq.steps[0]
    assert step.kind == "profile" and step.duration == 3.0
    assert step.series.times == (0.0, 1.0, 3.0) and step.series.lines == (3, 4, 5)
    sps, _, status = run_all(seq, lambda t: {}, 5)
    assert sps[0]["T_load"] == 0.0 and sps[500]["T_load"] == pytest.approx(10.0)
    assert sps[1000]["T_load"] == pytest.approx(20.0)
    assert sps[2000]["T_load"] == pytest.approx(0.0) and sps[3500]["T_load"] == -20.0
    assert step.end["T_load"] == -20.0 and status.completed


@pytest.mark.parametrize("csv, message", [
    ("time_s,tl\n0,0\n1,5\n1,6\n", "p.csv:4: time 1 s does not increase (the sample before "
                                   "is at 1 s)"),
    ("time_s,tl\n0,0\n1,\n", "p.csv:3: column 'tl' (T_load) is empty"),
    ("time_s,tl\n0,0\n1,fast\n", "p.csv:3: column 'tl' (T_load): 'fast' is not a number"),
    ("time_s,tl\n0,0\n1,1e400\n", "p.csv:3: column 'tl' (T_load): 1e400 is not a finite number"),
    ("time_s,tl\n0,0\n1,١\n", "p.csv:3: column 'tl' (T_load): '١' is not a number"),
    ("time_s,tq\n0,0\n1,5\n", "p.csv:1: columns.T_load: column 'tl' is not in the header "
                              "(time_s, tq)"),
    ("time_s,tl\n0,0\n", "p.csv:1: 1 sample: a profile needs at least two"),
    ("\n\n", "p.csv: no header line (column names)"),
    ("time_s,tl\n0,0\n1,300\n", "p.csv:3: load motor torque T_l = T_load / 1 = 300 N m "
                                "exceeds limits.T_l.soft = 250 N m"),
    ("time_s,tl\n0,0\n0.01,100\n", "p.csv:3: T_load from 0 to 100 in 0.01 s (10000 N m/s) "
                                   "is faster than load.T_load_rate = 200 N m/s in "
                                   "controllers.yaml (the rig would lag)"),
])
def test_bad_profile_csv_is_one_line_naming_file_and_line(tmp_path, csv, message):
    seqf = write(tmp_path, csv)
    seqf.write_text(HEAD + "  - {name: p, profile: {file: p.csv, columns: {t: time_s, "
                           "T_load: tl}}}\n")
    with pytest.raises(ConfigError) as e:
        load_sequence(seqf, LIMITS, PARAMS, gains=GAINS)
    msg = str(e.value).replace(str(tmp_path) + "/", "")
    assert msg.startswith(message), msg
    assert "\n" not in msg and f"(profile of steps[0] 'p' in " in msg


@pytest.mark.parametrize("body, message", [
    ("{file: p.csv, columns: {t: time_s, T_lod: tl}}",
     "x.yaml:4: steps[0] 'p': unknown key 'T_lod' in profile.columns (did you mean "
     "'T_load'?)"),
    ("{file: p.csv, columns: {t: time_s, r_g: tl, clamp_mode: tl}}",
     "x.yaml:4: steps[0] 'p': unknown key 'clamp_mode' in profile.columns ('clamp_mode' is "
     "not set by a profile); columns: t, r_g, omega_p, T_load, T_ms, nu, v_vehicle, "
     "a_vehicle, grade"),
    ("{file: p.csv, columns: {T_load: tl}}",
     "x.yaml:4: steps[0] 'p': profile.columns needs 't: COLUMN'"),
    ("{file: p.csv, columns: {t: time_s, T_load: tl}, scale: {T_lad: 2}}",
     "x.yaml:4: steps[0] 'p': profile.scale.T_lad: not a column of profile.columns "
     "(did you mean 'T_load'?)"),
    ("{fil: p.csv, columns: {t: time_s}}",
     "x.yaml:4: steps[0] 'p': unknown key 'fil' in profile (did you mean 'file'?); profile "
     "takes file, columns, scale"),
    ("{file: nowhere.csv, columns: {t: time_s, T_load: tl}}", "nowhere.csv: file not found"),
])
def test_bad_profile_step_keys(body, message):
    msg = refused(HEAD + f"  - {{name: p, profile: {body}}}\n")
    assert msg.startswith(message), msg


@pytest.mark.parametrize("body, message", [
    ("{until: {omga_p: 1}, for: 1, timeout: 2}",
     "x.yaml:4: steps[0] 's': unknown signal 'omga_p' in steady.until (did you mean "
     "'omega_p'?)"),
    ("{until: {omega_p: 1}, fore: 1, timeout: 2}",
     "x.yaml:4: steps[0] 's': unknown key 'fore' in steady (did you mean 'for'?); steady "
     "takes until, for, timeout, on_timeout"),
    ("{until: {omega_p: 1}, for: 3, timeout: 2}",
     "x.yaml:4: steps[0] 's': timeout 2 s is shorter than the window 'for: 3'"),
    ("{until: {omega_p: 1}, for: 1}", "x.yaml:4: steps[0] 's': steady needs 'timeout'"),
    ("{until: {omega_p: 0}, for: 1, timeout: 2}",
     "x.yaml:4: steps[0] 's': steady.until.omega_p: must be > 0, got 0"),
    ("{until: 'omega_p > 1', for: 1, timeout: 2}",
     "x.yaml:4: steps[0] 's': steady.until is a mapping {SIGNAL: SPREAD, ...}"),
])
def test_bad_steady_step(body, message):
    msg = refused(HEAD + f"  - {{name: s, steady: {body}}}\n")
    assert msg.startswith(message), msg


def test_bad_record_step():
    assert refused(HEAD + "  - {name: r, record: {nme: W, duration: 1}}\n").startswith(
        "x.yaml:4: steps[0] 'r': unknown key 'nme' in record (did you mean 'name'?)")
    assert refused(HEAD + "  - {name: r, record: {name: W, duration: 0}}\n") == (
        "x.yaml:4: steps[0] 'r': record.duration: must be > 0 s, got 0")


def test_rig_run_refuses_a_bad_profile_before_any_frame(tmp_path, capsys):
    """One line, exit 2, and no log: the sequence is checked before the bus opens."""
    seqf = write(tmp_path, "time_s,tl\n0,0\n1,abc\n")
    seqf.write_text(HEAD + "  - {name: p, profile: {file: p.csv, columns: {t: time_s, "
                           "T_load: tl}}}\n")
    log = tmp_path / "run.mcap"
    assert main(["run", str(seqf), "--fast", "--quiet", "--log", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"rig run: {tmp_path}/p.csv:3: column 'tl' (T_load): 'abc' is not a "
                   f"number (profile of steps[0] 'p' in {seqf})")
    assert not log.exists()


# -- the CSV reader's properties ----------------------------------------------------------
CELL = st.one_of(st.floats(-1e6, 1e6, allow_nan=False).map(repr), st.sampled_from(
    ["", " ", "x", "1,5", "1e999", "nan", "inf", "--1", "0x10", "١٢", "1_000", '"3"', "#"]))


@FAST
@given(st.lists(st.lists(CELL, min_size=0, max_size=4), max_size=8),
       st.sampled_from(["t,v", "v,t", "t", "t,v,w", "", "# c\nt,v"]))
def test_csv_reader_only_refuses_with_one_line_or_gives_increasing_times(rows, header):
    text = header + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    try:
        s = parse_csv(text, "c.csv", {"t": "t", "v_vehicle": "v"})
    except ConfigError as e:
        assert str(e).startswith("c.csv") and "\n" not in str(e)
    else:
        assert s.times[0] == 0.0 and all(b > a for a, b in zip(s.times, s.times[1:]))
        assert len(s.columns["v_vehicle"]) == len(s.times) == len(s.lines)
        assert all(math.isfinite(v) for v in s.columns["v_vehicle"])


@FAST
@given(st.lists(st.tuples(st.floats(0.001, 100), st.floats(-1e3, 1e3)), min_size=2,
                max_size=50), st.floats(0.5, 3.0))
def test_csv_reader_reads_back_what_was_written(samples, scale):
    t, rows = 0.0, []
    for dt, v in samples:
        t += dt
        rows.append((t, v))
    text = "v,t\n" + "".join(f"{v!r},{t!r}\n" for t, v in rows)
    s = parse_csv(text, "c.csv", {"t": "t", "v_vehicle": "v"}, {"v_vehicle": scale})
    t0 = rows[0][0]
    assert s.times == tuple(t - t0 for t, _ in rows)
    assert s.columns["v_vehicle"] == tuple(v * scale for _, v in rows)
    assert s.lines == tuple(range(2, 2 + len(rows)))


def test_rig_check_prints_the_new_kinds(tmp_path):
    seqf = write(tmp_path, "time_s,tl\n0,0\n2,20\n")
    seqf.write_text(HEAD + "  - {name: s, steady: {until: {omega_p: 1.0}, for: 2, timeout: 9}}\n"
                           "  - {record: {name: P1, duration: 5}}\n"
                           "  - {name: p, profile: {file: p.csv, columns: {t: time_s, "
                           "T_load: tl}}}\n")
    out = subprocess.run([sys.executable, "-m", "rig.cli", "check", str(seqf)], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "steady: omega_p within 1 for 2 s (timeout 9 s, then abort)" in out.stdout
    assert "record 'P1' for 5 s" in out.stdout
    assert "profile T_load: 2 samples over 2 s" in out.stdout
