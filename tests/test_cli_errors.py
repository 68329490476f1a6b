"""The `rig` command line as an operator and a CI pipeline meet it: help that says what
each command does, distinct exit statuses, one line instead of a traceback."""
import argparse
import subprocess
import sys
from pathlib import Path

import pytest

import rig.cli
from rig.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _commands(parser, prefix=()):
    for act in parser._actions:
        if isinstance(act, argparse._SubParsersAction):
            for name, sub in act.choices.items():
                yield prefix + (name,), sub
                yield from _commands(sub, prefix + (name,))


COMMANDS = list(_commands(build_parser()))


@pytest.mark.parametrize("words,sub", COMMANDS, ids=[" ".join(w) for w, _ in COMMANDS])
def test_every_subcommand_help_says_what_it_does(words, sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*words, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert sub.description
    assert " ".join(sub.description.split()) in " ".join(out.split())


def test_top_level_help_documents_the_exit_statuses(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    for code in ("0 success", "1 the run", "2 refused", "3 internal error"):
        assert code in out


def test_no_command_is_usage_on_stderr_exit_2(capsys):
    assert main([]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "usage: rig" in cap.err


def test_a_bug_is_one_line_and_its_own_exit_status(monkeypatch, capsys):
    def broken(args):
        raise ZeroDivisionError("float division by zero")

    import rig.commands.check
    monkeypatch.setattr(rig.commands.check, "run", broken)
    monkeypatch.delenv("RIG_TRACEBACK", raising=False)
    assert main(["check", "x.yaml"]) == rig.cli.EXIT_INTERNAL
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ZeroDivisionError" in err[0]
    assert rig.cli.EXIT_INTERNAL not in (0, 1, 2)


def test_plot_to_an_unwritable_path_is_one_line(tmp_path, capsys):
    log = tmp_path / "s.mcap"
    assert main(["run", "configs/sequences/smoke.yaml", "--fast", "--quiet",
                 "--log", str(log)]) == 0
    capsys.readouterr()
    out = tmp_path / "no such dir" / "p.png"
    assert main(["plot", str(log), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write" in err[0] and str(out) in err[0]


@pytest.mark.parametrize("extra,word", [
    (["--duration", "-1"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--ratio", "99"], "--ratio"),
    (["--ratio", "nan"], "--ratio"),
    (["--report", "/proc/no/such/dir/r.json"], "--report"),
])
def test_sim_refuses_bad_numbers_before_it_starts(extra, word, capsys):
    # checked before the bus opens: the same answer on a machine without kernel CAN
    assert main(["sim", "--bus", "socketcan:can0", "--no-rt", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rig sim: {word}"), err


@pytest.mark.skipif(Path("/sys/class/net/can0").exists(), reason="this machine has can0")
def test_sim_without_a_bus_it_can_open_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "rig.cli", "sim", "--bus", "socketcan:can0",
                        "--duration", "1", "--no-rt"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rig sim: --bus socketcan:can0"), p.stderr


# -- names that are not known, options without their mode --------------------------------
def _refused(argv, capsys) -> str:
    """The one line `rig ARGV` is refused with (exit 2), whether argparse or the command
    refuses it."""
    try:
        status = main(argv)
    except SystemExit as exc:
        status = exc.code
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert status == 2 and len(err) == 1, (status, cap.err)
    return err[0]


TYPO_SEQUENCE = """name: typo
initial: {r_g: 0.5, shift_rate: 0.002, clamp_mode: open_loop, omega_p: 0, T_load: 0, T_ms: 0}
steps:
  - {name: w, wait: {until: "omega_p > 1", timout: 3}}
"""


@pytest.mark.parametrize("argv,words", [
    (["plant", "locus", "--omega_p", "100"],
     ["unknown option '--omega_p' (did you mean '--omega-p'?); known: ", "--torque"]),
    (["plant", "modez"], ["unknown choice 'modez' (did you mean 'modes'?); choose from modes, "
                          "locus, traction"]),
    (["export", "x.mcap", "--format", "csvv", "-o", "x.csv"],
     ["unknown choice 'csvv' (did you mean 'csv'?); choose from csv, blf, asc"]),
    (["bench", "plott"], ["unknown benchmark 'plott' (did you mean 'plot'?); known: ",
                          "replay"]),
    (["faults", "--suite", "--only", "estop"],
     ["unknown fault 'estop' (did you mean 'estop_button'?); known: ", "loss_TORQUE"]),
    (["run", "configs/sequences/smoke.yaml", "--inject", "estop@3"],
     ["--inject estop@3: unknown fault 'estop' (did you mean 'estop_button'?); known: "]),
    (["check", "smoke.yaml"],
     ["smoke.yaml: file not found (did you mean 'configs/sequences/smoke.yaml'?)"]),
], ids=lambda v: " ".join(v[:2]) if isinstance(v, list) and isinstance(v[0], str) and
   not v[0].startswith("unknown") else None)
def test_a_name_not_known_gets_the_closest_and_every_known_one(argv, words, capsys):
    line = _refused(argv, capsys)
    assert all(w in line for w in words), line


@pytest.mark.parametrize("argv,start", [
    (["faults", "--only", "loss_TORQUE"], "rig faults: --only needs --suite"),
    (["faults", "--table", "t.json", "--suite"], "rig faults: --table prints a saved suite's"),
    (["replay", "x.mcap", "--plant", "--speed", "2"], "rig replay: --speed does not apply"),
    (["replay", "x.mcap", "--plant", "--one-process"], "rig replay: --one-process does not"),
    (["map", "configs/maps/efficiency_3x3x3.yaml", "--print", "--fast"],
     "rig map: --fast is for the run: with --print nothing runs"),
    (["sim", "--bus", "socketcan:can0", "--no-rt", "--cpu", "1"],
     "rig sim: --cpu pins the real-time loop"),
    (["run", "configs/sequences/smoke.yaml", "--log", "x.mcap", "--log-dir", "d"],
     "rig run: --log-dir is where logs go without --log"),
    (["plant", "modes", "--force"], "rig plant: --force overwrites a --plot PNG"),
    (["run", "configs/sequences/smoke.yaml", "--inject", "loss_TORQUE@100"],
     "rig run: --inject loss_TORQUE@100: the run is over by then: sequence 'smoke' takes "
     "12.36 s nominal, at most 14.80 s, and its safe stop at most 5 s"),
    (["faults", "--suite", "--at", "99"], "rig faults: --at 99: the run is over by then"),
])
def test_an_option_that_cannot_take_effect_is_refused(argv, start, capsys):
    assert _refused(argv, capsys).startswith(start)


def test_a_misspelt_key_is_named_with_the_keys_allowed_there(tmp_path, capsys):
    """In a sequence (a misspelt required key is the unknown key, not a missing one) and
    in a configuration file (every key allowed at that place, not only those written)."""
    seq = tmp_path / "typo.yaml"
    seq.write_text(TYPO_SEQUENCE)
    assert _refused(["check", str(seq)], capsys) == (
        f"rig check: {seq}:4: steps[0] 'w': unknown key 'timout' in wait (did you mean "
        "'timeout'?); wait takes until, timeout, on_timeout")
    gains = tmp_path / "gains.yaml"
    text = (ROOT / "configs/controllers.yaml").read_text()
    gains.write_text(text.replace("  accel_ff: 1.0 ", "  accel_fff: 1.0 ", 1))
    line = _refused(["check", "configs/sequences/smoke.yaml", "--gains", str(gains)], capsys)
    assert "speed.accel_fff: unknown key 'speed.accel_fff' (did you mean 'accel_ff'?); speed " \
           "takes T_d_max, T_d_rate, accel_ff, ki, kp, load_ff, omega_p_rate" in line


def test_help_shows_percent_signs_as_such(capsys):
    with pytest.raises(SystemExit):
        main(["plant", "locus", "--help"])
    out = capsys.readouterr().out
    assert "4 % -> 0 %" in out and "%%" not in out


def test_map_runs_its_sequence_with_every_option_of_rig_run(tmp_path, monkeypatch, capsys):
    """`rig map` hands its generated sequence to `rig run` with rig run's own parsed
    arguments (every option at its default, the live view's too), and its
    sequence beside the log is a record: never overwritten."""
    import rig.commands.run as run_cmd
    seen = []
    monkeypatch.setattr(run_cmd, "run", lambda ns: seen.append(ns) or 0)
    log = tmp_path / "m.mcap"
    argv = ["map", "configs/maps/efficiency_3x3x3.yaml", "--fast", "--quiet", "--log", str(log)]
    assert main(argv) == 0
    ns = seen[0]
    assert (ns.sequence, ns.log, ns.fast, ns.quiet) == (str(tmp_path / "m.sequence.yaml"),
                                                        str(log), True, True)
    assert ns.live is None and ns.report is False and ns.inject == []
    capsys.readouterr()
    assert _refused(argv, capsys).startswith(
        f"rig map: the sequence beside --log {tmp_path / 'm.sequence.yaml'}: the file exists")


def test_an_injection_the_run_never_reached_is_said_after_the_summary(tmp_path, capsys):
    """`--inject NAME@T` after the sequence's nominal total but within its worst case plus
    its safe stop: a warning before the run, and after it one that nothing was injected
    (the run completed, exit 0, and no inject event is in its log)."""
    from rig.log import read_log
    log = tmp_path / "r.mcap"
    assert main(["run", "configs/sequences/smoke.yaml", "--fast", "--quiet", "--log", str(log),
                 "--inject", "loss_TORQUE@19"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert any(ln.startswith("rig run: warning: --inject loss_TORQUE@19 is after the "
                             "sequence's nominal total of 12.36 s") for ln in err), err
    assert err[-1].startswith("rig run: warning: --inject loss_TORQUE@19 was not injected: "
                              "the run ended after "), err
    assert not any(m["level"] == "inject" for _, _, m in read_log(log, topics=("/rig/events",)))
