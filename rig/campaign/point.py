"""One point of a campaign, on a worker: its files written, one lockstep run, its metrics.

``run_point(payload)`` is the task function of ``rig campaign`` (rig.campaign.engine runs
it on the Dask workers). The payload carries the point's whole configuration as text
(no shared file system assumed)::

    {"key": ..., "index": 17, "log_name": "slip-0017-3fa9c2d1.mcap",
     "files": {"rig.yaml": ..., "empact.dbc": ..., "controllers.yaml": ...,
               "plant.yaml": ..., "sequence.yaml": ...},
     "inject": ["gross_slip@6.0"], "metrics": [...], "criteria": [...],
     "logs": "all" | "failed" | "none", "out": {"dir": ..., "token": ...} | None}

The worker writes the files into a directory of its own, runs
``rig.session.Session(sequence.yaml, bus="sim", fast=True, log=..., config=rig.yaml,
gains=controllers.yaml, params=plant.yaml, inject=...)`` (deterministic: the same
payload gives the same row on any worker), computes the metrics from the run's log and
judges the criteria. The log, when kept, goes straight into ``out["dir"]/logs/`` when
that directory is this worker's too (the engine's token file is there: a LocalCluster,
or a shared file system), else back as bytes in the result (``log_bytes``), which the
engine writes.

``materialise(payload, dir)`` writes the same files (to run a point alone with
``rig run``: rig campaign FILE --point N).
"""
from __future__ import annotations

import os
import resource
import shutil
import tempfile
from multiprocessing.util import Finalize
from pathlib import Path

__all__ = ["run_point", "materialise", "judge", "sees", "TOKEN_FILE"]

TOKEN_FILE = ".campaign-token"
_WORKDIR: list = []


def _workdir() -> Path:
    """This process's own directory for the runs' files, made once (the DBC written there
    stays, so the compiled database is cached across points: rig.can.dbc.load_dbc) and
    removed when the process ends (a worker process of multiprocessing too); the
    directories of this user's processes that died without removing theirs (SIGKILL) go
    when the next one is made."""
    if not _WORKDIR:
        _remove_dead()
        d = Path(tempfile.mkdtemp(prefix=f"rig-campaign-{os.getpid()}-"))
        Finalize(None, shutil.rmtree, args=(d, True), exitpriority=0)
        _WORKDIR.append(d)
    return _WORKDIR[0]


def _remove_dead() -> None:
    for d in Path(tempfile.gettempdir()).glob("rig-campaign-*-*"):
        try:
            pid = int(d.name.split("-")[2])
            if d.stat().st_uid != os.getuid():
                continue
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, True)
        except (ValueError, OSError):
            continue


def materialise(payload: dict, directory: str | Path) -> dict:
    """Write the point's files into ``directory``; their paths {name: Path}. A file that
    already holds the same text is not rewritten."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, text in payload["files"].items():
        f = d / name
        if not (f.is_file() and f.read_text(encoding="utf-8") == text):
            f.write_text(text, encoding="utf-8")
        out[name] = f
    return out


def sees(directory: str, token: str) -> bool:
    """Whether ``directory`` of the engine's machine is this process's too (its token)."""
    try:
        return (Path(directory) / TOKEN_FILE).read_text(encoding="utf-8").strip() == token
    except OSError:
        return False


def judge(criteria: list[str], values: dict) -> list[str]:
    """The criteria that do not hold for the metric ``values`` (None fails a criterion)."""
    from rig.campaign.metrics import METRICS
    from rig.sequence.conditions import compile_condition
    names = [n for n, m in METRICS.items() if m.numeric]
    signals = {k: float(v) for k, v in values.items()
               if k in METRICS and METRICS[k].numeric and v is not None}
    return [c for c in criteria if not compile_condition(c, names=names)(signals, {})]


def _cpu() -> float:
    """CPU seconds of this process and of its children that ended (the runs' log
    writers): what a point costs whatever else the machine runs."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime


def run_point(payload: dict) -> dict:
    """The row of one point (module docstring); an exception is the task's error."""
    from rig.campaign import metrics as M
    from rig.rigconfig import load_rig_config
    from rig.session import Session

    cpu0 = _cpu()
    wd = _workdir()
    files = materialise(payload, wd)
    log = wd / payload["log_name"]
    if log.exists():
        log.unlink()
    try:
        ses = Session(str(files["sequence.yaml"]), bus="sim", fast=True, log=log,
                      config=str(files["rig.yaml"]), gains=str(files["controllers.yaml"]),
                      params=str(files["plant.yaml"]), inject=list(payload["inject"]))
        res = ses.run()
        result = {"ok": bool(res.ok), "reason": res.reason, "faults": list(res.faults),
                  "sim_time": res.sim_time, "wall_time": res.wall_time, "cycles": res.cycles,
                  "log_problem": res.log_problem}
        names = payload["metrics"]
        problems = []
        try:
            data, events = M.read(str(log), M.needs_of(names))
        except Exception as exc:       # noqa: BLE001 - an unreadable log: the row says so
            from rig.errors import describe
            data, events = {}, []
            problems.append(f"log: {describe(exc)}")
        inject = [(t.split("@")[0].strip(), float(t.split("@")[1])) for t in payload["inject"]]
        run = M.Run(result, data, events, inject, load_rig_config(files["rig.yaml"]))
        values = M.compute(names, run)
        problems.extend(values.pop("_errors"))
        failed = judge(payload["criteria"], values)
        ok = not failed and not problems
        row = {"values": values, "pass": ok, "failed": "; ".join(failed),
               "error": "; ".join(problems) or None, "run_s": res.wall_time,
               "sim_time_s": res.sim_time, "log": ""}
        row["cpu_s"] = _cpu() - cpu0
        policy = payload["logs"]
        if policy == "all" or (policy == "failed" and not ok):
            row["log"] = payload["log_name"]
            out = payload.get("out")
            if out and sees(out["dir"], out["token"]):
                dest = Path(out["dir"]) / "logs" / payload["log_name"]
                dest.parent.mkdir(parents=True, exist_ok=True)
                part = dest.with_name(dest.name + ".part")
                shutil.copyfile(log, part)
                os.replace(part, dest)
            else:
                row["log_bytes"] = log.read_bytes()
        return row
    finally:
        if log.exists():
            log.unlink()
