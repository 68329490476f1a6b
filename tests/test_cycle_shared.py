"""One cycle for the rig, the simulated rig and the replay (rig/cycle.py): the replay of a
log runs the very update the run ran, and no other module of rig/ computes a cycle of its
own (the supervisor, the sequence or the controllers stepped in a loop of its own; the
estimator alone is the plant replay's too, for the simulated r_g and nu)."""
import ast
from pathlib import Path

from rig.cycle import RigUpdate
from rig.replay import replay_controllers
from rig.session import Session

ROOT = Path(__file__).resolve().parents[1]
SEQ = str(ROOT / "configs" / "sequences" / "smoke.yaml")

# calls that make up the cycle's computation; each belongs to RigUpdate alone
CYCLE_CALLS = {("sup", "update"), ("supervisor", "update"), ("sup", "commands"),
               ("ctl", "step"), ("controllers", "step"), ("seq", "update")}


def _spy(monkeypatch):
    seen = []
    update = RigUpdate.update

    def spy(self, *args):
        seen.append(self)
        return update(self, *args)

    monkeypatch.setattr(RigUpdate, "update", spy)
    return seen


def test_the_replay_runs_the_update_the_run_ran(tmp_path, monkeypatch):
    seen = _spy(monkeypatch)
    log = tmp_path / "smoke.mcap"
    res = Session(SEQ, fast=True, log=log).run()
    ran = len(seen)
    assert ran == res.cycles and all(type(u) is RigUpdate for u in seen)
    rep = replay_controllers(log, parallel=False)
    assert len(seen) - ran == rep["cycles"] == rep["cycles_compared"] == res.cycles
    assert rep["identical"] is True


def test_no_second_copy_of_the_cycle_in_rig():
    found = []
    for path in sorted((ROOT / "rig").rglob("*.py")):
        if path == ROOT / "rig" / "cycle.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                recv = node.func.value
                name = recv.attr if isinstance(recv, ast.Attribute) else getattr(recv, "id", "")
                if (name, node.func.attr) in CYCLE_CALLS:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}.{node.func.attr}")
    assert found == [], found


def test_the_check_finds_a_copy(tmp_path):
    """The check above can fail: a module that steps the supervisor itself is found."""
    src = "def replay(sup, ctl, meas):\n    d = sup.update(0, meas, {}, {}, {})\n    return ctl.step(meas, {})\n"
    tree = ast.parse(src)
    calls = [(n.func.value.id, n.func.attr) for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)]
    assert set(calls) <= CYCLE_CALLS and len(calls) == 2
