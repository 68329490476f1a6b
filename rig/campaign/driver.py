"""Run a campaign into a directory: the points on the engine, the rows as they arrive,
the summary at the end, and a rerun that resumes.

    out = run_campaign(load_campaign("configs/campaigns/slip_robustness.yaml"),
                       "logs/campaign-slip_robustness", workers=None, scheduler=None)

The directory holds ``campaign.yaml`` (the file as run), ``results.csv`` and
``results.parquet`` (rig/campaign/results.py), ``summary.md``, ``summary.html``,
``plots/`` and ``logs/`` (the MCAP logs kept: ``--logs all|failed|none``). A point whose
row is there is not run again (its key is the hash of its whole configuration, so a
changed campaign file runs its changed points only); a row of a point lost to dying
workers is run again. Ctrl-C (or SIGTERM) stops the engine, keeps every row that
arrived, writes the summary of what is there and raises KeyboardInterrupt.

``drive()`` is the part shared with the replay campaign (rig/campaign/replay.py).
"""
from __future__ import annotations

import os
import secrets
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rig.campaign.engine import Engine, Task
from rig.campaign.point import TOKEN_FILE, run_point
from rig.campaign.progress import NoProgress, Progress
from rig.campaign.results import Table
from rig.campaign.summary import write_summary

__all__ = ["run_campaign", "drive", "campaign_columns", "Item", "write_log"]


@dataclass
class Item:
    """One row to be: its key, the task's payload, and the row's own columns."""
    key: str
    payload: dict
    row: dict


def write_log(directory: Path, name: str, data: bytes) -> None:
    """A log the worker sent back as bytes, into DIR/logs (never half written)."""
    dest = directory / "logs" / name
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    part.write_bytes(data)
    os.replace(part, dest)


def _say(stream, text: str) -> None:
    if stream is not None:
        print(text, file=stream, flush=True)


def drive(items: list[Item], fn: Callable, table: Table, to_row: Callable, *, label: str,
          workers: int | None = None, scheduler: str | None = None, quiet: bool = False,
          stream=None, before: Callable | None = None) -> dict:
    """Run the items whose key has no row in ``table`` yet (rows of lost points are run
    again), appending ``to_row(item, result)`` as each result arrives. ``before(engine)``
    runs once the engine is up (e.g. the token file). Returns {"ran", "skipped",
    "interrupted"}; on Ctrl-C the table is finished before KeyboardInterrupt propagates."""
    stream = sys.stderr if stream is None else stream
    keys = {it.key for it in items}
    done = table.load(keys)
    redo = {k for k, r in done.items() if str(r.get("error") or "").startswith("lost:")}
    todo = [it for it in items if it.key not in done or it.key in redo]
    where = (f"scheduler {scheduler}" if scheduler else
             f"{workers or os.cpu_count()} local worker processes")
    unit = "logs" if label == "replay" else "points"

    def plan() -> None:
        _say(stream, f"{label}: {len(items)} {unit}, "
                     f"{len(items) - len(todo)} done before, {len(todo)} to run on {where}; "
                     f"results in {table.dir}" + (f" ({table.other} rows of other points "
                                                 f"moved to results-other.csv)"
                                                 if table.other else ""))
    if not todo:
        plan()
        table.finish()
        return {"ran": 0, "skipped": len(items), "interrupted": False}
    failed0 = sum(1 for k, r in done.items() if k not in redo and not r.get("pass"))
    by_key = {it.key: it for it in todo}
    ran = 0
    eng = Engine(workers=workers, scheduler=scheduler)
    if scheduler is None:
        _warm_numba(stream)
    try:
        eng.start()             # an unreachable scheduler: its one line, nothing run
    except BaseException:
        eng.close()
        raise
    plan()
    progress = NoProgress() if quiet else Progress(
        label, len(items), done=len(items) - len(todo), failed=failed0, stream=stream,
        unit=unit)
    t0 = time.monotonic()
    try:
        with eng:
            if before is not None:
                before(eng)
            for res in eng.run([Task(it.key, it.payload) for it in todo], fn):
                row = to_row(by_key[res.key], res)
                table.append(row)
                ran += 1
                progress.update(bool(row.get("pass")))
    except KeyboardInterrupt:
        progress.close()
        table.finish()
        _say(stream, f"{label}: interrupted after {ran} of {len(todo)} runs "
                     f"({time.monotonic() - t0:.0f} s); the same command again resumes")
        raise
    finally:
        table.close()
    progress.close()
    table.finish()
    return {"ran": ran, "skipped": len(items) - len(todo), "interrupted": False,
            "wall_s": time.monotonic() - t0}


def _warm_numba(stream) -> None:
    """The plant's compiled step built once here (or found in numba's cache next to the
    sources, which every worker of this machine then loads) rather than by every worker
    at once."""
    from plant import jit, stepkernel
    if jit.cached(stepkernel.step_kernel):
        return
    _say(stream, "compiling the plant model once before the workers start "
                 "(after an install or an edit, about 20 s)")
    from plant.model import Plant
    from plant.params import load_params
    Plant(load_params())


def _kind(values: list) -> str:
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return "bool"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int"
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float"
    return "str"


def campaign_columns(camp, points) -> list[tuple[str, str]]:
    """The result table's columns: point, key, sequence, each parameter, seed, inject,
    each metric, pass, failed, error, log, run_s, cpu_s, wall_s, worker."""
    from rig.campaign.metrics import METRICS
    cols = [("point", "int"), ("key", "str"), ("sequence", "str")]
    cols += [(p.path, _kind([pt.values.get(p.path) for pt in points])) for p in camp.params]
    cols += [("seed", "int"), ("inject", "str")]
    cols += [(m, METRICS[m].kind) for m in camp.metrics]
    cols += [("pass", "bool"), ("failed", "str"), ("error", "str"), ("log", "str"),
             ("run_s", "float"), ("cpu_s", "float"), ("wall_s", "float"), ("worker", "str")]
    return cols


def run_campaign(camp, out: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, logs: str | None = None, quiet: bool = False,
                 stream=None) -> dict:
    """Every point of ``camp`` (rig.campaign.spec.Campaign) into ``out`` (module
    docstring); returns the summary's counts, the table's rows and the paths."""
    out = Path(out).resolve()
    points = camp.points()
    table = Table(out, campaign_columns(camp, points))
    token = secrets.token_hex(16)
    policy = logs or camp.logs
    seq_names = [s[3] for s in camp.sequences]
    items = []
    for pt in points:
        log_name = f"{camp.name}-{pt.index:04d}-{pt.key[:8]}.mcap"
        payload = {"key": pt.key, "index": pt.index, "log_name": log_name, "files": pt.files,
                   "inject": pt.inject, "metrics": camp.metrics,
                   "criteria": [c for c, _ in camp.criteria], "logs": policy,
                   "out": {"dir": str(out), "token": token}}
        row = {"point": pt.index, "key": pt.key, "sequence": seq_names[pt.sequence],
               **pt.values, "seed": pt.seed, "inject": " ".join(pt.inject)}
        items.append(Item(pt.key, payload, row))

    def before(eng) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "campaign.yaml").write_text(camp.text, encoding="utf-8")
        (out / TOKEN_FILE).write_text(token, encoding="utf-8")

    def to_row(item: Item, res) -> dict:
        row = dict(item.row)
        v = res.value
        row.update({"worker": res.worker, "wall_s": res.wall_s})
        if v is None:
            row.update({"pass": False, "error": res.error or "no result"})
            return row
        if v.get("log_bytes") is not None:
            write_log(out, v["log"], v["log_bytes"])
        row.update(v["values"])
        row.update({"pass": v["pass"], "failed": v["failed"], "error": v["error"] or res.error,
                    "log": v["log"], "run_s": v["run_s"], "cpu_s": v.get("cpu_s")})
        return row

    try:
        info = drive(items, run_point, table, to_row, label=f"campaign {camp.name}",
                     workers=workers, scheduler=scheduler, quiet=quiet, stream=stream,
                     before=before)
    except KeyboardInterrupt:
        _summary(camp, out, table)          # of the rows there are
        raise
    summary = _summary(camp, out, table)
    return {**info, **summary, "dir": str(out), "rows": table.sorted_rows()}


def _summary(camp, out: Path, table: Table) -> dict:
    from rig.campaign.metrics import METRICS
    notes = [f"campaign file: {camp.path}", f"design: {camp.design}" +
             (f", {camp.n_points} points, seed {camp.seed}" if camp.design != "grid" else ""),
             "sequences: " + ", ".join(s[3] for s in camp.sequences)]
    if camp.inject:
        notes.append("injected in every run: " + ", ".join(camp.inject))
    return write_summary(out, f"Campaign {camp.name}", table.sorted_rows(),
                         [p.path for p in camp.params],
                         [(m, METRICS[m].unit) for m in camp.metrics],
                         [c for c, _ in camp.criteria], notes)
