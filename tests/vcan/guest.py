"""Runs in the vcan guest (tests/vcan/harness.py's init script): every scenario of the job,
one after the other, each result one JSON line (appended and synced at once, so a guest
that dies mid-way still returns what ran)."""
import importlib
import json
import os
import signal
import sys
import time
import traceback


class ScenarioTimeout(Exception):
    pass


def _alarm(signum, frame):
    raise ScenarioTimeout("scenario timed out")


def main(job_path: str) -> int:
    with open(job_path) as f:
        job = json.load(f)
    signal.signal(signal.SIGALRM, _alarm)
    # the imports first, untimed: over 9p under TCG they are most of the cost
    t0 = time.monotonic()
    modules = {}
    for name in job["scenarios"]:
        module = name.rpartition(".")[0]
        try:
            modules[module] = importlib.import_module(f"vcan.{module}")
        except BaseException:   # noqa: BLE001 - reported by each of its scenarios
            modules[module] = traceback.format_exc()
    print(f"imports: {time.monotonic() - t0:.1f} s", flush=True)
    with open(job["results"], "a") as out:
        for name in job["scenarios"]:
            module, _, func = name.rpartition(".")
            t0 = time.monotonic()
            res = {"scenario": name}
            signal.alarm(int(job["timeout_s"]))
            try:
                mod = modules[module]
                if isinstance(mod, str):
                    raise ImportError(f"vcan.{module} did not import:\n{mod}")
                fn = getattr(mod, func)
                res.update(status="passed", out=fn())
            except BaseException:   # noqa: BLE001 - every failure goes back to the host
                res.update(status="failed", error=traceback.format_exc())
            finally:
                signal.alarm(0)
            res["seconds"] = round(time.monotonic() - t0, 2)
            try:
                line = json.dumps(res, default=str)
            except (TypeError, ValueError) as exc:
                line = json.dumps({"scenario": name, "status": "failed",
                                   "error": f"result not JSON: {exc}", "seconds": res["seconds"]})
            out.write(line + "\n")
            out.flush()
            os.fsync(out.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
