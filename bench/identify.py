"""`rig bench --json identify`: what `rig identify --fit traction` costs on the paper's
validation run.

A log of sequences/paper_validation.yaml of the configuration directory
(plant.config.config_path) on the simulated rig (lockstep, --fast, about 65 s of rig
time) is made in a temporary directory, then identified from the
shipped parameters with ``--fit traction`` in as many worker processes as this process
may use: ``identify_traction_wall_s`` the wall time of the fit (reading the log and the
replays of the report apart: ``identify_total_wall_s``), ``identify_evaluations`` the
model evaluations it took, ``identify_s_per_evaluation`` their wall time each over the
processes. The machine is shared: the load average is reported beside.
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

__all__ = ["run"]


def run() -> dict:
    from plant.config import config_path
    from rig.identify.run import Options, identify
    from rig.session import Session

    with tempfile.TemporaryDirectory(prefix="rig-bench-identify-") as tmp:
        log = str(Path(tmp) / "paper_validation.mcap")
        t0 = time.perf_counter()
        sequence = config_path("sequences", "paper_validation.yaml")
        made = Session(str(sequence), fast=True, log=log).run()
        made_s = time.perf_counter() - t0
        if not made.ok:
            return {"identify_error": f"the validation run failed: {made.reason}"}
        rep, status = identify(Options(logs=[log], fit="traction",
                                       out=str(Path(tmp) / "fitted.yaml")))
    fitted = [p["name"] for p in rep["parameters"] if p["identifiable"]]
    return {
        "identify_traction_wall_s": round(rep["fit_wall_seconds"], 2),
        "identify_total_wall_s": round(rep["wall_seconds"], 2),
        "identify_evaluations": rep["evaluations"],
        "identify_s_per_evaluation": round(rep["fit_wall_seconds"] * rep["processes"]
                                           / max(1, rep["evaluations"]), 3),
        "identify_processes": rep["processes"],
        "identify_steps": rep["iterations"],
        "identify_log_s": round(rep["logs"][0]["seconds"], 2),
        "identify_made_log_wall_s": round(made_s, 2),
        "identify_fitted": fitted,
        "identify_status": status,
        "identify_load_average": round(os.getloadavg()[0], 2),
    }
