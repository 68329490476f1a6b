"""A run's MCAP log opened with what makes it evidence on its own: a metadata record
naming the software and the run, and the files that ran as attachments (rig.yaml, the
gains, the plant parameters, the sequence, the DBC), so that a log alone is enough to
replay the run (rig/replay/logfile.py reads them back)."""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

from rig import __version__
from rig.log.tap import LogTap

__all__ = ["open_run_log", "log_problem", "refuse_existing_log", "utc_now"]


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat()


def open_run_log(path, files, *, record: str, meta: dict, blocking: bool,
                 avoid_cpu: int = -1, live=None) -> LogTap:
    """The tap of ``path`` with the metadata record ``record`` (the software, its version
    and ``meta``) and the files of ``files`` (a rig.runfiles.RunFiles) as attachments:
    rig.yaml, controllers.yaml (where it has gains), plant.yaml, then sequence.yaml where
    it has a sequence, and the DBC. ``live``: the live view's options (rig.log.live), or
    None."""
    tap = LogTap(path, blocking=blocking, avoid_cpu=avoid_cpu, live=live)
    tap.metadata(record, {"software": "empact-rig", "version": __version__, **meta})
    rc = files.rc
    tap.attach("rig.yaml", rc.text, "application/yaml")
    if files.gains is not None:
        tap.attach("controllers.yaml", files.gains.source_text, "application/yaml")
    tap.attach("plant.yaml", files.params.source_text, "application/yaml")
    if files.seq is not None:
        tap.attach("sequence.yaml", files.seq.text, "application/yaml")
    tap.attach("empact.dbc", Path(rc.can.bus.dbc).read_text(encoding="utf-8"), "text/plain")
    return tap


def refuse_existing_log(path) -> None:
    """An explicit --log naming an existing file is refused: an earlier run's record is
    never overwritten (rig/outputs.py; a device such as /dev/null is not a record)."""
    from rig.outputs import refuse_existing_record
    refuse_existing_record(path, "--log")


def log_problem(tap) -> str | None:
    """Why the closed log does not hold everything the run put, or None: a run whose
    record is incomplete must not pass for a complete one."""
    live = tap.lost()                 # what the run's cycles saw too (rig/cycle.py)
    if live:
        return live
    summary = tap.summary
    if summary is None:
        return f"log {tap.path}: the writer did not confirm the end of the file"
    lost = int(summary.get("dropped", 0) or 0)
    if lost or summary.get("bad_frames"):
        return (f"log {tap.path}: {lost} messages and {summary.get('bad_frames', 0)} "
                f"batches lost on the way to the file")
    return None
