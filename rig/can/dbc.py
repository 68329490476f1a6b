"""The CAN database: configs/empact.dbc read by cantools, checked, compiled per frame.

Database-first: cantools parses the DBC and stays the reference (``Database.cantools``);
every frame becomes a rig.can.codec.FrameCodec. The names the rig works with come from it:
the controller node (node attribute ``NodeRole`` = controller) and the device nodes, the
heartbeat's state codes (the ``VAL_`` table of ``rig_state``), and the signal key lists
(``SignalKeys``: the measurements, status nibbles, torque commands and enables). A DBC that breaks the rig's conventions
(one sender per frame, one 4-bit ``<FRAME>_alive`` and one byte-aligned ``<FRAME>_crc``
per frame, Intel order, integer signals, standard IDs, classic length, value signal names
unique across frames because they are the keys of the shared values dicts) is refused
with a ConfigError naming the file and the frame.
"""
from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import cantools

from plant.config import ConfigError, config_path
from rig.can.codec import FrameCodec, SignalSpec

__all__ = ["Database", "SignalKeys", "load_dbc", "default_dbc_path", "STATUS_ENABLED",
           "STATUS_FAULT", "STATUS_TRIPPED", "STATUS_WATCHDOG", "STATUS_SUFFIX"]

def default_dbc_path() -> Path:
    """empact.dbc of the configuration directory (plant.config.config_dir)."""
    return config_path("empact.dbc")


# Bits of the <amp>_status nibbles of the amplifier and inverter feedback frames (the
# DBC's signal comments): 0 enabled, 1 fault, 2 tripped, 3 watchdog.
STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED, STATUS_WATCHDOG = 1, 2, 4, 8
STATUS_SUFFIX = "_status"      # a drive's status nibble: <amp>_status (mp_status, ...)
STATE_SIGNAL = "rig_state"     # the controller's state in its heartbeat (a VAL_ table)


@dataclasses.dataclass(frozen=True)
class SignalKeys:
    """The signal names of the controller's side, in the DBC's frame (ID) and signal
    order: ``sensors`` the measurements of the cyclic frames it receives (status nibbles
    apart), ``status`` the status nibbles, ``commands`` the values of the cyclic frames
    it sends (the state signal apart) and ``enables`` their 1-bit signals, ``amps`` the
    drives (a status nibble's name without its suffix: mp, ms, d, l)."""
    sensors: tuple
    status: tuple
    commands: tuple
    enables: tuple

    @property
    def amps(self) -> tuple:
        return tuple(k[:-len(STATUS_SUFFIX)] for k in self.status)


class Database:
    """All frames of a DBC, compiled; look-ups by name and by ID."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        try:
            self.cantools = cantools.database.load_file(self.path, strict=True)
        except FileNotFoundError:
            raise ConfigError("file not found", self.path) from None
        except Exception as exc:  # cantools raises many kinds for a bad file
            raise ConfigError(f"not a valid DBC: {str(exc).splitlines()[0]}", self.path) from None
        if not isinstance(self.cantools, cantools.database.can.Database):
            raise ConfigError("not a CAN database", self.path)
        self.nodes = tuple(n.name for n in self.cantools.nodes)
        self.frames: dict[str, FrameCodec] = {}
        self.by_id: dict[int, FrameCodec] = {}
        self.signal_frame: dict[str, str] = {}
        for msg in self.cantools.messages:
            fc = self._compile(msg)
            for key in fc.keys:
                if key in self.signal_frame:
                    raise self._error(fc.label, f"signal {key} is also in frame "
                                      f"{self.signal_frame[key]} (names must be unique)")
                self.signal_frame[key] = fc.name
            self.frames[fc.name] = fc
            self.by_id[fc.frame_id] = fc
        roles = {n.name: _attribute(self.cantools, n, "NodeRole", "device")
                 for n in self.cantools.nodes}
        controllers = [n for n in self.nodes if roles[n] == "controller"]
        if len(controllers) != 1:
            raise ConfigError(f"needs exactly one node with NodeRole controller (the rig), has "
                              f"{controllers or 'none'}", self.path)
        self.controller = controllers[0]
        self.device_nodes = tuple(n for n in self.nodes if n != self.controller)
        self.rig_states = self._state_codes()
        self.keys = self._keys()

    def __repr__(self) -> str:
        return f"Database({self.path!r}, {len(self.frames)} frames)"

    def frame(self, name_or_id: str | int) -> FrameCodec:
        if isinstance(name_or_id, int):
            return self.by_id[name_or_id]
        return self.frames[name_or_id]

    def sent_by(self, nodes) -> list[FrameCodec]:
        """Frames whose sender is one of ``nodes``, in ID order."""
        nodes = set(nodes)
        return sorted((f for f in self.frames.values() if f.sender in nodes),
                      key=lambda f: f.frame_id)

    def received_by(self, nodes) -> list[FrameCodec]:
        """Frames another node sends to one of ``nodes``, in ID order."""
        nodes = set(nodes)
        return sorted((f for f in self.frames.values()
                       if f.sender not in nodes and nodes.intersection(f.receivers)),
                      key=lambda f: f.frame_id)

    def _state_codes(self) -> dict[str, int]:
        """{state name: code} of the controller's state signal (its VAL_ table)."""
        name = self.signal_frame.get(STATE_SIGNAL)
        spec = next((sg for sg in self.frames[name].signals if sg.name == STATE_SIGNAL),
                    None) if name else None
        if spec is None or not spec.choices or self.frames[name].sender != self.controller:
            raise ConfigError(f"needs the controller's signal {STATE_SIGNAL} with a VAL_ table "
                              "of its states", self.path)
        return {label: raw for raw, label in spec.choices.items()}

    def _keys(self) -> SignalKeys:
        rx = [f for f in self.received_by([self.controller]) if f.send_type == "Cyclic"]
        tx = [f for f in self.sent_by([self.controller]) if f.send_type == "Cyclic"]
        status = tuple(k for f in rx for k in f.keys if k.endswith(STATUS_SUFFIX))
        sensors = tuple(k for f in rx for k in f.keys if not k.endswith(STATUS_SUFFIX))
        out = [sg for f in tx for sg in f.signals if sg.name != STATE_SIGNAL]
        return SignalKeys(sensors=sensors, status=status,
                          commands=tuple(sg.name for sg in out if not sg.is_bool),
                          enables=tuple(sg.name for sg in out if sg.is_bool))

    # -- building ---------------------------------------------------------------------
    def _error(self, label: str, message: str) -> ConfigError:
        return ConfigError(f"{label}: {message}", self.path)

    def _compile(self, msg) -> FrameCodec:
        label = f"frame 0x{msg.frame_id:03X} {msg.name}"
        if msg.is_extended_frame or msg.frame_id > 0x7FF:
            raise self._error(label, "extended IDs are not used on this bus")
        if msg.length > 8 or getattr(msg, "is_fd", False):
            raise self._error(label, "classic CAN frames only (at most 8 bytes)")
        if len(msg.senders) != 1 or msg.senders[0] not in self.nodes:
            raise self._error(label, f"needs exactly one sender node, has {msg.senders}")
        alive = crc = None
        values = []
        receivers: set[str] = set()
        for sig in msg.signals:
            spec = self._signal(label, msg, sig)
            receivers.update(spec.receivers)
            if sig.name.endswith("_alive"):
                if alive or sig.length != 4 or sig.is_signed or sig.scale != 1 or sig.offset:
                    raise self._error(label, f"{sig.name}: the alive counter is one raw "
                                      "unsigned 4-bit signal per frame")
                alive = spec
            elif sig.name.endswith("_crc"):
                if crc or sig.length != 8 or sig.start % 8 or sig.is_signed:
                    raise self._error(label, f"{sig.name}: the checksum is one raw "
                                      "byte-aligned 8-bit signal per frame")
                crc = spec
            else:
                values.append(spec)
        if alive is None or crc is None:
            raise self._error(label, "needs a <FRAME>_alive counter and a <FRAME>_crc checksum")
        send_type = _attribute(self.cantools, msg, "GenMsgSendType", "Cyclic")
        cycle = int(msg.cycle_time or 0)
        if cycle <= 0:
            raise self._error(label, "needs GenMsgCycleTime > 0 (ms)")
        return FrameCodec(
            frame_id=msg.frame_id, name=msg.name, length=msg.length, sender=msg.senders[0],
            receivers=tuple(sorted(receivers)), signals=tuple(values), alive=alive, crc=crc,
            cycle_time_ms=cycle, send_type=str(send_type), comment=msg.comment or "")

    def _signal(self, label: str, msg, sig) -> SignalSpec:
        where = f"{label}: signal {sig.name}"
        if sig.byte_order != "little_endian":
            raise self._error(where, "Motorola byte order is not supported (use @1)")
        if sig.is_float:
            raise self._error(where, "float signals are not supported")
        if sig.start + sig.length > 8 * msg.length:
            raise self._error(where, "does not fit in the frame")
        if sig.scale == 0:
            raise self._error(where, "scale must not be 0")
        lo = sig.minimum if sig.minimum is not None else -float("inf")
        hi = sig.maximum if sig.maximum is not None else float("inf")
        wrap = bool(_attribute(self.cantools, sig, "GenSigWrap", 0))
        spec = SignalSpec(
            name=sig.name, start=sig.start, length=sig.length, signed=sig.is_signed,
            scale=sig.scale, offset=sig.offset, minimum=lo, maximum=hi, unit=sig.unit or "",
            wrap=wrap, choices=_choices(sig.choices),
            receivers=tuple(sig.receivers), comment=sig.comment or "")
        if not wrap and spec.raw_min > spec.raw_max:
            raise self._error(where, "its [min, max] holds no raw value")
        if wrap:  # a wrapping signal covers its whole raw range
            spec = dataclasses.replace(spec, minimum=spec.phys(spec.rep_min),
                                       maximum=spec.phys(spec.rep_max))
        return spec


def _choices(choices) -> dict[int, str] | None:
    """A VAL_ table as plain {raw: label} (cantools gives NamedSignalValue labels)."""
    if not choices:
        return None
    return {int(k): str(getattr(v, "name", v)) for k, v in choices.items()}


def _attribute(db, obj, name: str, default):
    """A DBC attribute of a message or signal, its BA_DEF_DEF_ default, or ``default``."""
    attrs = obj.dbc.attributes if obj.dbc is not None else {}
    definitions = db.dbc.attribute_definitions if db.dbc is not None else {}
    definition = definitions.get(name)
    if name in attrs:
        value = attrs[name].value
    elif definition is not None and definition.default_value is not None:
        value = definition.default_value
    else:
        return default
    if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
        value = definition.choices[value]
    return value


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime: float) -> Database:
    return Database(path)


def load_dbc(path: str | Path | None = None) -> Database:
    """The compiled database of ``path`` (default configs/empact.dbc), cached per file."""
    path = str(path or default_dbc_path())
    try:
        mtime = os.stat(path).st_mtime
    except OSError:
        raise ConfigError("file not found", path) from None
    return _load(path, mtime)
