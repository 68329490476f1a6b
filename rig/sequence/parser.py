"""Read a sequence file (YAML through plant/config.py) into a checked, flat Sequence.

Why so strict: a sequence drives a machine with 267 N m motors. Every key is known or
refused, every condition compiles, every setpoint state the sequence passes through is
checked against configs/rig.yaml limits (rig/sequence/bounds.py), all before the rig
sends a frame. Messages read ``FILE:LINE: steps[3] 'shift up': what is wrong`` (step
indices count from 0, as the list in the file).

The file format is described in docs/sequences.md.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from plant.config import ConfigError, Section, close_match, config_path, did_you_mean, loads_yaml
from rig.sequence.bounds import Bounds
from rig.sequence.conditions import arrived, compile_condition
from rig.sequence.model import KINDS, AbortRule, Sequence, Step
from rig.sequence.profile import TIME, Series, read_csv
from rig.sequence.setpoints import SETPOINTS, SIGNALS, defaults

__all__ = ["load_sequence", "parse_sequence", "MAX_STEPS", "MAX_TIME",
           "SHIFT_TOLERANCE", "shift_timeout"]

MAX_STEPS = 100_000        # steps after unrolling `repeat`
MAX_TIME = 7 * 24 * 3600.0  # s, longest duration or timeout of one step
SHIFT_TOLERANCE = 0.01     # |r_g - target| at which a shift counts as arrived [-]


def shift_timeout(expected: float) -> float:
    """Default timeout of a shift [s]: the kinematic time with 50 % margin plus 5 s."""
    return 1.5 * expected + 5.0


_TOP = ("name", "description", "initial", "abort", "steps")
# parameters each kind takes besides setpoints (for the "belongs inside" hint)
_PARAMS = {"set": (), "ramp": ("rate", "duration", "round"), "hold": ("duration",),
           "wait": ("until", "timeout", "on_timeout"),
           "shift": ("r_g", "rate", "tolerance", "timeout", "on_timeout"),
           "steady": ("until", "for", "timeout", "on_timeout"),
           "record": ("name", "duration"),
           "profile": ("file", "columns", "scale"),
           "drive_cycle": ("cycle", "vehicle", "strategy", "grade", "shift_rate", "dt"),
           "repeat": ("count", "steps")}
RECORD_NAME_MAX = 200      # characters of a measurement window's name


def load_sequence(path: str | Path, limits, params=None, text: str | None = None,
                  gains=None) -> Sequence:
    """Load, check and flatten the sequence at ``path``.

    ``limits``: rig.safety.limits.Limits of the rig (configs/rig.yaml ``limits:``);
    ``params``: plant.params.PlantParams (default configs/plant/empact.yaml) for the
    driveline ratio, the clamping gain and the shift kinematics; ``gains``:
    controllers.gains.Gains (default configs/controllers.yaml) for the rates the
    controllers follow. ``text`` replaces the file content (a log replayed with its
    embedded sequence). Raises ConfigError.
    """
    path = str(path)
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError("file not found" + _nearest_sequence(Path(path)), path) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"cannot read: {exc}", path) from None
    return parse_sequence(text, path, limits, params, gains)


def _nearest_sequence(path: Path) -> str:
    """" (did you mean 'FILE'?)" for the sequence file closest to a missing one's name:
    beside it, else among the configuration's sequences (``rig run smoke.yaml``)."""
    files: dict[str, Path] = {}
    for folder in (path.parent, config_path("sequences")):
        if folder.is_dir():
            for f in sorted(folder.glob("*.yaml")):
                files.setdefault(f.stem, f)
    near = close_match(path.stem, list(files))
    if near is None:
        return ""
    found = files[near]
    try:
        found = found.resolve().relative_to(Path.cwd())
    except ValueError:
        pass
    return f" (did you mean '{found}'?)"


def parse_sequence(text: str, file: str, limits, params=None, gains=None) -> Sequence:
    if params is None:
        from plant.params import load_params
        params = load_params()
    if gains is None:
        from controllers.gains import load_gains
        gains = load_gains()
    from plant.kinematics import Kinematics
    return _Reader(file, Bounds.for_plant(limits, params, gains), Kinematics(params)).read(text)


@contextmanager
def _within(label: str):
    """Re-key a ConfigError from a Section read inside a step to the step's label."""
    try:
        yield
    except ConfigError as e:
        hint = _number_hint(e.message)
        if e.key is None or e.key == label or e.key.startswith(label):
            if not hint:
                raise
            raise ConfigError(e.message + hint, e.file, e.line, e.key) from None
        msg = e.message if e.key in e.message else f"{e.key}: {e.message}"
        raise ConfigError(msg + hint, e.file, e.line, label) from None


def _number_hint(message: str) -> str:
    """YAML 1.1 reads 2e-3 as text: say so where a number was expected."""
    if "expected a number" not in message or "got text '" not in message:
        return ""
    text = message.split("got text '", 1)[1].rstrip("'")
    try:
        value = float(text)
    except ValueError:
        return ""
    if "e" not in text.lower() or not math.isfinite(value):
        return ""       # quoted ('1'), or no finite number anyway (1e400)
    return f" (YAML reads {text} as text: write it with a dot, e.g. {float(text)!r})"


_hint = did_you_mean


class _Spec:
    """A step as written (before `repeat` is unrolled)."""

    def __init__(self, kind: str, name: str, label: str, line: int):
        self.kind, self.name, self.label, self.line = kind, name, label, line
        self.targets: dict[str, tuple[Any, int]] = {}   # setpoint -> (value, line)
        self.rate: float | None = None
        self.duration: float | None = None
        self.rounded = 0.0                   # ramp: its corners rounded over [s]
        self.until = None
        self.timeout: float | None = None
        self.on_timeout = "abort"
        self.tolerance = SHIFT_TOLERANCE
        self.count = 0
        self.children: list[_Spec] = []
        self.steady: tuple = ()          # steady: ((signal, tolerance), ...)
        self.record = ""                 # record: window name
        self.series: Series | None = None  # profile / drive_cycle: the samples
        self.before: dict = {}           # drive_cycle: setpoints set before its profile
        self.drive = None                # drive_cycle: rig.procedures.drive.DriveCycle


class _Reader:
    def __init__(self, file: str, bounds: Bounds, kin):
        self.file, self.bounds, self.kin = file, bounds, kin
        self.written = 0        # steps read as written: YAML aliases can repeat a subtree
        self.records: dict[str, str] = {}   # window name -> the step that records it

    def err(self, line: int | None, label: str | None, msg: str) -> ConfigError:
        return ConfigError(msg, self.file, line, label)

    # -- top level ----------------------------------------------------------------------
    def read(self, text: str) -> Sequence:
        root = Section(loads_yaml(text, self.file), self.file)
        for key in root.keys():
            if key not in _TOP:
                raise self.err(root.line_of(key), None, f"unknown key '{key}'{_hint(key, _TOP)}; "
                                                        f"a sequence has {', '.join(_TOP)}")
        name = root.string("name")
        if not name.strip():
            raise root.error("name", "must not be empty")
        description = root.string("description", default="")
        state = defaults()
        init = root.section("initial", default_empty=True)
        given = self.setpoint_map(init, "initial", "initial")
        state.update({k: v for k, (v, _) in given.items()})
        self.check_state(state, {k: l for k, (_, l) in given.items()}, "initial", init.line)
        aborts = tuple(self.abort_rule(i, v, line) for i, v, line in
                       root.items("abort", default_empty=True))
        items = root.items("steps")
        if not items:
            raise root.error("steps", "a sequence needs at least one step")
        specs = [self.step(v, line, f"steps[{i}]") for i, v, line in items]
        root.done()
        steps: list[Step] = []
        start = dict(state)
        self.expand(specs, state, steps, "")
        return Sequence(name, description, self.file, start, aborts, tuple(steps), text)

    def abort_rule(self, i: int, value: Any, line: int) -> AbortRule:
        label = f"abort[{i}]"
        sec = Section(value, self.file, label, line) if isinstance(value, dict) else None
        if sec is None:
            raise self.err(line, label, "an abort rule is {when: CONDITION, reason: TEXT}")
        with _within(label):
            when = sec.raw("when")
            reason = sec.string("reason")
            sec.done()
        cond = compile_condition(when, self.file, sec.line_of("when"), label)
        if not reason.strip():
            raise self.err(sec.line_of("reason"), label, "reason must not be empty")
        return AbortRule(cond, reason.strip(), line)

    # -- one step as written --------------------------------------------------------------
    def step(self, value: Any, line: int, path: str) -> _Spec:
        # every step written runs at least once (count >= 1), so more than MAX_STEPS of
        # them is refused here, before a tree of aliased repeats takes minutes to read
        self.written += 1
        if self.written > MAX_STEPS:
            raise self.err(line, path, f"more than {MAX_STEPS} steps (YAML aliases included)")
        if not isinstance(value, dict):
            raise self.err(line, path, "a step is a mapping: a name and one of "
                                       f"{', '.join(KINDS)}")
        sec = Section(value, self.file, "", line)
        name = None
        if sec.has("name"):
            name = sec.raw("name")
            if not isinstance(name, str) or not name.strip():
                raise self.err(sec.line_of("name"), path, "name must be non-empty text")
            name = name.strip()
        label = f"{path} '{name}'" if name else path
        kinds = [k for k in sec.keys() if k in KINDS]
        others = [k for k in sec.keys() if k not in KINDS and k != "name"]
        if len(kinds) > 1:
            raise self.err(sec.line_of(kinds[1]), label,
                           f"a step has one kind, got both '{kinds[0]}' and '{kinds[1]}'")
        if not kinds:
            if others:
                raise self.err(sec.line_of(others[0]), label,
                               f"unknown step kind '{others[0]}'{_hint(others[0], KINDS)}; "
                               f"kinds: {', '.join(KINDS)}")
            raise self.err(line, label, f"a step needs one of {', '.join(KINDS)}")
        kind = kinds[0]
        if others:
            extra = others[0]
            where = (f"; '{extra}' belongs inside '{kind}: {{...}}'"
                     if extra in _PARAMS[kind] or extra in SETPOINTS else "")
            raise self.err(sec.line_of(extra), label,
                           f"unknown key '{extra}' (a step has 'name' and one kind){where}")
        spec = _Spec(kind, name or "", label, line)
        body_line = sec.line_of(kind)
        body = sec.raw(kind)
        getattr(self, "read_" + kind)(spec, body, body_line)
        if not spec.name:
            spec.name = self.auto_name(spec)
        return spec

    def auto_name(self, spec: _Spec) -> str:
        if spec.kind in ("set", "ramp"):
            return f"{spec.kind} {', '.join(spec.targets)}"
        if spec.kind == "shift":
            return f"shift to {spec.targets['r_g'][0]:g}"
        if spec.kind == "record":
            return f"record {spec.record}"
        return spec.kind.replace("_", " ")

    def body(self, spec: _Spec, body: Any, line: int, form: str) -> Section:
        if not isinstance(body, dict):
            raise self.err(line, spec.label, f"{spec.kind} needs a mapping: {form}")
        return Section(body, self.file, spec.kind, line)

    def setpoint_map(self, sec: Section, label: str, what: str,
                     params: tuple = ()) -> dict[str, tuple[Any, int]]:
        """Read the setpoint keys of ``sec`` (others must be in ``params``)."""
        out: dict[str, tuple[Any, int]] = {}
        for key in sec.keys():
            if key in params:
                continue
            if key not in SETPOINTS:
                known = list(SETPOINTS) + list(params)
                raise self.err(sec.line_of(key), label,
                               f"unknown setpoint '{key}' in {what}{_hint(key, known)}; "
                               f"setpoints: {', '.join(SETPOINTS)}"
                               + (f"; {what} also takes {', '.join(params)}" if params else ""))
            row = SETPOINTS[key]
            with _within(label):
                if row.numeric:
                    value = sec.number(key, unit=row.unit)
                else:
                    value = sec.string(key, choices=row.choices)
            out[key] = (value, sec.line_of(key))
        return out

    def read_set(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{SETPOINT: VALUE, ...}")
        spec.targets = self.setpoint_map(sec, spec.label, "set")
        if not spec.targets:
            raise self.err(line, spec.label, "set needs at least one setpoint")

    def read_ramp(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{SETPOINT: TARGET, rate: PER_S} or "
                                          "{SETPOINT: TARGET, ..., duration: S}")
        spec.targets = self.setpoint_map(sec, spec.label, "ramp", _PARAMS["ramp"])
        if not spec.targets:
            raise self.err(line, spec.label, "ramp needs a setpoint and its target")
        for key, (_, kline) in spec.targets.items():
            row = SETPOINTS[key]
            if not row.rampable:
                how = "use 'shift: {r_g: ..., rate: ...}'" if key in ("r_g", "shift_rate") else "use 'set'"
                raise self.err(kline, spec.label, f"{key} cannot be ramped; {how}")
        has_rate, has_dur = sec.has("rate"), sec.has("duration")
        if has_rate == has_dur:
            raise self.err(line, spec.label, "ramp needs 'rate' or 'duration'" if not has_rate
                           else "ramp takes 'rate' or 'duration', not both")
        with _within(spec.label):
            if has_dur:
                spec.duration = sec.number("duration", unit="s", min=0, max=MAX_TIME)
            else:
                if len(spec.targets) > 1:
                    raise self.err(sec.line_of("rate"), spec.label,
                                   "a ramp by 'rate' takes one setpoint (units differ); "
                                   "use 'duration' to ramp several together")
                row = SETPOINTS[next(iter(spec.targets))]
                spec.rate = sec.number("rate", unit=row.rate_unit, positive=True)
            spec.rounded = sec.number("round", unit="s", min=0, max=MAX_TIME, default=0.0)
            sec.done()

    def read_hold(self, spec: _Spec, body: Any, line: int) -> None:
        if isinstance(body, (dict, list, bool)) or body is None:
            body = self.body(spec, body, line, "SECONDS or {duration: SECONDS}")
        else:   # a scalar is the duration (text such as 1e3 gets the number hint)
            body = Section({"duration": body}, self.file, "hold", line)
        with _within(spec.label):
            spec.duration = body.number("duration", unit="s", min=0, max=MAX_TIME)
            body.done()

    def read_timeout(self, spec: _Spec, sec: Section, required: bool) -> None:
        with _within(spec.label):
            if required or sec.has("timeout"):
                if not sec.has("timeout"):
                    raise self.err(sec.line, spec.label, f"{spec.kind} needs a 'timeout' [s]")
                spec.timeout = sec.number("timeout", unit="s", positive=True, max=MAX_TIME)
            spec.on_timeout = sec.string("on_timeout", choices=("abort", "continue"),
                                         default="abort")

    def read_wait(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{until: CONDITION, timeout: S, on_timeout: abort|continue}")
        self.only(spec, sec, _PARAMS["wait"])         # a misspelt key first, by its name
        if not sec.has("until"):
            raise self.err(line, spec.label, "wait needs 'until: CONDITION'")
        spec.until = compile_condition(sec.raw("until"), self.file, sec.line_of("until"), spec.label)
        self.read_timeout(spec, sec, required=True)
        with _within(spec.label):
            sec.done()

    def read_shift(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{r_g: TARGET, rate: M_PER_S}")
        self.only(spec, sec, _PARAMS["shift"])
        if not sec.has("r_g"):
            raise self.err(line, spec.label, "shift needs 'r_g: TARGET'")
        with _within(spec.label):
            spec.targets["r_g"] = (sec.number("r_g", unit="-"), sec.line_of("r_g"))
            if sec.has("rate"):
                spec.rate = sec.number("rate", unit="m/s", positive=True)
                spec.targets["shift_rate"] = (spec.rate, sec.line_of("rate"))
            spec.tolerance = sec.number("tolerance", unit="-", positive=True, max=0.5,
                                        default=SHIFT_TOLERANCE)
        self.read_timeout(spec, sec, required=False)
        with _within(spec.label):
            sec.done()

    def only(self, spec: _Spec, sec: Section, allowed: tuple, required: tuple = ()) -> None:
        """Unknown keys of a step's body refused with the closest known one; required
        ones named."""
        for key in sec.keys():
            if key not in allowed:
                raise self.err(sec.line_of(key), spec.label,
                               f"unknown key '{key}' in {spec.kind}{_hint(key, allowed)}; "
                               f"{spec.kind} takes {', '.join(allowed)}")
        for key in required:
            if not sec.has(key):
                raise self.err(sec.line, spec.label, f"{spec.kind} needs '{key}'")

    def read_steady(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{until: {SIGNAL: SPREAD, ...}, for: S, timeout: S}")
        self.only(spec, sec, _PARAMS["steady"], ("until", "for", "timeout"))
        until = sec.raw("until")
        uline = sec.line_of("until")
        if not isinstance(until, dict) or not until:
            raise self.err(uline, spec.label, "steady.until is a mapping {SIGNAL: SPREAD, ...}: "
                                              "the largest max - min of each signal over the "
                                              "window, e.g. {omega_p: 1.0, T_in: 2.0}")
        u = Section(until, self.file, "steady.until", uline)
        out = []
        for key in u.keys():
            if key not in SIGNALS:
                raise self.err(u.line_of(key), spec.label,
                               f"unknown signal '{key}' in steady.until{_hint(key, SIGNALS)}; "
                               f"signals: {', '.join(sorted(SIGNALS))}")
            with _within(spec.label):
                out.append((key, u.number(key, positive=True)))
        spec.steady = tuple(out)
        with _within(spec.label):
            spec.duration = sec.number("for", unit="s", positive=True, max=MAX_TIME)
        self.read_timeout(spec, sec, required=True)
        if spec.timeout < spec.duration:
            raise self.err(sec.line_of("timeout"), spec.label,
                           f"timeout {spec.timeout:g} s is shorter than the window 'for: "
                           f"{spec.duration:g}' (the rig could never be found steady)")
        with _within(spec.label):
            sec.done()

    def read_record(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{name: WINDOW, duration: S}")
        self.only(spec, sec, _PARAMS["record"], ("name", "duration"))
        name = sec.raw("name")
        if not isinstance(name, str) or not name.strip():
            raise self.err(sec.line_of("name"), spec.label, "record.name must be non-empty text")
        if len(name) > RECORD_NAME_MAX or any(c < " " for c in name):
            raise self.err(sec.line_of("name"), spec.label, f"record.name is one line of at most "
                                                            f"{RECORD_NAME_MAX} characters")
        spec.record = name.strip()
        with _within(spec.label):
            spec.duration = sec.number("duration", unit="s", positive=True, max=MAX_TIME)
            sec.done()

    def path_of(self, name: str) -> Path:
        """A file a step names: relative to the sequence file's folder."""
        p = Path(name)
        return p if p.is_absolute() else Path(self.file).parent / p

    def read_profile(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{file: CSV, columns: {t: COLUMN, SETPOINT: COLUMN, "
                                          "...}, scale: {SETPOINT: FACTOR}}")
        self.only(spec, sec, _PARAMS["profile"], ("file", "columns"))
        with _within(spec.label):
            file = sec.string("file")
        columns, scale = self.columns(spec, sec, "profile", allowed=None)
        spec.series = read_csv(self.path_of(file), columns, scale,
                               f" (profile of {spec.label} in {self.file})")

    def columns(self, spec: _Spec, sec: Section, what: str, allowed) -> tuple[dict, dict]:
        """``columns:`` and ``scale:`` of a profile (or a cycle file): setpoints a profile
        may carry (``allowed``: their names, None for every one a profile may ramp)."""
        cl = sec.line_of("columns")
        cols = sec.raw("columns")
        if not isinstance(cols, dict) or not cols:
            raise self.err(cl, spec.label, f"{what}.columns is a mapping {{t: COLUMN, "
                                           "SETPOINT: COLUMN, ...}")
        c = Section(cols, self.file, f"{what}.columns", cl)
        known = (TIME,) + (tuple(allowed) if allowed is not None else tuple(
            k for k, row in SETPOINTS.items() if row.numeric and (row.rampable or k == "r_g")))
        out = {}
        for key in c.keys():
            if key not in known:
                extra = ""
                if key in SETPOINTS:
                    extra = f" ('{key}' is not set by a profile)"
                raise self.err(c.line_of(key), spec.label,
                               f"unknown key '{key}' in {what}.columns{_hint(key, known)}{extra}; "
                               f"columns: {', '.join(known)}")
            with _within(spec.label):
                out[key] = c.string(key)
        if TIME not in out:
            raise self.err(cl, spec.label, f"{what}.columns needs '{TIME}: COLUMN' (the time "
                                           "column, in s)")
        if len(out) < 2:
            raise self.err(cl, spec.label, f"{what}.columns names no setpoint besides '{TIME}'")
        scale = {}
        if sec.has("scale"):
            sl = sec.line_of("scale")
            raw = sec.raw("scale")
            if not isinstance(raw, dict):
                raise self.err(sl, spec.label, f"{what}.scale is a mapping {{SETPOINT: FACTOR}}")
            sc = Section(raw, self.file, f"{what}.scale", sl)
            for key in sc.keys():
                if key not in out:
                    raise self.err(sc.line_of(key), spec.label,
                                   f"{what}.scale.{key}: not a column of {what}.columns"
                                   f"{_hint(key, out)}")
                with _within(spec.label):
                    f = sc.number(key)
                if f == 0:
                    raise self.err(sc.line_of(key), spec.label, f"{what}.scale.{key} must not "
                                                                "be 0")
                scale[key] = f
        return out, scale

    def read_drive_cycle(self, spec: _Spec, body: Any, line: int) -> None:
        from rig.procedures.drive import read_drive_cycle
        sec = self.body(spec, body, line, "{cycle: NEDC | {file: CSV, columns: {...}}, "
                                          "vehicle: NAME, strategy: NAME}")
        self.only(spec, sec, _PARAMS["drive_cycle"], ("cycle", "vehicle", "strategy"))
        read_drive_cycle(self, spec, sec)

    def read_repeat(self, spec: _Spec, body: Any, line: int) -> None:
        sec = self.body(spec, body, line, "{count: N, steps: [...]}")
        self.only(spec, sec, _PARAMS["repeat"], ("count", "steps"))
        with _within(spec.label):
            spec.count = sec.integer("count", min=1, max=MAX_STEPS)
            items = sec.items("steps")
            sec.done()
        if not items:
            raise self.err(sec.line_of("steps"), spec.label, "repeat needs at least one step")
        base = spec.label.split(" '")[0]
        spec.children = [self.step(v, l, f"{base}.repeat.steps[{i}]") for i, v, l in items]

    # -- unrolling and the static trace ---------------------------------------------------
    def expand(self, specs: list[_Spec], state: dict, out: list[Step], prefix: str) -> None:
        for spec in specs:
            if spec.kind == "repeat":
                for k in range(1, spec.count + 1):
                    self.expand(spec.children, state, out, f"{prefix}{spec.name} {k}/{spec.count}: ")
                continue
            if len(out) >= MAX_STEPS:
                raise self.err(spec.line, spec.label, f"more than {MAX_STEPS} steps after "
                                                      "unrolling repeat")
            if spec.kind == "drive_cycle":
                out.append(self.flat(spec, state, len(out), f"{prefix}{spec.name}: vehicle",
                                     kind="set"))
            out.append(self.flat(spec, state, len(out), prefix + spec.name))

    def flat(self, spec: _Spec, state: dict, index: int, name: str,
             kind: str | None = None) -> Step:
        start = dict(state)
        kind = kind or spec.kind
        if spec.kind == "drive_cycle" and kind == "set":
            targets = {k: v for k, (v, _) in spec.before.items()}
            lines = {k: l for k, (_, l) in spec.before.items()}
        else:
            targets = {k: v for k, (v, _) in spec.targets.items()}
            lines = {k: l for k, (_, l) in spec.targets.items()}
        kw: dict = {}
        if kind in ("profile", "drive_cycle"):
            kind = "profile"
            if spec.kind == "drive_cycle":
                from rig.procedures.drive import schedule
                spec.series = schedule(spec.drive, start, self.kin)
            series = spec.series
            targets = series.row(len(series.times) - 1)
            kw.update(duration=series.duration, series=series)
            self.check_profile(spec, start, series, name)
        elif kind == "steady":
            kw.update(duration=spec.duration, timeout=spec.timeout, on_timeout=spec.on_timeout,
                      steady=spec.steady)
        elif kind == "record":
            window = (name[:-len(spec.name)] if name.endswith(spec.name) else "") + spec.record
            if window in self.records:
                raise self.err(spec.line, spec.label, f"record name '{window}' is used twice "
                                                      f"(first by {self.records[window]}): a "
                                                      "window must be told apart")
            self.records[window] = spec.label
            kw.update(duration=spec.duration, record=window)
        elif kind == "ramp":
            if spec.duration is not None:
                kw["duration"] = spec.duration
            else:          # at its rate between the rounded corners, which add their time
                (key, target), = targets.items()
                linear = abs(float(target) - float(start[key])) / spec.rate
                kw["duration"] = linear + spec.rounded if linear > 0 else 0.0
                self.check_time(spec, kw["duration"], f"ramp of {key} at rate {spec.rate:g}",
                                lines[key])
            kw["rounded"] = min(spec.rounded, 0.5 * kw["duration"])   # at most half
            self.check_rate(spec, start, targets, lines, kw["duration"])
        elif spec.kind == "hold":
            kw["duration"] = spec.duration
        elif spec.kind == "wait":
            kw.update(until=spec.until, timeout=spec.timeout, on_timeout=spec.on_timeout)
        elif spec.kind == "shift":
            targets.setdefault("shift_rate", start["shift_rate"])
            expected = self.shift_time(spec, start["r_g"], targets)
            if spec.timeout is None:
                self.check_time(spec, shift_timeout(expected), f"a shift at shift_rate "
                                f"{targets['shift_rate']:g} m/s (about {expected:.3g} s), "
                                "by its default timeout,", lines.get("shift_rate", spec.line))
            kw.update(duration=expected, until=arrived(targets["r_g"], spec.tolerance),
                      tolerance=spec.tolerance,
                      timeout=spec.timeout if spec.timeout is not None else shift_timeout(expected),
                      on_timeout=spec.on_timeout)
        step = Step(index, name, kind, spec.label, spec.line, start, targets, **kw)
        state.update(targets)
        self.check_step(spec, step, lines)
        return step

    def check_time(self, spec: _Spec, seconds: float, what: str, line: int) -> None:
        """A duration that follows from a rate is bounded as a written one is."""
        if seconds > MAX_TIME:
            raise self.err(line, spec.label, f"{what} takes {seconds:.3g} s, more than "
                                             f"{MAX_TIME:g} s for one step")

    def check_rate(self, spec: _Spec, start: dict, targets: dict, lines: dict,
                   duration: float) -> None:
        """No ramp faster than the controllers follow its setpoint (bounds.rate_problem)."""
        for key, target in targets.items():
            delta = abs(float(target) - float(start[key]))
            linear = duration - min(spec.rounded, 0.5 * duration)    # at the peak rate
            rate = spec.rate if spec.rate is not None else (
                delta / linear if linear > 0 else float("inf"))
            problem = self.bounds.rate_problem(key, float(start[key]), float(target), rate)
            if problem:
                raise self.err(lines[key], spec.label, problem)

    def shift_time(self, spec: _Spec, r_from: float, targets: dict) -> float:
        """|x_p(target) - x_p(start)| / shift_rate [s] (plant kinematics, eqs 11-12)."""
        rate = targets["shift_rate"]
        lim = self.bounds.limits
        for r in (r_from, targets["r_g"]):
            if not lim.r_g_min <= r <= lim.r_g_max:
                return 0.0      # the limit check names it
        if not rate > 0:
            return 0.0
        x_from = self.kin.sheaves_for_ratio(r_from)[0]
        x_to = self.kin.sheaves_for_ratio(targets["r_g"])[0]
        return abs(x_to - x_from) / rate

    def check_profile(self, spec: _Spec, start: dict, series: Series, name: str) -> None:
        """Every sample of a profile (and, where it moves several setpoints, the middle of
        every segment) against the limits; every segment no faster than the controllers
        follow (bounds.rate_limit) and r_g no faster than shift_rate moves the sheaves.
        A problem names the sample's file and line."""
        cols = series.columns
        n = len(series.times)
        where = f" (profile of {spec.label} in {self.file})"
        if name != spec.name and " " in name:
            where = f" (profile of {spec.label} '{name}' in {self.file})"

        def fail(i: int, text: str):
            file, line = series.where(i)
            if file == self.file or not file:
                return self.err(line if line is not None else spec.line, spec.label,
                                f"{text} at t = {series.times[i]:g} s of the profile")
            return ConfigError(text + where, file, line)

        state = dict(start)
        several = len(cols) > 1
        prev = None
        for i in range(n):
            row = {k: v[i] for k, v in cols.items()}
            if several and prev is not None:
                mid = dict(state)
                mid.update({k: 0.5 * (prev[k] + row[k]) for k in cols})
                problems = self.bounds.problems(mid)
                if problems:
                    raise fail(i, problems[0].text + " (between this sample and the one before)")
            state.update(row)
            problems = self.bounds.problems(state)
            if problems:
                raise fail(i, problems[0].text)
            prev = row
        times = series.times
        rate = start["shift_rate"]
        for key, v in cols.items():
            if key == "r_g":
                x = [self.kin.sheaves_for_ratio(r)[0] for r in v]
                for i in range(1, n):
                    speed = abs(x[i] - x[i - 1]) / (times[i] - times[i - 1])
                    if speed > rate * (1 + 1e-6):
                        raise fail(i, f"r_g from {v[i - 1]:g} to {v[i]:g} in "
                                      f"{times[i] - times[i - 1]:g} s moves the primary sheave "
                                      f"at {speed * 1e3:.4g} mm/s, faster than shift_rate "
                                      f"{rate * 1e3:g} mm/s")
                continue
            for rising in (True, False):
                lim = self.bounds.rate_limit(key, rising)
                if lim is None:
                    continue
                unit = SETPOINTS[key].rate_unit
                for i in range(1, n):
                    dv = v[i] - v[i - 1]
                    if (dv > 0) != rising or dv == 0:
                        continue
                    r = abs(dv) / (times[i] - times[i - 1])
                    if r > lim[1] * (1 + 1e-9):
                        raise fail(i, f"{key} from {v[i - 1]:g} to {v[i]:g} in "
                                      f"{times[i] - times[i - 1]:g} s ({r:.6g} {unit}) is faster "
                                      f"than {lim[0]} = {lim[1]:g} {unit} in controllers.yaml "
                                      "(the rig would lag)")

    # -- limits ------------------------------------------------------------------------
    def check_state(self, sp: dict, lines: dict, label: str, line: int, suffix: str = "") -> None:
        problems = self.bounds.problems(sp)
        if problems:
            p = next((q for q in problems if q.key in lines), problems[0])
            raise self.err(lines.get(p.key, line), label, p.text + suffix)

    def check_step(self, spec: _Spec, step: Step, lines: dict) -> None:
        """The end state, and for a ramp of several setpoints the states in between
        (a product such as r_g omega_p may peak inside the ramp)."""
        suffix = ""
        if " " in step.name and step.name != spec.name:
            suffix = f" (in '{step.name}')"
        if spec.kind == "ramp" and len(step.targets) > 1:
            for k in range(1, 16):
                f = k / 16
                mid = dict(step.start)
                for key, target in step.targets.items():
                    mid[key] = step.start[key] + (target - step.start[key]) * f
                self.check_state(mid, lines, spec.label, spec.line, suffix + " during the ramp")
        self.check_state(step.end, lines, spec.label, spec.line, suffix)
