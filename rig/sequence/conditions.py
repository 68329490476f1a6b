"""Conditions of `wait` steps and `abort` rules: a tiny safe expression language, no eval.

Why its own parser: a sequence file is operator input. ``eval`` would run anything; this
grammar can only compare named signals with numbers, and it is compiled ONCE at load
time into closures so that the 1 kHz loop pays about a dict lookup per comparison.

Grammar (``and`` binds tighter than ``or``; parentheses group)::

    expr    := conj ('or' conj)*
    conj    := atom ('and' atom)*
    atom    := '(' expr ')' | term OP NUMBER
    term    := NAME | 'abs' '(' NAME ')'
    OP      := '<' | '<=' | '>' | '>=' | '=='
    NAME    := a measurement or estimate (read from the signals the rig passes),
               a setpoint (the sequence's own value), or 'set.' + a setpoint name
               (the setpoint even where a measurement has the same name, e.g. set.r_g)

Examples: ``omega_p > 148 and abs(nu) < 0.02``, ``r_g >= 1.99``, ``set.T_ms >= 0.4``.
A measured signal that is missing (or NaN) makes its comparison false: a wait keeps
waiting (until its timeout), an abort rule does not fire on a signal the rig lacks.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from plant.config import ConfigError, _kind, close_match
from rig.sequence.setpoints import SETPOINTS, SIGNALS, numeric_setpoints

__all__ = ["Condition", "compile_condition", "arrived", "MAX_LENGTH", "MAX_COMPARISONS", "MAX_DEPTH"]

MAX_LENGTH = 500        # characters: a condition is one line an operator can read
MAX_COMPARISONS = 32    # per condition
MAX_DEPTH = 8           # nested parentheses

NAN = math.nan
_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<num>[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?(?![A-Za-z_\d.]))
  | (?P<name>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)?)
  | (?P<op><=|>=|==|<|>)
  | (?P<paren>[()])
""", re.VERBOSE)          # digits 0-9 only: float() would take other scripts' too

# Closures take (signals, setpoints) and return a bool. One factory per operator so that
# the comparison is a Python operator, not a call through operator.gt.
_CMP = {
    "<": lambda g, v: lambda s, p: g(s, p) < v,
    "<=": lambda g, v: lambda s, p: g(s, p) <= v,
    ">": lambda g, v: lambda s, p: g(s, p) > v,
    ">=": lambda g, v: lambda s, p: g(s, p) >= v,
    "==": lambda g, v: lambda s, p: g(s, p) == v,
}
# Faster special cases for the plain forms and abs() of a signal: the getter is inlined.
_SIG = {
    "<": lambda n, v: lambda s, p: s.get(n, NAN) < v,
    "<=": lambda n, v: lambda s, p: s.get(n, NAN) <= v,
    ">": lambda n, v: lambda s, p: s.get(n, NAN) > v,
    ">=": lambda n, v: lambda s, p: s.get(n, NAN) >= v,
    "==": lambda n, v: lambda s, p: s.get(n, NAN) == v,
}
_SET = {
    "<": lambda n, v: lambda s, p: p[n] < v,
    "<=": lambda n, v: lambda s, p: p[n] <= v,
    ">": lambda n, v: lambda s, p: p[n] > v,
    ">=": lambda n, v: lambda s, p: p[n] >= v,
    "==": lambda n, v: lambda s, p: p[n] == v,
}
_ABS_SIG = {
    "<": lambda n, v: lambda s, p: abs(s.get(n, NAN)) < v,
    "<=": lambda n, v: lambda s, p: abs(s.get(n, NAN)) <= v,
    ">": lambda n, v: lambda s, p: abs(s.get(n, NAN)) > v,
    ">=": lambda n, v: lambda s, p: abs(s.get(n, NAN)) >= v,
    "==": lambda n, v: lambda s, p: abs(s.get(n, NAN)) == v,
}


@dataclass(frozen=True)
class Condition:
    """A compiled condition: ``test(signals, setpoints) -> bool``; ``text`` as written."""
    text: str
    test: Callable[[dict, dict], bool]
    names: tuple[str, ...]          # the signals it reads, for documentation and logs

    def __call__(self, signals: dict, setpoints: dict) -> bool:
        return self.test(signals, setpoints)


def compile_condition(text: object, file: str | None = None, line: int | None = None,
                      key: str | None = None, names=None) -> Condition:
    """Parse and compile ``text``; any problem is a ConfigError naming file, line and key.

    ``names``: the only names the condition may read, all from ``signals`` (a campaign's
    pass criteria over its metrics, rig/campaign); default: the rig's signals and the
    setpoints (module docstring)."""
    def fail(msg: str) -> ConfigError:
        return ConfigError(msg, file, line, key)

    if not isinstance(text, str):
        raise fail(f"a condition is text such as \"omega_p > 148 and abs(nu) < 0.02\", "
                   f"got {_kind(text)}")
    if len(text) > MAX_LENGTH:
        raise fail(f"condition longer than {MAX_LENGTH} characters")
    tokens = _tokenize(text, fail)
    if not tokens:
        raise fail("empty condition")
    parser = _Parser(text, tokens, fail, None if names is None else frozenset(names))
    test = parser.expr(0)
    if parser.pos != len(tokens):
        kind, value, col = tokens[parser.pos]
        raise fail(f"unexpected '{value}' at column {col + 1} in '{text}'")
    return Condition(text, test, tuple(dict.fromkeys(parser.names)))


def arrived(r_g: float, tolerance: float) -> Condition:
    """The end of a shift: the ratio estimate r_g within ``tolerance`` of the target."""
    lo, hi = r_g - tolerance, r_g + tolerance

    def test(s, p):
        return lo <= s.get("r_g", NAN) <= hi
    return Condition(f"{lo:g} <= r_g <= {hi:g}", test, ("r_g",))


def _tokenize(text: str, fail) -> list[tuple[str, str, int]]:
    out: list[tuple[str, str, int]] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            ch = text[pos]
            hint = " (equality is '==')" if ch == "=" else ""
            if not (ch.isascii() and ch.isprintable()):
                hint += f" (U+{ord(ch):04X})"        # NBSP, a look-alike, a control
            raise fail(f"unexpected character '{ch}' at column {pos + 1} in "
                       f"'{text}'{hint}")
        kind = m.lastgroup
        if kind != "ws":
            out.append((kind, m.group(), pos))
        pos = m.end()
    return out


class _Parser:
    """Recursive descent over the tokens; builds the closure tree as it goes."""

    def __init__(self, text: str, tokens: list, fail, names: frozenset | None = None):
        self.text, self.tokens, self.fail = text, tokens, fail
        self.only = names
        self.pos = 0
        self.comparisons = 0
        self.names: list[str] = []

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def expect_what(self, what: str) -> ConfigError:
        tok = self.peek()
        if tok is None:
            return self.fail(f"expected {what} at the end of '{self.text}'")
        return self.fail(f"expected {what} at column {tok[2] + 1}, got '{tok[1]}' in '{self.text}'")

    def word(self, w: str) -> bool:
        tok = self.peek()
        if tok is not None and tok[0] == "name" and tok[1] == w:
            self.pos += 1
            return True
        return False

    def expr(self, depth: int) -> Callable:
        parts = [self.conj(depth)]
        while self.word("or"):
            parts.append(self.conj(depth))
        return _combine(parts, conj=False)

    def conj(self, depth: int) -> Callable:
        parts = [self.atom(depth)]
        while self.word("and"):
            parts.append(self.atom(depth))
        return _combine(parts, conj=True)

    def atom(self, depth: int) -> Callable:
        tok = self.peek()
        if tok is not None and tok[1] == "(":
            if depth >= MAX_DEPTH:
                raise self.fail(f"more than {MAX_DEPTH} nested parentheses in '{self.text}'")
            self.pos += 1
            inner = self.expr(depth + 1)
            tok = self.peek()
            if tok is None or tok[1] != ")":
                raise self.expect_what("')'")
            self.pos += 1
            return inner
        return self.comparison()

    def comparison(self) -> Callable:
        use_abs = False
        tok = self.peek()
        if tok is not None and tok[0] == "name" and tok[1] == "abs":
            nxt = self.tokens[self.pos + 1] if self.pos + 1 < len(self.tokens) else None
            if nxt is not None and nxt[1] == "(":
                use_abs = True
                self.pos += 2
        tok = self.peek()
        if tok is None or tok[0] != "name" or tok[1] in ("and", "or", "abs"):
            raise self.expect_what("a signal name")
        name = tok[1]
        self.pos += 1
        source, bare = (_resolve(name, self.fail, self.text) if self.only is None
                        else _resolve_in(name, self.only, self.fail, self.text))
        self.names.append(name)
        if use_abs:
            tok = self.peek()
            if tok is None or tok[1] != ")":
                raise self.expect_what("')' after abs(" + name)
            self.pos += 1
        tok = self.peek()
        if tok is None or tok[0] != "op":
            raise self.expect_what("a comparison (<, <=, >, >=, ==)")
        op = tok[1]
        self.pos += 1
        tok = self.peek()
        if tok is None or tok[0] != "num":
            raise self.expect_what("a number")
        value = float(tok[1])
        if not math.isfinite(value):
            raise self.fail(f"number '{tok[1]}' is not finite in '{self.text}'")
        self.pos += 1
        self.comparisons += 1
        if self.comparisons > MAX_COMPARISONS:
            raise self.fail(f"more than {MAX_COMPARISONS} comparisons in '{self.text}'")
        if not use_abs:
            return (_SIG if source == "signal" else _SET)[op](bare, value)
        if source == "signal":
            return _ABS_SIG[op](bare, value)

        def get(s, p, n=bare):
            return abs(p[n])
        return _CMP[op](get, value)


def _resolve(name: str, fail, text: str) -> tuple[str, str]:
    """('signal' | 'setpoint', key) for a name; unknown names are errors."""
    numeric = numeric_setpoints()
    if name.startswith("set."):
        bare = name[4:]
        if bare not in numeric:
            raise fail(f"unknown setpoint '{bare}' in '{text}' (numeric setpoints: "
                       f"{', '.join(numeric)})")
        return "setpoint", bare
    if "." in name:
        raise fail(f"unknown signal '{name}' in '{text}' (prefix 'set.' names a setpoint)")
    if name in SIGNALS:
        return "signal", name
    if name in numeric:
        return "setpoint", name
    if name in SETPOINTS:
        raise fail(f"setpoint '{name}' is text, not a number, and cannot be compared in '{text}'")
    close = close_match(name, sorted(SIGNALS) + list(numeric))
    hint = (f"did you mean '{close}'?" if close else
            "a measurement, estimate or setpoint name, see docs/sequences.md")
    raise fail(f"unknown signal '{name}' in '{text}' ({hint})")


def _resolve_in(name: str, names: frozenset, fail, text: str) -> tuple[str, str]:
    """('signal', name) for a name of ``names``; any other name is an error."""
    if name in names:
        return "signal", name
    close = close_match(name, sorted(names))
    hint = f"did you mean '{close}'?" if close else f"known: {', '.join(sorted(names))}"
    raise fail(f"unknown name '{name}' in '{text}' ({hint})")


def _combine(parts: list[Callable], conj: bool) -> Callable:
    """``and`` (conj) or ``or`` of compiled parts, flat (no recursion when evaluated)."""
    if len(parts) == 1:
        return parts[0]
    tup = tuple(parts)
    if len(tup) == 2:
        a, b = tup
        if conj:
            return lambda s, p: a(s, p) and b(s, p)
        return lambda s, p: a(s, p) or b(s, p)
    if conj:
        return lambda s, p: all(f(s, p) for f in tup)
    return lambda s, p: any(f(s, p) for f in tup)
