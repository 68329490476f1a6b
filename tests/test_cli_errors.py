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
    assert main(["plot", str(log), "-o", str(out)]) == 2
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
