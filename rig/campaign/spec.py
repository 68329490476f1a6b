"""A campaign file: what to vary, how, what to measure and what passes (docs/campaigns.md).

Read through plant/config.py like every other file of the project (safe YAML, line
numbers, unknown keys refused with "did you mean"); every problem is one line,
``FILE:LINE: KEY: what``, before any run::

    name: slip_robustness                  # required
    description: ...                       # optional
    sequence: ../sequences/slip_load.yaml  # or sequences: [a.yaml, b.yaml] (each point on each)
    config: ../rig.yaml                    # optional base files (default: the project's);
    gains: ../controllers.yaml             # paths relative to this file
    params: ../plant/empact.yaml
    inject: [gross_slip@6.0]               # optional, every run (NAME@SECONDS, rig faults)
    parameters:                            # dotted paths (rig/campaign/paths.py)
      plant.traction.scale: {values: [0.6, 0.8, 1.0, 1.3]}
      sequence.T_load: {min: 20, max: 200, count: 5}     # grid: count values min..max
      gains.slip.kp_rel: {min: 0.05, max: 0.4, spacing: log}
    design: grid                           # grid | random | lhs (Latin hypercube)
    points: 200                            # random, lhs: how many
    seed: 1                                # random, lhs: the design's seed
    max_points: 1000                       # refuse a design with more points
    metrics: [completed, max_nu_loaded, mean_F_s, slip_work]   # rig/campaign/metrics.py
    pass: ["completed == 1", "max_nu_loaded < 0.05"]          # every criterion must hold
    logs: failed                           # all | failed | none (rig campaign --logs)

Every value of every parameter is checked by its file's own reader (units, ranges,
cross-checks), then every point's whole configuration as a run would load it (the
sequence against the limits, the bus load, the injections).
"""
from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant.config import ConfigError, Section, load_yaml, loads_yaml
from rig.campaign import metrics as M
from rig.campaign import paths as P

__all__ = ["Campaign", "Param", "Point", "load_campaign", "DESIGNS", "MAX_POINTS",
           "LOG_POLICIES", "point_key"]

DESIGNS = ("grid", "random", "lhs")
LOG_POLICIES = ("all", "failed", "none")
MAX_POINTS = 1000            # default of max_points
_TOP = ("name", "description", "sequence", "sequences", "config", "gains", "params",
        "inject", "parameters", "design", "points", "seed", "max_points", "metrics",
        "pass", "logs")
GRID_DIGITS = 12             # significant digits of grid values (linspace noise off)
DRAW_DIGITS = 6              # significant digits of random / lhs draws (readable, typable)


@dataclass
class Param:
    path: str
    line: int
    target: P.Target
    values: list | None = None      # explicit values (any design)
    lo: float | None = None         # a range (grid with count; random, lhs)
    hi: float | None = None
    count: int | None = None
    log: bool = False

    def grid(self) -> list:
        if self.values is not None:
            return list(self.values)
        if self.count == 1:
            return [self._num(self.lo)]
        if self.log:
            f = [self.lo * (self.hi / self.lo) ** (i / (self.count - 1)) for i in range(self.count)]
        else:
            f = [self.lo + (self.hi - self.lo) * i / (self.count - 1) for i in range(self.count)]
        return list(dict.fromkeys(self._num(v, GRID_DIGITS) for v in f))

    def draw(self, u: float) -> Any:
        """The value at u in [0, 1): uniform over the range (log: over its log), or the
        value list's entry floor(u n)."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.target.integer and _whole(self.lo) and _whole(self.hi):
            return int(min(math.floor(self.lo + u * (self.hi - self.lo + 1)), self.hi))
        if self.log:
            v = self.lo * (self.hi / self.lo) ** u
        else:
            v = self.lo + (self.hi - self.lo) * u
        return min(max(self._num(v, DRAW_DIGITS), self.lo), self.hi)   # rounded inside

    def extremes(self) -> list:
        """What checks every value this parameter can take: each listed value, or the
        ends of its range (every reader's check is a bound or an ordering)."""
        return self.grid() if self.values is not None or self.count else \
            [self._num(self.lo), self._num(self.hi)]

    def _num(self, v: float, digits: int = 17) -> Any:
        if self.target.integer and _whole(self.lo) and _whole(self.hi):
            return int(round(v))
        return float(f"{v:.{digits}g}")


def _whole(v) -> bool:
    return v is not None and float(v).is_integer()


@dataclass
class Point:
    index: int
    sequence: int                # index into Campaign.sequences
    values: dict                 # path -> value
    files: dict                  # file name -> text (rig.yaml, the DBC, controllers.yaml, ...)
    inject: list                 # NAME@SECONDS
    key: str = ""
    seed: int | None = None      # sim.seed of its rig.yaml


@dataclass
class Campaign:
    path: str
    text: str
    name: str
    description: str
    base: dict                   # rig, dbc_name, dbc, gains, plant: texts; trees
    sequences: list              # [(path, text, tree, name)]
    params: list
    design: str
    n_points: int | None
    seed: int
    max_points: int
    metrics: list
    criteria: list               # [(text, line)]
    inject: list
    logs: str
    lines: dict = field(default_factory=dict)     # top-level key -> line

    # -- points -----------------------------------------------------------------------
    def design_values(self) -> list[dict]:
        """The design's points as {path: value}, in a fixed order."""
        ps = self.params
        if self.design == "grid":
            grids = [p.grid() for p in ps]
            return [dict(zip((p.path for p in ps), combo)) for combo in itertools.product(*grids)]
        if not ps:
            return [{} for _ in range(self.n_points)]
        if self.design == "random":
            import numpy as np
            u = np.random.default_rng(self.seed).random((self.n_points, len(ps)))
        else:
            from scipy.stats import qmc
            u = qmc.LatinHypercube(d=len(ps), seed=self.seed).random(self.n_points)
        return [{p.path: p.draw(float(row[j])) for j, p in enumerate(ps)} for row in u]

    def count(self) -> int:
        n = len(self.design_values()) if self.design != "grid" else math.prod(
            len(p.grid()) for p in self.params)
        return n * len(self.sequences)

    def points(self) -> list[Point]:
        out: list[Point] = []
        seen: set = set()
        for s in range(len(self.sequences)):
            for values in self.design_values():
                pt = self.point(len(out), s, values)
                if pt.key in seen:          # whole numbers drawn twice: one run
                    continue
                seen.add(pt.key)
                out.append(pt)
        return out

    def point(self, index: int, seq: int, values: dict) -> Point:
        changes: dict = {"plant": [], "gains": [], "rig": [], "sequence": []}
        inject = list(self.inject)
        tree_seq = self.sequences[seq][2]
        for p in self.params:
            v = values.get(p.path, ...)
            if v is ...:
                continue
            t = p.target
            if t.file == "inject":
                inject.append(f"{t.name}@{v!r}")
            elif t.file == "sequence":
                changes["sequence"].append((P.sequence_keys(p.path, tree_seq, seq), v))
            else:
                changes[t.file].append((t.keys, v))
        b = self.base
        files = {"rig.yaml": _text(b["rig"], b["rig_tree"], changes["rig"], b["rig_dump"]),
                 b["dbc_name"]: b["dbc"],
                 "controllers.yaml": _text(b["gains"], b["gains_tree"], changes["gains"]),
                 "plant.yaml": _text(b["plant"], b["plant_tree"], changes["plant"]),
                 "sequence.yaml": _text(self.sequences[seq][1], tree_seq, changes["sequence"])}
        pt = Point(index, seq, dict(values), files, inject)
        pt.key = point_key(files, inject, self.metrics, [c for c, _ in self.criteria])
        rig_tree = (P.with_values(b["rig_tree"], changes["rig"]) if changes["rig"]
                    else b["rig_tree"])
        seed = (rig_tree.get("sim") or {}).get("seed", 1) if isinstance(rig_tree, dict) else None
        pt.seed = seed if isinstance(seed, int) else None
        return pt

    def param_line(self, path: str) -> int:
        return next((p.line for p in self.params if p.path == path), self.lines.get("parameters"))


def _text(text: str, tree, changes: list, force: bool = False) -> str:
    """The file as read when nothing changes it, else its tree with the values, dumped."""
    if not changes and not force:
        return text
    return P.dump(P.with_values(tree, changes))


def point_key(files: dict, inject: list, metrics: list, criteria: list) -> str:
    """The point's identity: a hash of everything its row depends on (16 hex digits)."""
    blob = json.dumps({"files": files, "inject": inject, "metrics": list(metrics),
                       "pass": list(criteria)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# -- loading ---------------------------------------------------------------------------
def load_campaign(path: str | Path, check: bool = True) -> Campaign:
    """Read and check a campaign file; ConfigError (one line) on any problem. ``check``:
    also every value and every point's configuration (before any run)."""
    from controllers.gains import default_path as gains_default
    from plant.params import default_path as plant_default
    from rig.can.config import default_config_path as rig_default

    path = str(path)
    text = _read(path)
    root = Section(loads_yaml(text, path), path)
    for key in root.keys():
        if key not in _TOP:
            raise root.error(key, f"unknown key '{key}'{P._hint(str(key), _TOP)}; a campaign "
                                  f"has {', '.join(_TOP)}")
    lines = {k: root.line_of(k) for k in root.keys()}
    here = Path(path).resolve().parent
    name = root.string("name")
    if not name.strip() or any(c in name for c in "/\\\0"):
        raise root.error("name", "must be non-empty text without / or \\ (it names files)")
    description = root.string("description", default="")

    def file_key(key: str, default: Path) -> Path:
        v = root.string(key, default="")
        return (here / v) if v else default

    rig_path = file_key("config", rig_default())
    gains_path = file_key("gains", gains_default())
    plant_path = file_key("params", plant_default())
    base, objs = _base(rig_path, gains_path, plant_path)

    if root.has("sequence") == root.has("sequences"):
        raise root.error(None, "a campaign needs 'sequence: FILE' or 'sequences: [FILE, ...]'"
                         if not root.has("sequence") else "give 'sequence' or 'sequences', not both")
    if root.has("sequence"):
        seq_items = [(0, root.string("sequence"), root.line_of("sequence"))]
    else:
        seq_items = root.items("sequences")
        if not seq_items:
            raise root.error("sequences", "needs at least one sequence file")
    sequences = []
    for i, v, line in seq_items:
        if not isinstance(v, str):
            raise ConfigError("a sequence is a file path", path, line, "sequences")
        spath = here / v
        stext = _read(str(spath))
        from rig.sequence import load_sequence
        seq = load_sequence(str(spath), objs["rc"].limits, objs["params"], gains=objs["gains"])
        sequences.append((str(spath), stext, loads_yaml(stext, str(spath)), seq.name))

    from rig.faults.catalogue import parse_inject, rig_catalogue
    faults = [f.name for f in rig_catalogue(objs["rc"])]
    inject = []
    for i, v, line in root.items("inject", default_empty=True):
        try:
            parse_inject(v, faults)
        except Exception as exc:       # UserError: one line
            raise ConfigError(str(exc), path, line, f"inject[{i}]") from None
        inject.append(v.strip())

    design = root.string("design", choices=DESIGNS, default="grid")
    trees = {"plant": base["plant_tree"], "gains": base["gains_tree"], "rig": base["rig_tree"],
             "sequence": [s[2] for s in sequences], "inject": faults}
    params = _params(root, path, trees, design)

    n_points = None
    seed = 0
    if design == "grid":
        for key in ("points", "seed"):
            if root.has(key):
                raise root.error(key, f"'{key}' is for the random and lhs designs; a grid "
                                      f"has a point per combination of the values")
    else:
        if not root.has("points"):
            raise root.error(None, f"a {design} design needs 'points: N'")
        n_points = root.integer("points", min=0)
        seed = root.integer("seed", min=0, default=0)
    max_points = root.integer("max_points", min=1, default=MAX_POINTS)

    metric_names = _metrics(root, bool(inject) or any(p.target.file == "inject" for p in params))
    criteria = _criteria(root, path, metric_names)
    logs = root.string("logs", choices=LOG_POLICIES, default="failed")
    root.done()
    camp = Campaign(path, text, name.strip(), description, base, sequences, params, design,
                    n_points, seed, max_points, metric_names, criteria, inject, logs, lines)
    n = camp.count()
    where = ("design" if "design" in lines else "parameters" if "parameters" in lines
             else None)
    if n == 0:
        empty = next((p for p in params if not p.grid()), None) if design == "grid" else None
        why = (f" (parameters.{empty.path} has no value)" if empty else
               " (points: 0)" if design != "grid" else "")
        raise ConfigError(f"the design yields no point{why}", path, lines.get(where), where)
    if n > max_points:
        if design == "grid":
            sizes = " x ".join(str(len(p.grid())) for p in params) or "1"
            what = f"a grid of {sizes}" + (f" on {len(sequences)} sequences" if len(sequences) > 1
                                           else "")
        else:
            what = f"{n_points} {design} points" + (f" on {len(sequences)} sequences"
                                                     if len(sequences) > 1 else "")
        raise ConfigError(f"{what} = {n} points, more than max_points = {max_points}", path,
                          lines.get(where), where)
    if check:
        Checker(camp).check_all()
    return camp


def _read(path: str) -> str:
    load_yaml(path)                 # a missing or unreadable file: ConfigError naming it
    return Path(path).read_text(encoding="utf-8")


def _base(rig_path: Path, gains_path: Path, plant_path: Path) -> tuple[dict, dict]:
    """The base files (texts and trees) and their loaded objects."""
    from controllers.gains import load_gains
    from plant.params import load_params
    from rig.rigconfig import load_rig_config
    rc = load_rig_config(rig_path)
    gains = load_gains(gains_path)
    params = load_params(plant_path)
    rig_tree = loads_yaml(rc.text, str(rig_path))
    dbc_path = Path(rc.can.bus.dbc)
    bus = rig_tree.get("bus") if isinstance(rig_tree, dict) else None
    written = bus.get("dbc") if isinstance(bus, dict) else None
    dump = written != dbc_path.name          # the run's rig.yaml names the DBC beside it
    if dump:
        rig_tree.setdefault("bus", {})["dbc"] = dbc_path.name
    base = {"rig": rc.text, "rig_tree": rig_tree, "rig_dump": dump,
            "dbc_name": dbc_path.name, "dbc": dbc_path.read_text(encoding="utf-8"),
            "gains": gains.source_text, "gains_tree": loads_yaml(gains.source_text, str(gains_path)),
            "plant": params.source_text, "plant_tree": loads_yaml(params.source_text, str(plant_path)),
            "paths": {"rig": str(rig_path), "gains": str(gains_path), "plant": str(plant_path)}}
    return base, {"rc": rc, "gains": gains, "params": params}


def _params(root: Section, path: str, trees: dict, design: str) -> list[Param]:
    out: list[Param] = []
    if not root.has("parameters"):
        return out
    sec = root.section("parameters")
    for key in sec.keys():
        line = sec.line_of(key)
        label = f"parameters.{key}"
        try:
            target = P.resolve(key, trees)
        except P.PathError as exc:
            raise ConfigError(str(exc), path, line, label) from None
        raw = sec.raw(key)
        if isinstance(raw, list):
            raw = {"values": raw}
        if not isinstance(raw, dict):
            raise ConfigError("expected {values: [...]} or {min: A, max: B} (a grid adds "
                              "count: N)", path, line, label)
        spec = Section(raw, path, label, line)
        p = Param(key, line, target)
        if spec.has("values"):
            for k in ("min", "max", "count", "spacing"):
                if spec.has(k):
                    raise spec.error(k, f"'{k}' is for a range; give 'values' or a range")
            items = spec.items("values")
            p.values = [v for _, v, _ in items]
            for i, v, vline in items:
                if isinstance(v, (dict, list)) or v is None:
                    raise ConfigError(f"values[{i}] must be a number, true/false or text",
                                      path, vline, label)
            if len({json.dumps(v) for v in p.values}) != len(p.values):
                raise spec.error("values", "lists a value twice")
        else:
            if not (spec.has("min") and spec.has("max")):
                raise spec.error(None, "needs 'values: [...]' or 'min' and 'max'")
            p.lo = spec.number("min")
            p.hi = spec.number("max")
            if p.hi < p.lo:
                raise spec.error("max", f"must be >= min ({p.lo:g})")
            p.log = spec.string("spacing", choices=("linear", "log"), default="linear") == "log"
            if p.log and p.lo <= 0:
                raise spec.error("spacing", "log spacing needs min > 0")
            if design == "grid":
                if not spec.has("count"):
                    raise spec.error(None, "a grid needs 'count: N' (values from min to max)")
                p.count = spec.integer("count", min=0)
                if p.count >= 2 and p.hi == p.lo:
                    raise spec.error("count", f"{p.count} values of a range of width 0")
            elif spec.has("count"):
                raise spec.error("count", f"'count' is for a grid; a {design} design draws "
                                          f"'points' values over the range")
            if target.file == "inject" and p.lo < 0:
                raise spec.error("min", "an injection time must be >= 0 s")
        spec.done()
        out.append(p)
    sec.done()
    return out


def _metrics(root: Section, injected: bool) -> list[str]:
    if not root.has("metrics"):
        names = list(M.DEFAULT) + (["detection_ms"] if injected else [])
        return names
    names = []
    for i, v, line in root.items("metrics"):
        if v not in M.METRICS:
            raise ConfigError(f"unknown metric {v!r}{P._hint(str(v), M.METRICS)}; known: "
                              f"{', '.join(M.METRICS)}", root.file, line, f"metrics[{i}]")
        if v in names:
            raise ConfigError(f"metric {v!r} listed twice", root.file, line, f"metrics[{i}]")
        names.append(v)
    return names


def _criteria(root: Section, path: str, names: list) -> list[tuple[str, int]]:
    """The pass criteria, compiled once here for their errors; a metric a criterion
    reads joins ``names`` when it is not listed."""
    from rig.sequence.conditions import compile_condition
    numeric = [n for n, m in M.METRICS.items() if m.numeric]
    out = []
    for i, v, line in root.items("pass", default_empty=True):
        key = f"pass[{i}]"
        try:
            cond = compile_condition(v, path, line, key, names=numeric)
        except ConfigError as exc:
            text = [n for n, m in M.METRICS.items() if not m.numeric]
            bad = next((n for n in text if isinstance(v, str) and n in v.split()), None)
            if bad:
                raise ConfigError(f"metric '{bad}' is text and cannot be compared in '{v}'",
                                  path, line, key) from None
            raise
        for n in cond.names:
            if n not in names:
                names.append(n)
        out.append((v, line))
    return out


# -- checking the values and the points ---------------------------------------------------
class Checker:
    """Loads each point's configuration as a run would (rig.session.Session's loaders and
    checks), each distinct file once; the first problem is a ConfigError naming the
    campaign file's line and the parameter."""

    def __init__(self, camp: Campaign):
        self.camp = camp
        self._tmp = tempfile.TemporaryDirectory(prefix="rig-campaign-check-")
        self._rig: dict = {}
        self._plant: dict = {}
        self._gains: dict = {}
        self._seq: dict = {}
        self._inject: dict = {}

    def check_all(self) -> int:
        camp = self.camp
        try:
            for p in camp.params:               # each value alone: the parameter's bounds
                for v in p.extremes():
                    for s in range(len(camp.sequences)):
                        self.check(camp.point(0, s, {p.path: v}), p.path)
            points = camp.points()
            for pt in points:                   # and every point as a whole
                self.check(pt, None)
            return len(points)
        finally:
            self._tmp.cleanup()

    def check(self, pt: Point, alone: str | None) -> None:
        try:
            self._load(pt)
        except ConfigError as exc:
            param = next((p for p in self.camp.params if p.path == alone), None)
            if param is not None and param.target.base is None and "unknown key" in exc.message:
                # a key the file leaves out, and its reader does not take either
                raise ConfigError(f"unknown parameter path '{alone}'{self._near(param)}",
                                  self.camp.path, param.line, f"parameters.{alone}") from None
            err = self._error(pt, alone, exc.file, f"{exc.key}: {exc.message}"
                              if exc.key else exc.message)
            if param is not None and param.target.base is None:
                err.message += self._near(param)     # a key the file leaves out
            raise err from None
        except Exception as exc:        # UserError (bus load, injection): one line
            from rig.errors import UserError
            if not isinstance(exc, UserError):
                raise
            raise self._error(pt, alone, None, str(exc)) from None

    def _near(self, param: Param) -> str:
        """' (did you mean ...?)' with the nearest path of the parameter's file, or ''."""
        t = param.target
        leaves = P._leaves(self.camp.base[f"{t.file}_tree"], t.file, t.file == "plant")
        if t.file == "rig":
            leaves += [x[len("rig."):] for x in leaves]
        parent, _, last = param.path.rpartition(".")
        names = {x.rpartition(".")[2]: x for x in leaves if x.rpartition(".")[0] == parent}
        # in the same section: a key that begins with it (kp -> kp_rel), or a close one;
        # then the same key in another section (sim.noise.seed -> sim.seed); then any
        near = [n for n in names if n.startswith(last)] or \
            difflib.get_close_matches(last, list(names), n=1, cutoff=0.6)
        if near:
            return f" (did you mean '{names[near[0]]}'?)"
        same = [x for x in leaves if x.rpartition(".")[2] == last]
        return P._hint(param.path, same) or P._hint(param.path, leaves)

    def _error(self, pt: Point, alone: str | None, file: str | None, what: str) -> ConfigError:
        camp = self.camp
        role = Path(file).name if file else ""
        kind = {"rig.yaml": "rig", "plant.yaml": "plant", "controllers.yaml": "gains",
                "sequence.yaml": "sequence"}.get(role)
        path = alone
        if path is None:           # a combination: the first parameter of that file
            path = next((p.path for p in camp.params if p.target.file == kind
                         and p.path in pt.values), None) or next(iter(pt.values), None)
        where = {"rig": "the rig configuration", "plant": "the plant parameters",
                 "gains": "the gains", "sequence": f"sequence '{camp.sequences[pt.sequence][3]}'"
                 }.get(kind, "the run")
        if path is None:
            return ConfigError(f"{where}: {what}", camp.path, camp.lines.get("name"), None)
        value = pt.values.get(path)
        at = (f"{value!r}" if alone else
              "point " + ", ".join(f"{k} = {v!r}" for k, v in pt.values.items()))
        return ConfigError(f"{at}: {where}: {what}", camp.path, camp.param_line(path),
                           f"parameters.{path}")

    def _load(self, pt: Point) -> None:
        from controllers.gains import Gains
        from plant.params import load_params
        from rig.runfiles import check_run_files
        f = pt.files
        rc = self._rig_config(f["rig.yaml"], self.camp.base["dbc_name"], self.camp.base["dbc"])
        params = _cached(self._plant, f["plant.yaml"],
                         lambda t: load_params(self._file("plant.yaml"), text=t))
        gains = _cached(self._gains, f["controllers.yaml"],
                        lambda t: Gains.from_text(t, str(self._file("controllers.yaml"))))
        key = (f["sequence.yaml"], f["rig.yaml"], f["plant.yaml"], f["controllers.yaml"])
        if key not in self._seq:
            check_run_files(rc, params, gains, self._file("sequence.yaml"),
                            text=f["sequence.yaml"])
            self._seq[key] = True
        ikey = (f["rig.yaml"], tuple(pt.inject))
        if pt.inject and ikey not in self._inject:
            from rig.faults.injector import injector_for
            injector_for(rc, pt.inject)
            self._inject[ikey] = True

    def _file(self, name: str) -> Path:
        return Path(self._tmp.name) / name

    def _rig_config(self, text: str, dbc_name: str, dbc: str):
        if text not in self._rig:
            from rig.rigconfig import load_rig_config
            d = Path(self._tmp.name) / f"rig-{len(self._rig)}"
            d.mkdir()
            (d / dbc_name).write_text(dbc, encoding="utf-8")
            (d / "rig.yaml").write_text(text, encoding="utf-8")
            self._rig[text] = load_rig_config(d / "rig.yaml")
        return self._rig[text]


def _cached(cache: dict, text: str, load) -> Any:
    if text not in cache:
        cache[text] = load(text)
    return cache[text]
