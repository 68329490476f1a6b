"""Replay campaigns: ``rig replay --controllers LOG... [--gains CANDIDATE]`` over many logs
on the campaign engine, one row per log: identical, or the differences per command.

Each log is one task (rig.replay.replay_controllers with the candidate's gains or plant
parameters, or the log's own; one process per worker: the replay's reader child is not
used). The task carries the log's path when every worker sees that file (a LocalCluster;
on a cluster, checked on every worker by size and modification time), else the log's
bytes, read when the task is submitted. The rows, the summary and resume are those of
``rig campaign`` (rig/campaign/driver.py): a log is keyed by its absolute path, size,
modification time and the candidate files' text, so a rerun into the same directory
replays only the logs without a row.

Columns: point (the log's position on the command line), key, log, identical, changed
(the command channels that differ), cycles, cycles_compared, per channel CH of T_mp,
T_ms, T_d, T_l: CH_max_abs [N m], CH_rms [N m], CH_mismatches, CH_first_t [s]; pass
(= identical), failed (what differs), error, problems (of the log, first one), run_s,
wall_s, worker.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path

from controllers.rig_controllers import COMMAND_KEYS
from rig.campaign.driver import Item, drive
from rig.campaign.results import Table
from rig.campaign.summary import write_summary

__all__ = ["replay_one", "run_replays", "CHANNELS", "columns"]

CHANNELS = COMMAND_KEYS         # the command channels rig.replay compares


def columns() -> list[tuple[str, str]]:
    cols = [("point", "int"), ("key", "str"), ("log", "str"), ("identical", "bool"),
            ("changed", "str"), ("cycles", "int"), ("cycles_compared", "int")]
    for ch in CHANNELS:
        cols += [(f"{ch}_max_abs", "float"), (f"{ch}_rms", "float"),
                 (f"{ch}_mismatches", "int"), (f"{ch}_first_t", "float")]
    cols += [("pass", "bool"), ("failed", "str"), ("error", "str"), ("problems", "str"),
             ("run_s", "float"), ("wall_s", "float"), ("worker", "str")]
    return cols


def _stat(path: str) -> tuple[str, int, int]:
    st = os.stat(path)
    return path, st.st_size, st.st_mtime_ns


def sees_logs(stats: list) -> bool:
    """Runs on a worker: every (path, size, mtime_ns) of ``stats`` is this machine's too."""
    try:
        return all(_stat(p)[1:] == (size, mtime) for p, size, mtime in stats)
    except OSError:
        return False


def _with_bytes(payload: dict) -> dict:
    """The payload with the log's bytes (read at submission, rig.campaign.engine.Task)."""
    return {**payload, "bytes": Path(payload["path"]).read_bytes()}


def replay_one(payload: dict) -> dict:
    """Runs on a worker: the controllers replayed on one log; the row's values."""
    from controllers.gains import Gains
    from plant.params import load_params
    from rig.campaign.point import _workdir
    from rig.replay import ReplayLog, replay_controllers

    path = payload["path"]
    tmp = None
    if payload.get("bytes") is not None:
        tmp = _workdir() / f"replay-{payload['key']}.mcap"
        tmp.write_bytes(payload["bytes"])
        path = str(tmp)
    try:
        log = ReplayLog(path)
        gains = (Gains.from_text(payload["gains"], payload["gains_label"])
                 if payload.get("gains") is not None else None)
        params = (load_params(payload["params_label"], text=payload["params"])
                  if payload.get("params") is not None else None)
        rep = replay_controllers(log, gains=gains, gains_label=payload.get("gains_label"),
                                 params=params, params_label=payload.get("params_label"),
                                 parallel=False)
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    row = {"identical": bool(rep["identical"]), "cycles": rep["cycles"],
           "cycles_compared": rep["cycles_compared"], "run_s": rep["wall_seconds"],
           "problems": rep["problems"][0] if rep["problems"] else ""}
    changed, what = [], []
    for ch in CHANNELS:
        c = rep["channels"][ch]
        row.update({f"{ch}_max_abs": c["max_abs"], f"{ch}_rms": c["rms"],
                    f"{ch}_mismatches": c["mismatches"], f"{ch}_first_t": c["first_mismatch_t"]})
        if c["mismatches"]:
            changed.append(ch)
            what.append(f"{ch} differs on {c['mismatches']} cycles (max {c['max_abs']:.3g} "
                        f"N m, from {c['first_mismatch_t']:.3f} s)")
    row["changed"] = " ".join(changed)
    row["pass"] = row["identical"]
    row["failed"] = "; ".join(what) or ("" if rep["identical"] else
                                        "; ".join(rep["notes"][-1:]) or "nothing compared")
    return row


def run_replays(logs: list[str], out: str | Path | None, *, gains: str | None = None,
                params: str | None = None, workers: int | None = None,
                scheduler: str | None = None, quiet: bool = False, stream=None) -> dict:
    """Replay the controllers on every log of ``logs`` into ``out`` (module docstring).
    Every log must be a file and the candidate files must load: a UserError or
    ConfigError before any replay."""
    from controllers.gains import load_gains
    from plant.params import load_params
    from rig.errors import UserError

    paths = []
    for p in logs:
        f = Path(p)
        if not f.is_file():
            raise UserError(f"{p}: {'not a file' if f.exists() else 'no such log'}")
        paths.append(str(f.resolve()))
    if len(set(paths)) != len(paths):
        dup = next(p for p in paths if paths.count(p) > 1)
        raise UserError(f"{dup}: given twice")
    gains_text = load_gains(gains).source_text if gains else None
    params_text = load_params(params).source_text if params else None
    if out is None:
        from rig.session import log_dir
        tag = hashlib.sha256(json.dumps([paths, gains_text, params_text]).encode()).hexdigest()
        out = log_dir() / f"replay-{tag[:12]}"
    out = Path(out).resolve()
    items = []
    stats = [_stat(p) for p in paths]
    for i, (p, size, mtime) in enumerate(stats):
        key = hashlib.sha256(json.dumps([p, size, mtime, gains_text, params_text]).encode()
                             ).hexdigest()[:16]
        payload = {"key": key, "path": p, "gains": gains_text, "gains_label": gains,
                   "params": params_text, "params_label": params}
        items.append(Item(key, payload, {"point": i, "key": key, "log": p}))

    def before(eng) -> None:
        if not eng.shared(sees_logs, stats):
            for it in items:
                it.payload = functools.partial(_with_bytes, it.payload)

    def to_row(item: Item, res) -> dict:
        row = {**item.row, "worker": res.worker, "wall_s": res.wall_s}
        if res.value is None:
            row.update({"pass": False, "error": res.error or "no result"})
        else:
            row.update(res.value)
        return row

    table = Table(out, columns())
    try:
        info = drive(items, replay_one, table, to_row, label="replay", workers=workers,
                     scheduler=scheduler, quiet=quiet, stream=stream, before=before)
    except KeyboardInterrupt:
        _summary(out, table, gains, params)     # of the rows there are
        raise
    summary = _summary(out, table, gains, params)
    return {**info, **summary, "dir": str(out), "rows": table.sorted_rows()}


def _summary(out: Path, table: Table, gains: str | None, params: str | None) -> dict:
    what = (f"gains {gains}" if gains else "") + (" and " if gains and params else "") + \
        (f"plant parameters {params}" if params else "")
    notes = [f"candidate: {what or 'each log its own gains and parameters'}",
             "passed: identical commands on every cycle compared; failed: a command differs "
             "(the row says which, from when)"]
    metrics = [(f"{ch}_max_abs", "N m") for ch in CHANNELS] + [
        (f"{ch}_mismatches", "cycles") for ch in CHANNELS]
    return write_summary(out, "Replay campaign (rig replay --controllers)",
                         table.sorted_rows(), [], metrics, [], notes, label="log")
