"""Safe YAML loading with line numbers, and a small typed reader for config sections.

Every configuration file of the project (rig.yaml, controllers.yaml, plant parameters,
sequences) goes through here, so that every bad input gets the same kind of message:
``FILE:LINE: KEY: what is wrong``. Only ``yaml.SafeLoader`` is used; a tag such as
``!!python/object`` is refused with its line. Duplicate keys are errors.

The reader is used like this::

    sec = Section.load("configs/rig.yaml")
    dt = sec.number("dt", unit="s", min=1e-5, max=0.1, default=1e-3)
    lim = sec.section("limits")
    T = lim.number("T_mp_max", unit="N m", min=0)
    lim.done(); sec.done()          # unknown keys are errors

Consumers keep the plain values they read; no YAML node leaves their loader.

It lives in plant/ because plant/ is the bottom of the dependency order
(plant <- controllers <- rig): every package may use it without a cycle. For the same
reason it knows where the default files are (``config_path``): the directory named by
RIG_CONFIG_DIR, else ./configs where it holds a rig.yaml (a tree `rig init` wrote, or the
repository's own), else the files the package carries (plant/configs, a link to the
repository's configs/ that a built wheel holds as package data).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterator

import yaml

__all__ = ["ConfigError", "Section", "load_yaml", "loads_yaml", "plain", "config_dir",
           "config_path", "packaged_config_dir", "close_match", "did_you_mean", "unknown",
           "CONFIG_DIR_ENV"]

CONFIG_DIR_ENV = "RIG_CONFIG_DIR"


def packaged_config_dir() -> Path:
    """The default configuration tree the installed package carries."""
    return Path(__file__).resolve().parent / "configs"


def config_dir() -> Path:
    """Where the default files are: $RIG_CONFIG_DIR, else ./configs if it holds a
    rig.yaml, else the packaged tree (see the module docstring)."""
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        return Path(env)
    local = Path("configs")
    if (local / "rig.yaml").is_file():
        return local.resolve()
    return packaged_config_dir()


def config_path(*parts: str) -> Path:
    """A default file, e.g. ``config_path("plant", "empact.yaml")``."""
    return config_dir().joinpath(*parts)


class ConfigError(Exception):
    """A bad value in a file: names the file, line and key."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 key: str | None = None):
        self.message, self.file, self.line, self.key = message, file, line, key
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.file or "<input>"
        if self.line is not None:
            where += f":{self.line}"
        what = f"{self.key}: " if self.key else ""
        # one line whatever the file holds (a key or a condition with a line break)
        return f"{where}: {what}{self.message}".replace("\r", "\\r").replace("\n", "\\n")


class LineDict(dict):
    """A mapping that remembers the line (1-based) of each key and of itself; ``file``
    and ``key_files`` name the file a mapping or one of its keys came from where that is
    not the file being read (a parameter overlay merged into its base, plant/params.py)."""
    line: int = 0
    key_lines: dict
    file: str | None = None
    key_files: dict | None = None


class LineList(list):
    line: int = 0
    item_lines: list


def plain(node):
    """A loaded tree (LineDict, LineList) as plain dicts and lists, for a YAML dumper
    (yaml.safe_dump refuses the subclasses)."""
    if isinstance(node, dict):
        return {k: plain(v) for k, v in node.items()}
    if isinstance(node, list):
        return [plain(v) for v in node]
    return node


class _Loader(yaml.SafeLoader):
    """SafeLoader that records line numbers and refuses duplicate keys."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> LineDict:
    loader.flatten_mapping(node)
    out = LineDict()
    out.line = node.start_mark.line + 1
    out.key_lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark)
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_lines[key] = key_node.start_mark.line + 1
    return out


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> LineList:
    out = LineList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    out.item_lines = [child.start_mark.line + 1 for child in node.value]
    return out


def _construct_int(loader: _Loader, node: yaml.ScalarNode) -> int:
    """An integer of more digits than Python converts (4300) is refused with its line."""
    try:
        return yaml.SafeLoader.construct_yaml_int(loader, node)
    except ValueError:
        raise yaml.constructor.ConstructorError(
            None, None, f"number of {len(node.value)} digits is too long",
            node.start_mark) from None


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)


def loads_yaml(text: str, file: str = "<input>") -> Any:
    """Parse YAML text safely; any syntax error or unsafe tag becomes a ConfigError."""
    loader = None
    try:
        loader = _Loader(text)
        return loader.get_single_data()
    except RecursionError:
        # PyYAML parses and builds nested nodes recursively: thousands of '[' or '{'
        line = min(loader.get_mark().line + 1, len(text.splitlines()) or 1)
        raise ConfigError("lists or mappings nested too deeply", file, line) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = exc.problem or str(exc)
        if "could not determine a constructor" in problem:
            problem = "unsafe or unknown YAML tag refused (" + problem.split("tag")[-1].strip(" '!") + ")"
        raise ConfigError(problem, file, line) from None
    except yaml.reader.ReaderError as exc:    # a control character (NUL, BEL, ...)
        line = text.count("\n", 0, exc.position) + 1 if isinstance(text, str) else None
        raise ConfigError(f"not valid YAML: character #x{exc.character:04x} is not allowed",
                          file, line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML: {exc}", file) from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("file not found", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", str(path)) from None
    return loads_yaml(text, str(path))


class Section:
    """A mapping from a YAML file, read key by key with types, units and ranges checked."""

    def __init__(self, data: Any, file: str, path: str = "", line: int | None = None):
        if data is None:
            data = LineDict()
            data.line, data.key_lines = line, {}     # an empty file: no line to name
        if not isinstance(data, dict):
            raise ConfigError(f"expected a mapping, got {_kind(data)}", file, line, path or None)
        self.data = data
        self.file = getattr(data, "file", None) or file
        self.path = path
        self.line = getattr(data, "line", line)
        self._used: set = set()
        self._asked: set = set()         # every key a reader asked for: what is allowed here

    # -- construction -----------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> "Section":
        return cls(load_yaml(path), str(path))

    @classmethod
    def from_text(cls, text: str, file: str = "<input>") -> "Section":
        return cls(loads_yaml(text, file), file)

    # -- helpers ----------------------------------------------------------------------
    def key_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def line_of(self, key: str) -> int | None:
        lines = getattr(self.data, "key_lines", {})
        return lines.get(key, self.line)

    def error(self, key: str | None, message: str) -> ConfigError:
        if key is None:
            return ConfigError(message, self.file, self.line, self.path or None)
        file = (getattr(self.data, "key_files", None) or {}).get(key, self.file)
        return ConfigError(message, file, self.line_of(key), self.key_path(key))

    def has(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> list:
        return list(self.data.keys())

    def raw(self, key: str, default: Any = ..., required: bool = True) -> Any:
        self._asked.add(key)
        if key in self.data:
            self._used.add(key)
            return self.data[key]
        if default is not ...:
            return default
        if required:
            # a misspelt required key: the key written is named, with its line
            near = close_match(key, [k for k in self.data if k not in self._used])
            if near is not None:
                raise self.error(near, f"missing key '{self.key_path(key)}' (did you mean "
                                       f"'{key}' where '{near}' is written?)")
            raise self.error(None, f"missing key '{self.key_path(key)}'")
        return None

    # -- typed readers ----------------------------------------------------------------
    def number(self, key: str, unit: str = "", min: float | None = None,
               max: float | None = None, default: Any = ..., positive: bool = False) -> float:
        """A finite real number; ``unit`` is documentation and goes into messages."""
        value = self.raw(key, default)
        if value is default and default is not ...:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number{_u(unit)}, got {_kind(value)}")
        try:
            value = float(value)
        except OverflowError:           # an integer beyond 1.8e308
            raise self.error(key, f"must be finite, got {_kind(value)}") from None
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0{_u(unit)}, got {value:g}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min:g}{_u(unit)}, got {value:g}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max:g}{_u(unit)}, got {value:g}")
        return value

    def integer(self, key: str, min: int | None = None, max: int | None = None,
                default: Any = ...) -> int:
        value = self.raw(key, default)
        if value is default and default is not ...:
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected a whole number, got {_kind(value)}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {_int(value)}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {_int(value)}")
        return value

    def string(self, key: str, choices: tuple | list | None = None, default: Any = ...) -> str:
        value = self.raw(key, default)
        if value is default and default is not ...:
            return default
        if not isinstance(value, str):
            raise self.error(key, f"expected text, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(map(str, choices))}; got '{value}'")
        return value

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_kind(value)}")
        return value

    def section(self, key: str, default_empty: bool = False) -> "Section":
        value = self.raw(key, None if default_empty else ...)
        return Section(value, self.file, self.key_path(key), self.line_of(key))

    def sections(self, key: str) -> Iterator[tuple[str, "Section"]]:
        """Each entry of a mapping of mappings, as (name, Section)."""
        sec = self.section(key)
        for name in sec.keys():
            yield name, sec.section(name)
        sec.done()

    def items(self, key: str, default_empty: bool = False) -> list[tuple[int, Any, int]]:
        """A list, as (index, value, line) triples."""
        value = self.raw(key, LineList() if default_empty else ...)
        if not isinstance(value, list):
            raise self.error(key, f"expected a list, got {_kind(value)}")
        lines = getattr(value, "item_lines", [self.line_of(key)] * len(value))
        return [(i, v, lines[i]) for i, v in enumerate(value)]

    def done(self) -> None:
        """Refuse keys nobody read: a typo is an error, not a silent default. The message
        has the closest allowed key and every key allowed at that place (all a reader
        asked for, present or not)."""
        unknown = [k for k in self.data if k not in self._used]
        if unknown:
            k = unknown[0]
            allowed = sorted(str(x) for x in self._asked)
            near = close_match(k, allowed)
            hint = f" (did you mean '{near}'?)" if near is not None else ""
            where = f"{self.path} takes" if self.path else "allowed at the top:"
            takes = f"; {where} {', '.join(allowed)}" if allowed else ""
            raise self.error(k, f"unknown key '{self.key_path(k)}'{hint}{takes}")


def unknown(what: str, word: Any, known) -> str:
    """The one message for a name that is not known: "unknown WHAT 'WORD' (did you mean
    'X'?); known: A, B, C" (every allowed name, the closest first in the hint)."""
    known = [str(k) for k in known]
    return f"unknown {what} '{word}'{did_you_mean(word, known)}; known: {', '.join(known)}"


def did_you_mean(word: Any, candidates) -> str:
    """" (did you mean 'X'?)" for the closest candidate, else ""."""
    near = close_match(word, candidates)
    return f" (did you mean '{near}'?)" if near is not None else ""


def close_match(word: Any, candidates) -> str | None:
    """The candidate closest to ``word`` (difflib, as every "did you mean" of the
    project), or None."""
    import difflib
    candidates = [str(c) for c in candidates]
    got = difflib.get_close_matches(str(word), candidates, n=1)
    if got:
        return got[0]
    low = str(word).lower()           # a part of a longer name ('estop': 'estop_button')
    part = [c for c in candidates if low and low in c.lower()]
    return part[0] if part else None


def _u(unit: str) -> str:
    return f" {unit}" if unit and unit not in ("-", "1") else ""     # "1": dimensionless


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"'{str(value).lower()}'"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str):
        return f"text '{value}'"
    if isinstance(value, int):
        return f"int {value}" if abs(value) < 10 ** 30 else _int(value)
    return f"{type(value).__name__} {value!r}"


def _int(value: int) -> str:
    """An integer for a message: a huge one (a hex number of thousands of digits) by size."""
    if abs(value) < 10 ** 30:
        return str(value)
    return f"a number of about {value.bit_length() * 30103 // 100000 + 1} digits"
