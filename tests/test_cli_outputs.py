"""The files the commands write (rig/outputs.py), one rule everywhere: an existing
record is refused, an existing product refused unless --force, each refusal one line
naming the file before anything runs; every file written is one line `rig CMD: wrote
PATH`. And one log's problems are the same lines, with one prefix, in every command."""
from __future__ import annotations

import pytest

from rig.cli import main
from support.replay import sim_log, truncated_copy


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return sim_log(tmp_path_factory)


# (argv with OUT for the output, the option that names it); LOG is the session's log
PRODUCTS = [
    (["export", "LOG", "--format", "csv", "-o", "OUT", "--quiet"], "-o"),
    (["plot", "LOG", "-o", "OUT", "--quiet"], "-o"),
    (["replay", "LOG", "--plant", "--plot", "OUT", "--quiet"], "--plot"),
    (["plant", "modes", "--plot", "OUT"], "--plot"),
    (["plant", "traction", "--plot", "OUT"], "--plot"),
    (["report", "LOG", "-o", "OUT"], "-o"),
]


@pytest.mark.parametrize("argv,option", PRODUCTS, ids=[" ".join(a[:2]) for a, _ in PRODUCTS])
def test_an_existing_product_is_refused_without_force_and_written_with_it(
        log, tmp_path, capsys, argv, option):
    out = tmp_path / "out.png"
    out.write_bytes(b"an earlier result")
    args = [str(log) if a == "LOG" else str(out) if a == "OUT" else a for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rig {argv[0]}: {option} {out}: the file exists: remove it, give "
                   f"another {option}, or --force to overwrite it"]
    assert out.read_bytes() == b"an earlier result"
    assert main(args + ["--force"]) == 0
    said = capsys.readouterr().out
    assert f": wrote {out}" in said and out.read_bytes() != b"an earlier result"


def test_records_are_never_overwritten(log, tmp_path, capsys):
    """A run's log and the fault suite's logs: refused in one line, before a run, and no
    option overwrites them."""
    old = tmp_path / "loss_TORQUE.mcap"
    old.write_bytes(b"yesterday")
    assert main(["faults", "--suite", "--only", "loss_TORQUE", "--logs", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rig faults: --logs {old}: the file exists (an earlier record is never "
                   "overwritten): remove it or give another path"]
    assert old.read_bytes() == b"yesterday"


def test_an_analysis_folder_that_holds_files_is_refused_without_force(log, tmp_path, capsys):
    folder = tmp_path / "an"
    folder.mkdir()
    (folder / "windows.csv").write_text("earlier\n")
    assert main(["analyze", str(log), "-o", str(folder)]) == 2
    assert "the folder exists and is not empty" in capsys.readouterr().err
    assert (folder / "windows.csv").read_text() == "earlier\n"


def test_one_log_one_problem_line_in_every_command(log, tmp_path, capsys):
    """A cut-short log: replay, plot, report and export say the same about it, each as
    `rig CMD: warning: ...` (the reader's words: how many seconds of log the file holds
    before the cut, whatever topics the command reads)."""
    cut = truncated_copy(log, tmp_path / "cut.mcap", 0.6)
    runs = {"replay": ["replay", str(cut), "--plant", "--quiet"],
            "plot": ["plot", str(cut), "-o", str(tmp_path / "p.png"), "--quiet"],
            "report": ["report", str(cut), "-o", str(tmp_path / "r.html")],
            "export": ["export", str(cut), "--format", "csv", "--topic", "/rig/sensors",
                       "-o", str(tmp_path / "s.csv"), "--quiet"]}
    said = {}
    for name, argv in runs.items():
        assert main(argv) == 0, name
        err = capsys.readouterr().err.strip().splitlines()
        assert err and all(line.startswith(f"rig {name}: warning: {cut}: ") for line in err), err
        said[name] = [line.split(": warning: ", 1)[1] for line in err]
    assert all(lines == said["replay"] for lines in said.values()), said
    assert "the chunks before the cut hold " in said["replay"][0]
