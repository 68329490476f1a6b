"""`rig bench --json plot`: how long `rig plot` takes on the paper's validation log, beside
`rig replay --plant --plot` on the same log (the target: the plot at most as slow).

One log of configs/sequences/paper_validation.yaml (lockstep, --fast, about 48 s of log)
is made in a temporary directory; then each command runs ``repeats`` times as an
operator starts it (its own process: imports, reading the log, drawing, writing the PNG),
and the medians are the figures: ``plot_wall_s`` (`rig plot LOG -o PNG --quiet`, Figures
8 and 9) and ``replay_plant_plot_wall_s`` (`rig replay LOG --plant --plot PNG --quiet`:
the plant model run on the logged commands, then Figure 8); ``plot_over_replay`` is
their ratio (<= 1: the plot is not the slower), ``*_cpu_s`` the same in CPU time of the
process (less inflated by a loaded machine), ``log_s`` the log's length.
"""
from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

ROOT = Path(__file__).resolve().parents[1]
SEQUENCE = ROOT / "configs" / "sequences" / "paper_validation.yaml"


def _timed(argv: list[str]) -> tuple[float, float]:
    """(wall [s], CPU of the child [s]) of `python -m rig.cli ARGV`, which must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rig.cli", *argv], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run(repeats: int = 3) -> dict:
    from rig.session import Session

    with tempfile.TemporaryDirectory(prefix="bench-plot-") as tmp:
        log = Path(tmp) / "pv.mcap"
        res = Session(str(SEQUENCE), fast=True, log=log).run()
        if not res.ok:
            raise RuntimeError(f"the paper's validation run failed: {res.reason}")
        plot, replay = [], []
        for k in range(repeats):
            plot.append(_timed(["plot", str(log), "-o", os.path.join(tmp, f"p{k}.png"),
                                "--quiet"]))
            replay.append(_timed(["replay", str(log), "--plant", "--plot",
                                  os.path.join(tmp, f"r{k}.png"), "--quiet"]))
    med = statistics.median
    p_wall, r_wall = med(w for w, _ in plot), med(w for w, _ in replay)
    return {
        "plot_wall_s": p_wall,
        "plot_cpu_s": med(c for _, c in plot),
        "replay_plant_plot_wall_s": r_wall,
        "replay_plant_plot_cpu_s": med(c for _, c in replay),
        "plot_over_replay": p_wall / r_wall,
        "plot_log_s": res.sim_time,
        "plot_load_avg": os.getloadavg()[0],
    }
