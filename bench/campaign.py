"""`rig bench --json campaign`: campaign throughput on this machine with 1 and 2 workers.

The same small campaign (a 3 s sequence of the simulated rig, the points differing only
in the sensor noise seed sim.seed, so every run costs the same) runs through the whole
path a campaign takes (rig.campaign.driver: the engine on a LocalCluster, the workers
writing the files and running rig.session.Session, the metrics from the log, the rows
to CSV and Parquet) with 1 and then 2 worker processes. Each cluster first runs one
warm-up point per worker (its imports and the compiled plant loaded from numba's cache),
then ``points`` timed points:

  campaign_points_per_min_1, _2   points per minute of wall time, from the first point
                                  submitted to the last row written (cluster start-up
                                  and warm-up excluded)
  campaign_scaling_2_over_1       their ratio (2 cores: at most 2)
  campaign_overhead_s             per point, what a worker spends beyond the run itself:
                                  wall time x workers / points - the mean of the runs'
                                  own wall time (RunResult.wall_time), 1 worker: files,
                                  Session set-up, the log writer, metrics, the engine
  campaign_run_s                  mean wall time of one run (RunResult.wall_time), 1 worker
  campaign_cpu_s_per_point        mean CPU seconds of a point on its worker (the worker
                                  process and the run's log writer), 1 worker: what a
                                  point costs whatever else the machine runs
  campaign_cores_per_worker       campaign_cpu_s_per_point over the wall time per point
                                  with 1 worker: the cores one worker keeps busy (2 free
                                  cores take 2 / this workers at full speed)
  campaign_load_avg               the 1-minute load average at the end (a shared machine:
                                  the figures hold only for a quiet one)
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SEQUENCE = """name: bench
initial: {r_g: 0.5, clamp_mode: open_loop}
steps:
  - {name: clamp, ramp: {T_ms: 0.2, duration: 0.2}}
  - {name: spin up, ramp: {omega_p: 50, rate: 50}}
  - {name: load on, ramp: {T_load: 20, duration: 0.2}}
  - {name: settle, hold: 0.4}
  - {name: load off, ramp: {T_load: 0, duration: 0.2}}
  - {name: spin down, ramp: {omega_p: 0, rate: 50}}
"""


def _campaign(d: Path, n: int, first_seed: int) -> Path:
    (d / "bench.yaml").write_text(SEQUENCE)
    f = d / f"c{first_seed}.yaml"
    f.write_text(f"name: bench{first_seed}\nsequence: bench.yaml\nlogs: none\n"
                 f"parameters:\n  sim.seed: {{min: {first_seed}, max: {first_seed + n - 1}, "
                 f"count: {n}}}\n")
    return f


def _timed(workers: int, points: int, d: Path) -> tuple[float, list[float], list[float]]:
    """(wall seconds of the timed points, their runs' own wall times, their CPU times)."""
    from rig.campaign.driver import _warm_numba, campaign_columns
    from rig.campaign.engine import Engine, Task
    from rig.campaign.point import run_point
    from rig.campaign.results import Table
    from rig.campaign.spec import load_campaign

    _warm_numba(None)
    with Engine(workers=workers) as eng:
        for seed0, n, timed in ((1000 * workers, workers, False),
                                (1000 * workers + 100, points, True)):
            camp = load_campaign(_campaign(d, n, seed0))
            pts = camp.points()
            table = Table(d / f"out{seed0}", campaign_columns(camp, pts))
            tasks = [Task(p.key, {"key": p.key, "index": p.index, "log_name": f"{p.key}.mcap",
                                  "files": p.files, "inject": p.inject,
                                  "metrics": camp.metrics, "criteria": [], "logs": "none",
                                  "out": None}) for p in pts]
            t0 = time.perf_counter()
            runs, cpus = [], []
            for res in eng.run(tasks, run_point):
                if res.error or res.value is None:
                    raise RuntimeError(f"campaign bench point failed: {res.error}")
                runs.append(res.value["run_s"])
                cpus.append(res.value["cpu_s"])
                table.append({"point": 0, "key": res.key, **res.value["values"],
                              "pass": res.value["pass"], "run_s": res.value["run_s"],
                              "wall_s": res.wall_s, "worker": res.worker})
            table.finish()
            wall = time.perf_counter() - t0
        return wall, runs, cpus


def run(points: int = 8) -> dict:
    with tempfile.TemporaryDirectory(prefix="rig-bench-campaign-") as tmp:
        d = Path(tmp)
        w1, runs1, cpus1 = _timed(1, points, d)
        w2, _, _ = _timed(2, points, d)
    ppm1, ppm2 = points / w1 * 60.0, points / w2 * 60.0
    run_s = statistics.mean(runs1)
    cpu_s = statistics.mean(cpus1)
    return {"campaign_points_per_min_1": round(ppm1, 2),
            "campaign_points_per_min_2": round(ppm2, 2),
            "campaign_scaling_2_over_1": round(ppm2 / ppm1, 3),
            "campaign_overhead_s": round(w1 / points - run_s, 3),
            "campaign_run_s": round(run_s, 3),
            "campaign_cpu_s_per_point": round(cpu_s, 3),
            "campaign_cores_per_worker": round(cpu_s / (w1 / points), 3),
            "campaign_points": points,
            "campaign_load_avg": round(os.getloadavg()[0], 2)}
