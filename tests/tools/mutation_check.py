#!/usr/bin/env python3
"""The suite's teeth: deliberate faults in the model and the safety code, each caught.

    python3 tests/tools/mutation_check.py            # every mutation (~10-15 min)
    python3 tests/tools/mutation_check.py --only staleness_doubled --no-control
    python3 tests/tools/mutation_check.py --list

For each mutation of MUTATIONS the repository is copied once to a temporary directory
(the files git tracks or would track, and the compiled plant's numba cache, so the copy
does not compile again); the mutation is one exact text edit of one file of the copy
(the edit must match exactly once), the mutation's named tests run in the copy
(`python3 -m pytest`, in the copy, so the copy's code is imported), the file is put back.
This working tree is never edited. A control run of the same tests on the unmutated copy
comes first (the tests must pass there, or a failure would prove nothing).

Prints per mutation the tests that failed; exit 0 when every mutation failed at least
one test and every control passed, 1 otherwise, 2 on a bad argument.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    file: str                  # relative to the repository
    old: str                   # exact text, once in the file
    new: str
    tests: tuple               # pytest arguments: files and node ids


MUTATIONS = (
    Mutation("inertia_J_p_plus_5pct", "the primary shaft's inertia J_p 5 % too large",
             "configs/plant/empact.yaml",
             "J_p:         {value: 0.029922,", "J_p:         {value: 0.0314181,",
             ("tests/test_modal.py",)),
    Mutation("worm_friction_off", "the worm mesh's friction element left out of the model",
             "plant/model.py",
             "            for e in params.friction.elements:\n",
             "            for e in [e for e in params.friction.elements if e.name != 'worm']:\n",
             ("tests/test_paper_validation.py::test_run_completes",
              "tests/test_paper_validation.py::"
              "test_primary_servo_torque_near_zero_while_not_shifting",
              "tests/test_model.py")),
    Mutation("safe_stop_releases_50ms_early",
             "the safe stop's release starts 50 ms before its rule allows (debounce, settle)",
             "rig/safety/safestop.py",
             "                ok = t - self.t_below >= cfg.debounce_s - 1e-12\n",
             "                ok = t + 0.05 - self.t_below >= cfg.debounce_s - 1e-12\n",
             ("tests/test_safety_supervisor.py", "tests/test_safety_supervisor_inputs.py",
              "tests/test_safety_lockstep.py")),
    Mutation("safe_stop_releases_50ms_early_stale",
             "with the torque sensors stale, the release starts 50 ms before settle_s",
             "rig/safety/safestop.py",
             "                ok = t - t_ref >= cfg.settle_s - 1e-12\n",
             "                ok = t + 0.05 - t_ref >= cfg.settle_s - 1e-12\n",
             ("tests/test_safety_supervisor.py", "tests/test_safety_supervisor_inputs.py",
              "tests/test_safety_lockstep.py")),
    Mutation("staleness_limit_doubled", "every frame judged stale only at twice its limit",
             "rig/safety/watchdogs.py",
             "            if age is None or not age <= limit:\n",
             "            if age is None or not age <= 2 * limit:\n",
             ("tests/test_safety_supervisor.py", "tests/test_safety_supervisor_inputs.py",
              "tests/test_faults_injected.py")),
    Mutation("traction_scale_0.9", "the model's traction coefficient mu x 0.9 (eq 16)",
             "plant/model.py",
             "        ST[sk.S_GROSS] = 1.0\n", "        ST[sk.S_GROSS] = 0.9\n",
             ("tests/test_model.py", "tests/test_model_compiled.py",
              "tests/test_paper_validation.py::test_slip_within_a_point_of_the_models_maximum",
              "tests/test_paper_validation.py::test_clamping_force_10kN_then_18_not_20")),
    Mutation("safe_stop_ignores_the_shafts",
             "the safe stop releases the clamping as soon as drive and load torque are out, "
             "whatever the shafts still carry (its order kept, its condition gone)",
             "rig/safety/safestop.py",
             "            if ok:\n                self.phase = \"release\"\n",
             "            if True:\n                self.phase = \"release\"\n",
             ("tests/test_safety_lockstep.py",
              "tests/test_safety_rig_failures.py::"
              "test_a_controller_that_raises_is_a_fault_and_a_safe_stop",
              "tests/test_safety_rig_failures.py::"
              "test_any_other_exception_in_the_cycle_hands_over_to_the_emergency_stop",
              "tests/test_safety_rig_failures.py::"
              "test_a_run_past_its_time_limit_is_stopped_not_cut_off")),
    Mutation("spindle_friction_halved",
             "the secondary spindle's load-dependent friction halved (the 2 kN of F_s)",
             "configs/plant/empact.yaml",
             'load_c:  {value: 0.05, unit: "1", source: estimate, note: "with gears_s',
             'load_c:  {value: 0.025, unit: "1", source: estimate, note: "with gears_s',
             ("tests/test_paper_validation.py::test_clamping_force_10kN_then_18_not_20",)),
    Mutation("device_watchdog_doubled",
             "the simulated devices take torque off 40 ms after the last heartbeat, not 20",
             "rig/sim/devices.py",
             "        limit = self.cfg.device_watchdog_s\n",
             "        limit = 2 * self.cfg.device_watchdog_s\n",
             ("tests/test_faults_injected.py",)),
)


def _copy_tree(dest: Path) -> None:
    """The files git tracks or would track, and the numba caches beside the plant."""
    names = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, names):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    for cache in ROOT.glob("*/__pycache__"):
        for f in cache.iterdir():
            if f.suffix in (".nbi", ".nbc"):
                (dest / cache.relative_to(ROOT)).mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, dest / f.relative_to(ROOT))


def _pytest(tree: Path, tests: tuple, report: Path) -> tuple[int, list[str], float]:
    """Run the tests in the copy; (exit status, failed node ids, seconds)."""
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        f"--junitxml={report}", *tests], cwd=tree, capture_output=True,
                       text=True)
    failed = []
    if report.exists():
        for case in ET.parse(report).getroot().iter("testcase"):
            if case.find("failure") is not None or case.find("error") is not None:
                failed.append(f"{case.get('classname')}::{case.get('name')}")
        report.unlink()
    if p.returncode not in (0, 1) and not failed:
        failed = [f"(pytest exit {p.returncode}: {p.stdout[-300:]}{p.stderr[-300:]})"]
    return p.returncode, failed, time.monotonic() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--only", action="append", metavar="NAME", help="just this mutation")
    ap.add_argument("--no-control", action="store_true",
                    help="skip the control run of each mutation's tests on the unmutated copy")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = ap.parse_args(argv)
    chosen = list(MUTATIONS)
    if args.only:
        known = {m.name for m in MUTATIONS}
        bad = [n for n in args.only if n not in known]
        if bad:
            print(f"mutation_check: unknown mutation {bad[0]!r}; known: {', '.join(sorted(known))}",
                  file=sys.stderr)
            return 2
        chosen = [m for m in MUTATIONS if m.name in args.only]
    if args.list:
        for m in chosen:
            print(f"{m.name}: {m.what} ({m.file}); tests: {' '.join(m.tests)}")
        return 0
    ok = True
    rows = []
    with tempfile.TemporaryDirectory(prefix="mutation-check-") as tmp:
        tree = Path(tmp) / "tree"
        _copy_tree(tree)
        probe = subprocess.run([sys.executable, "-c", "import rig; print(rig.__file__)"],
                               cwd=tree, capture_output=True, text=True)
        if not probe.stdout.startswith(str(tree)):
            print(f"mutation_check: the copy imports {probe.stdout.strip()!r}, not its own "
                  "code", file=sys.stderr)
            return 1
        report = Path(tmp) / "report.xml"
        for m in chosen:
            path = tree / m.file
            original = path.read_text(encoding="utf-8")
            if original.count(m.old) != 1:
                print(f"{m.name}: the edit matches {original.count(m.old)} times in {m.file} "
                      "(expected once): the mutation list is out of date", file=sys.stderr)
                ok = False
                continue
            if not args.no_control:
                status, failed, secs = _pytest(tree, m.tests, report)
                if status != 0:
                    print(f"{m.name}: control run FAILED ({secs:.0f} s): {failed}")
                    ok = False
                    continue
            backup = Path(tmp) / "original"
            shutil.copy2(path, backup)          # put back with its time stamp (numba's cache)
            try:
                path.write_text(original.replace(m.old, m.new), encoding="utf-8")
                status, failed, secs = _pytest(tree, m.tests, report)
            finally:
                shutil.copy2(backup, path)
            caught = bool(failed)
            ok &= caught
            rows.append((m, failed, secs))
            print(f"{m.name}: {'caught' if caught else 'NOT CAUGHT'} by {len(failed)} "
                  f"test(s) in {secs:.0f} s", flush=True)
            for f in failed:
                print(f"    {f}")
    print()
    print("| mutation | what | tests that failed |")
    print("|---|---|---|")
    for m, failed, _ in rows:
        print(f"| `{m.name}` | {m.what} | {', '.join(f.split('::')[-1] for f in failed) or 'NONE'} |")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
