"""Channel field declarations, their JSON schema, and the precompiled JSON formatter.

A channel's values are a fixed-order tuple; the field names and types are declared
once (``fields``), so the writer formats each message with one ``%`` over a template
compiled for that channel instead of json.dumps over a dict (several times faster).
A field is ``"name"`` (a number), ``"name:type"`` or ``(name, type[, description])``
with type one of:

    number   float (ints, bools, numpy scalars accepted); NaN and inf are written null
    integer  int
    boolean  true / false
    string   text, JSON-escaped
    hex      bytes-like, written as a hex string (CAN data); a str is taken as hex

Numbers are written with ``digits`` significant digits: 14 by default (relative error
< 1e-14, far below any sensor's resolution; Python formats up to 14 digits about
twice as fast as 17), 17 to round-trip every float64 exactly (the rig's raw CAN
frames are logged exactly in any case, as hex).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from json.encoder import encode_basestring as _json_str
from json.encoder import encode_basestring_ascii as _json_ascii

__all__ = ["Field", "parse_fields", "json_schema", "make_formatter", "formatter",
           "fields_of_schema", "CAN_FIELDS", "CAN_SCHEMA_NAME", "FIELD_TYPES"]

FIELD_TYPES = ("number", "integer", "boolean", "string", "hex")
_JSON_TYPE = {"number": "number", "integer": "integer", "boolean": "boolean",
              "string": "string", "hex": "string"}

#: Every raw CAN frame on /can/rx and /can/tx (values in this order).
CAN_FIELDS = (
    ("timestamp", "number", "frame time stamp [s] (the bus interface's clock)"),
    ("arbitration_id", "integer", "CAN identifier"),
    ("is_extended_id", "boolean", "29-bit identifier"),
    ("is_fd", "boolean", "CAN FD frame"),
    ("dlc", "integer", "data length [bytes]"),
    ("data", "hex", "payload as a hex string"),
)


def can_row(m) -> tuple:
    """A python-can Message as the /can/rx, /can/tx row (CAN_FIELDS order)."""
    return (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_fd, m.dlc, m.data)
CAN_SCHEMA_NAME = "rig.CanFrame"


@dataclass(frozen=True)
class Field:
    name: str
    type: str = "number"
    description: str = ""


def parse_fields(fields) -> tuple[Field, ...]:
    """Normalise a field declaration; ValueError names the bad entry."""
    if isinstance(fields, str):
        raise ValueError("fields must be a sequence of names, not one string")
    out = []
    for f in fields:
        if isinstance(f, Field):
            fld = f
        elif isinstance(f, str):
            name, _, typ = f.partition(":")
            fld = Field(name.strip(), typ.strip() or "number")
        elif isinstance(f, (tuple, list)) and 1 <= len(f) <= 3 and all(isinstance(x, str) for x in f):
            fld = Field(*f)
        else:
            raise ValueError(f"bad field declaration {f!r}: expected 'name', 'name:type' "
                             f"or (name, type, description)")
        if not fld.name or not fld.name.isprintable() or '"' in fld.name or "\\" in fld.name:
            raise ValueError(f"bad field name {fld.name!r}")
        if fld.type not in FIELD_TYPES:
            raise ValueError(f"field {fld.name!r}: type must be one of "
                             f"{', '.join(FIELD_TYPES)}, got {fld.type!r}")
        out.append(fld)
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"field {dup!r} declared twice")
    if not out:
        raise ValueError("a channel needs at least one field")
    return tuple(out)


def json_schema(title: str, fields: tuple[Field, ...]) -> bytes:
    """JSON Schema (encoding "jsonschema") of one channel's message object."""
    props = {}
    for f in fields:
        p = {"type": _JSON_TYPE[f.type]}
        desc = f.description
        if f.type == "number":
            desc = (desc + "; " if desc else "") + "null when not finite"
        if desc:
            p["description"] = desc
        props[f.name] = p
    schema = {"title": title, "type": "object", "properties": props,
              "required": [f.name for f in fields]}
    return json.dumps(schema, separators=(",", ":")).encode()


_BOOL = ("false", "true")


def make_formatter(fields: tuple[Field, ...], digits: int = 14):
    """Return (fast, safe): ``fast(values) -> bytes | None`` (None, or an exception,
    when a value needs the safe path: NaN/inf, None, wrong type or arity) and
    ``safe(values) -> (bytes, n_bad)`` that always writes valid JSON (null for what it
    cannot write) and counts the values it replaced."""
    if not 1 <= digits <= 17:
        raise ValueError("digits must be 1..17")
    num = f"%.{digits}g"
    parts, args, finite = [], [], []
    for i, f in enumerate(fields):
        key = json.dumps(f.name).replace("%", "%%")
        if f.type == "number":
            parts.append(f"{key}:{num}")
            args.append(f"v[{i}]")
            finite.append(i)
        elif f.type == "integer":
            parts.append(f"{key}:%d")
            args.append(f"v[{i}]")
        elif f.type == "boolean":
            parts.append(f"{key}:%s")
            args.append(f"_B[v[{i}]]")
        elif f.type == "string":
            parts.append(f"{key}:%s")
            args.append(f"_S(v[{i}])")
        else:
            parts.append(f'{key}:"%s"')
            args.append(f"v[{i}].hex()")
    template = "{" + ",".join(parts) + "}"
    n = len(fields)
    all_numeric = all(f.type in ("number", "integer", "boolean") for f in fields)
    if not finite:
        check = "0.0"
    elif all_numeric:
        check = "_sum(v)"                    # one C loop; bools and ints add fine
    else:
        check = " + ".join(f"v[{i}]" for i in finite)
    if all(f.type in ("number", "integer") for f in fields):
        # the values tuple is the argument tuple: a wrong arity or a list raises
        body = "_T % v"
        arity = ""
    else:
        body = f"_T % ({', '.join(args)},)"
        arity = f"    if len(v) != {n}:\n        return None\n"
    src = (f"def fast(v):\n"
           f"{arity}"
           f"    x = {check}\n"
           f"    if x - x != 0.0:\n"         # NaN or inf somewhere (or an overflow)
           f"        return None\n"
           f"    return ({body}).encode()\n")
    env = {"_T": template, "_B": _BOOL, "_S": _json_str, "_sum": sum}
    exec(compile(src, f"<formatter {len(fields)} fields>", "exec"), env)  # noqa: S102
    fast = env["fast"]

    keys = [json.dumps(f.name) for f in fields]

    def safe(v):
        out, bad = [], 0
        try:
            extra = len(v) - len(fields)
        except TypeError:
            v, extra = (), 0
        bad += extra > 0
        for i, f in enumerate(fields):
            if i >= len(v):
                out.append(f"{keys[i]}:null")
                bad += 1
                continue
            x, s = v[i], "null"
            try:
                if x is None:
                    pass
                elif f.type == "number":
                    fx = float(x)
                    if math.isfinite(fx):
                        s = num % fx
                elif f.type == "integer":
                    s = "%d" % int(x)
                elif f.type == "boolean":
                    s = _BOOL[bool(x)]
                elif f.type == "string":
                    s = _json_ascii(str(x))          # \u escapes: even a lone surrogate
                elif isinstance(x, str):
                    s = _json_ascii(x)
                else:
                    s = '"%s"' % memoryview(x).hex()
            except (TypeError, ValueError, OverflowError):
                bad += 1
            out.append(f"{keys[i]}:{s}")
        return ("{" + ",".join(out) + "}").encode(), bad

    return fast, safe


def formatter(fields: tuple[Field, ...], digits: int = 14):
    """``fmt(values) -> bytes``: make_formatter's fast path, its safe path where that
    declines (the same bytes the log writer writes for the values)."""
    fast, safe = make_formatter(fields, digits)

    def fmt(v):
        try:
            d = fast(v)
        except Exception:              # noqa: BLE001 - any odd value: the safe path
            d = None
        return d if d is not None else safe(v)[0]
    return fmt


def fields_of_schema(data: bytes) -> tuple[Field, ...] | None:
    """The fields of a channel's JSON schema as json_schema wrote it (its properties in
    order; hex fields come back as strings, which they are in JSON); None when the
    schema is not such an object schema."""
    try:
        props = json.loads(data).get("properties")
        back = {"number": "number", "integer": "integer", "boolean": "boolean",
                "string": "string"}
        fields = tuple(Field(str(k), back.get(p.get("type"), "string"), p.get("description", ""))
                       for k, p in props.items())
        return fields or None
    except (ValueError, AttributeError, TypeError, RecursionError):
        return None
