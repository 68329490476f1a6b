"""The files the commands write: one rule for a file that is already there, one line
saying where each went.

- A record (a run's log, the fault suite's logs, a map's generated sequence) is never
  overwritten: an existing one is refused in one line naming it.
- A product made from a record (a plot, an export, a report, an analysis, a simulator
  report) is refused the same way unless the command was given ``--force``.

Refusals come before anything runs or is read, so a refused command has done nothing.
A device such as /dev/null is not a file here (writing to it is always allowed).
"""
from __future__ import annotations

from pathlib import Path

from rig.errors import UserError

__all__ = ["refuse_existing", "refuse_existing_record", "refuse_filled_folder", "wrote"]


def refuse_existing(path, option: str, force: bool = False) -> None:
    """A product at ``path`` (given as ``option``, e.g. "-o", "--plot") that exists is
    refused unless ``force``: "OPTION PATH: the file exists: ..., or --force"."""
    if path and not force and Path(path).is_file():
        raise UserError(f"{option} {path}: the file exists: remove it, give another "
                        f"{option}, or --force to overwrite it")


def refuse_existing_record(path, option: str) -> None:
    """A record at ``path`` that exists is refused: no --force overwrites evidence."""
    if path and Path(path).is_file():
        raise UserError(f"{option} {path}: the file exists (an earlier record is never "
                        "overwritten): remove it or give another path")


def refuse_filled_folder(path, option: str, force: bool = False) -> None:
    """An output folder that already holds files is refused unless ``force`` (what is in
    it would be overwritten or mixed with the new files)."""
    p = Path(path)
    if not force and p.is_dir() and any(p.iterdir()):
        raise UserError(f"{option} {path}: the folder exists and is not empty: remove it, "
                        f"give another {option}, or --force to write into it")


def wrote(command: str, path, what: str = "") -> str:
    """The one line a command prints for each file it wrote."""
    return f"rig {command}: wrote {path}" + (f" ({what})" if what else "")
