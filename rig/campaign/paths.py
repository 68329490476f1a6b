"""Parameter paths of a campaign: a dotted name into one of the files a run reads.

A path names one value of one file, and a point's configuration is the base files with
those values replaced (each changed file written out again as YAML; a file no
parameter touches goes to the run as it was read, comments and all):

  plant.SECTION.KEY...     configs/plant/empact.yaml: the ``value`` of that parameter
                           (plant.traction.scale, plant.inertia.J_d,
                           plant.traction.curves.MED.mu_max)
  gains.SECTION.KEY        configs/controllers.yaml (gains.slip.kp_rel, gains.ratio.kp)
  rig.SECTION.KEY...       configs/rig.yaml; its sections also stand alone:
                           sim.seed, limits.nu.hard, safe_stop.hold_T_ms,
                           frames.TORQUE.stale_ms
  sequence.SETPOINT        the one step of the sequence that sets SETPOINT to a value other
                           than the setpoint's default (rig/sequence/setpoints.py: T_load 0,
                           T_ms 0, omega_p 0, r_g 0.5, ...): sequence.T_load on a sequence
                           with one load step; with several such steps, name one:
  sequence.STEP.KEY        KEY of the step named STEP (its ``name:``, also inside a repeat;
                           the name may hold dots and spaces: sequence.clamp 0.4.T_ms), or of
                           the step at index i of ``steps:`` (sequence.steps[3].T_load); KEY
                           is a setpoint of a set/ramp, or a parameter of the step (rate,
                           duration, timeout, tolerance, count; a hold's duration)
  sequence.initial.SETPOINT  the sequence's ``initial:`` value
  inject.FAULT             the injection time [s] of catalogue fault FAULT (rig faults):
                           the run gets --inject FAULT@VALUE

Every path is checked against the real tree of its file (a key that the file or its
reader does not have is refused, with the nearest known path as "did you mean"), and every
value by the file's own reader (its units, ranges and cross-checks) before any run.
"""
from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from typing import Any

import yaml

from plant.config import did_you_mean
from rig.sequence.model import KINDS
from rig.sequence.setpoints import SETPOINTS

__all__ = ["RIG_SECTIONS", "FILES", "Target", "PathError", "resolve", "sequence_keys",
           "get", "put", "dump", "plain", "with_values"]

# configs/rig.yaml's sections (rig/rigconfig.py), which also stand alone as prefixes
RIG_SECTIONS = ("bus", "frames", "loop", "limits", "watchdogs", "safe_stop", "sim")
FILES = ("plant", "gains", "rig", "sequence", "inject")
# parameters each step kind takes besides setpoints (rig/sequence/parser.py reads them)
_STEP_PARAMS = {"set": (), "ramp": ("rate", "duration"), "hold": ("duration",),
                "wait": ("timeout",), "shift": ("r_g", "rate", "tolerance", "timeout"),
                "repeat": ("count",)}
_INDEX = re.compile(r"^steps\[(\d+)\]$")


class PathError(Exception):
    """What is wrong with a path (the caller adds the campaign file, line and key)."""


@dataclass(frozen=True)
class Target:
    """Where a path points: ``file`` (plant, gains, rig, sequence, inject) and the keys
    into that file's YAML tree (for sequences: per sequence, sequence_keys())."""
    path: str
    file: str
    keys: tuple = ()
    base: Any = None          # the value in the base file (None: the key is added)
    integer: bool = False     # a whole number in the base file: drawn as whole numbers

    @property
    def name(self) -> str:
        """The part after the file prefix (inject: the fault's name)."""
        return ".".join(str(k) for k in self.keys) if self.file != "inject" else self.keys[0]


def _hint(word: str, known) -> str:
    """" (did you mean 'X'?)" (plant.config.did_you_mean, every hint of the project)."""
    return did_you_mean(word, list(known))


def _is_param(node: Any) -> bool:
    return isinstance(node, dict) and "value" in node


def _leaves(tree: Any, prefix: str, plant: bool) -> list[str]:
    """Every path to a value of ``tree`` (plant: to a {value: ...} parameter)."""
    out: list[str] = []
    if not isinstance(tree, dict):
        return out
    for k, v in tree.items():
        p = f"{prefix}.{k}"
        if plant and _is_param(v):
            out.append(p)
        elif isinstance(v, dict):
            out.extend(_leaves(v, p, plant))
        elif not plant and not isinstance(v, list):
            out.append(p)
    return out


def get(tree: Any, keys: tuple) -> Any:
    node = tree
    for k in keys:
        node = node[k]
    return node


def put(tree: Any, keys: tuple, value: Any) -> None:
    """Set the value at ``keys`` (the last key may be new)."""
    node = tree
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value


def plain(node: Any) -> Any:
    """The tree as plain dicts and lists (plant.config's line-keeping types dropped)."""
    if isinstance(node, dict):
        return {k: plain(v) for k, v in node.items()}
    if isinstance(node, list):
        return [plain(v) for v in node]
    return node


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)     # libyaml when there: 10x


def dump(tree: Any) -> str:
    """YAML text of a tree that plant/config.py's loader reads back to the same values."""
    return yaml.dump(plain(tree), Dumper=_DUMPER, sort_keys=False, allow_unicode=True,
                     width=100)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def resolve(path: str, trees: dict) -> Target:
    """The Target of ``path`` in the base ``trees`` ({"plant": tree, "gains": tree, "rig":
    tree, "sequence": [tree, ...], "inject": [fault names]}). PathError if it names
    nothing."""
    if not isinstance(path, str) or not path.strip():
        raise PathError("a parameter path is text such as plant.traction.scale")
    head, _, rest = path.partition(".")
    if head in RIG_SECTIONS:
        head, rest = "rig", path
    if head not in FILES:
        known = FILES + RIG_SECTIONS
        raise PathError(f"unknown parameter path '{path}': it starts with one of "
                        f"{', '.join(known)}{_hint(head, known)}")
    if not rest:
        raise PathError(f"'{path}' names a whole file; name one value in it "
                        f"(e.g. {_EXAMPLE[head]})")
    if head == "inject":
        names = trees["inject"]
        if rest not in names:
            raise PathError(f"unknown fault '{rest}' in '{path}' (list: rig faults)"
                            f"{_hint(rest, names)}")
        return Target(path, "inject", (rest,), None, False)
    if head == "sequence":
        base = None
        for i, tree in enumerate(trees["sequence"]):
            keys = sequence_keys(path, tree, i)
            if base is None:
                try:
                    base = get(tree, keys)
                except (KeyError, IndexError, TypeError):
                    base = None
        return Target(path, "sequence", (), base, False)
    return _file_target(path, head, rest, trees[head])


_EXAMPLE = {"plant": "plant.traction.scale", "gains": "gains.slip.kp_rel",
            "rig": "sim.seed", "sequence": "sequence.T_load", "inject": "inject.gross_slip"}


def _file_target(path: str, head: str, rest: str, tree: Any) -> Target:
    keys = tuple(rest.split("."))
    plant = head == "plant"
    node = tree
    for i, k in enumerate(keys):
        if not isinstance(node, dict):
            raise PathError(f"unknown parameter path '{path}': "
                            f"{head}.{'.'.join(keys[:i])} is a value, not a section")
        if k not in node:
            if plant or i < len(keys) - 1:
                leaves = _leaves(tree, head, plant)
                raise PathError(f"unknown parameter path '{path}'{_hint(path, leaves)}")
            # a key the file leaves out may still be one its reader takes (a default):
            # the reader judges when the value is checked (unknown key -> refused)
            return Target(path, head, keys, None, False)
        node = node[k]
    if plant:
        if not _is_param(node):
            inner = _leaves(node, path, True) if isinstance(node, dict) else []
            raise PathError(f"'{path}' is a section of the plant parameters, not one "
                            f"parameter" + (f" (in it: {', '.join(inner[:4])}"
                                            f"{', ...' if len(inner) > 4 else ''})"
                                            if inner else ""))
        base = node["value"]
        return Target(path, head, keys + ("value",), base, _is_int(base))
    if isinstance(node, (dict, list)):
        inner = _leaves(node, path, False) if isinstance(node, dict) else []
        raise PathError(f"'{path}' is a section, not one value"
                        + (f" (in it: {', '.join(inner[:4])}{', ...' if len(inner) > 4 else ''})"
                           if inner else ""))
    return Target(path, head, keys, node, _is_int(node))


# -- sequences -------------------------------------------------------------------------
def _steps(tree: Any, keys: tuple = ("steps",)):
    """Every step mapping as written, with its keys from the root, repeats included."""
    items = tree.get(keys[-1]) if isinstance(tree, dict) else None
    if not isinstance(items, list):
        return
    for i, step in enumerate(items):
        if not isinstance(step, dict):
            continue
        yield keys + (i,), step
        body = step.get("repeat")
        if isinstance(body, dict):
            yield from _steps(body, keys + (i, "repeat", "steps"))


def _label(keys: tuple) -> str:
    """("steps", 2, "repeat", "steps", 0) -> steps[2].repeat.steps[0]"""
    out = ""
    for k in keys:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


def _kind(step: dict) -> str | None:
    return next((k for k in step if k in KINDS), None)


def _step_name(step: dict) -> str:
    name = step.get("name")
    return name.strip() if isinstance(name, str) else ""


def sequence_keys(path: str, tree: Any, index: int = 0) -> tuple:
    """The keys of ``path`` (sequence.X...) in one sequence's tree; PathError if it names
    no value of it (``index`` names the sequence in messages)."""
    rest = path[len("sequence."):]
    name = tree.get("name", f"sequences[{index}]") if isinstance(tree, dict) else "?"
    if "." not in rest:
        return _setpoint_keys(path, rest, tree, name)
    ref, key = rest.rsplit(".", 1)
    if ref == "initial":
        if key not in SETPOINTS:
            raise PathError(f"unknown setpoint '{key}' in '{path}'{_hint(key, SETPOINTS)}; "
                            f"setpoints: {', '.join(SETPOINTS)}")
        return ("initial", key)
    m = _INDEX.match(ref)
    if m:
        steps = tree.get("steps") if isinstance(tree, dict) else None
        i = int(m.group(1))
        if not isinstance(steps, list) or i >= len(steps) or not isinstance(steps[i], dict):
            n = len(steps) if isinstance(steps, list) else 0
            raise PathError(f"'{path}': sequence '{name}' has {n} steps (steps[0] to "
                            f"steps[{n - 1}])")
        return _step_key(path, ("steps", i), steps[i], key)
    found = [(keys, step) for keys, step in _steps(tree) if _step_name(step) == ref.strip()]
    if not found:
        names = [_step_name(s) for _, s in _steps(tree) if _step_name(s)]
        raise PathError(f"'{path}': sequence '{name}' has no step named '{ref}'"
                        f"{_hint(ref, names)}")
    if len(found) > 1:
        raise PathError(f"'{path}': sequence '{name}' has {len(found)} steps named '{ref}'; "
                        f"name one by its index (sequence.steps[i].{key})")
    keys, step = found[0]
    return _step_key(path, keys, step, key)


def _step_key(path: str, keys: tuple, step: dict, key: str) -> tuple:
    kind = _kind(step)
    if kind is None:
        raise PathError(f"'{path}': the step has no kind ({', '.join(KINDS)})")
    body = step[kind]
    if kind == "hold":
        if key != "duration":
            raise PathError(f"'{path}': a hold step has only 'duration'")
        return keys + ("hold",) if not isinstance(body, dict) else keys + ("hold", "duration")
    allowed = list(_STEP_PARAMS[kind]) + (list(SETPOINTS) if kind in ("set", "ramp") else [])
    if isinstance(body, dict) and key in body:
        return keys + (kind, key)
    if key not in allowed:
        present = list(body) if isinstance(body, dict) else []
        raise PathError(f"'{path}': a {kind} step has no '{key}'"
                        f"{_hint(key, present + allowed)}")
    if not isinstance(body, dict):
        raise PathError(f"'{path}': the {kind} step is not a mapping")
    return keys + (kind, key)


def _setpoint_keys(path: str, sp: str, tree: Any, name: str) -> tuple:
    if sp not in SETPOINTS:
        raise PathError(f"unknown setpoint '{sp}' in '{path}'{_hint(sp, SETPOINTS)}; a "
                        f"step's own value is sequence.STEP.KEY (docs/campaigns.md)")
    default = SETPOINTS[sp].default
    found = []
    for keys, step in _steps(tree):
        kind = _kind(step)
        body = step.get(kind) if kind else None
        if kind in ("set", "ramp", "shift") and isinstance(body, dict) and sp in body \
                and body[sp] != default:
            found.append((keys + (kind, sp), _step_name(step) or _label(keys)))
    if len(found) == 1:
        return found[0][0]
    if not found:
        init = tree.get("initial") if isinstance(tree, dict) else None
        if isinstance(init, dict) and sp in init:
            return ("initial", sp)
        raise PathError(f"'{path}': no step of sequence '{name}' sets {sp} (nor its "
                        f"initial:); name the step: sequence.STEP.{sp}")
    names = ", ".join(f"'{n}'" for _, n in found[:4])
    raise PathError(f"'{path}': {len(found)} steps of sequence '{name}' set {sp} ({names}"
                    f"{', ...' if len(found) > 4 else ''}); name one: "
                    f"sequence.{found[0][1]}.{sp}")


def with_values(tree: Any, changes: list[tuple[tuple, Any]]) -> Any:
    """A deep copy of ``tree`` with each (keys, value) put in."""
    out = copy.deepcopy(tree)
    for keys, value in changes:
        put(out, keys, value)
    return out
