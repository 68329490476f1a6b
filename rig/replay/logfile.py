"""A rig log opened for replay: the run's own configuration rebuilt from the files the
log carries, its raw frames as light objects, its problems reported once.

Why from the attachments and not configs/: a log must replay the run it recorded, with
the limits, frame timing, DBC, gains, plant parameters and sequence of that day (rig
run attaches rig.yaml, controllers.yaml, plant.yaml, sequence.yaml and the DBC). The
attached rig.yaml is read by the one reader (rig.rigconfig.load_rig_config) from a
private temporary directory that holds it beside the attached DBC, so its relative
``bus.dbc`` finds the log's DBC, not today's. A log without an attachment falls back
to the repository's file and says so (``notes``).
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path, PurePosixPath

from plant.config import ConfigError, loads_yaml
from rig.errors import UserError
from rig.log import LogReader

__all__ = ["ReplayLog", "Frame", "frame_of", "message_of", "can_problem", "log_span", "fmt_t"]

REPO = Path(__file__).resolve().parents[2]


class Frame:
    """A logged raw frame with the attributes Endpoint.ingest reads (a python-can Message
    costs 5x more to build, and replay builds millions)."""
    __slots__ = ("timestamp", "arbitration_id", "is_extended_id", "is_fd", "dlc", "data")
    is_error_frame = False
    is_remote_frame = False

    def __init__(self, timestamp, arbitration_id, is_extended_id, is_fd, dlc, data):
        self.timestamp, self.arbitration_id = timestamp, arbitration_id
        self.is_extended_id, self.is_fd, self.dlc, self.data = is_extended_id, is_fd, dlc, data


def can_problem(m: dict) -> str | None:
    """Why a /can/rx or /can/tx message is not a CAN frame (rig.log.CAN_FIELDS), None
    when it is one: ``ReplayLog.reader()`` leaves such messages out with a problem, so
    ``frame_of``, ``message_of`` and the exports see frames only."""
    try:
        ts, fid, ext, fd, dlc, data = (m["timestamp"], m["arbitration_id"],
                                       m["is_extended_id"], m["is_fd"], m["dlc"], m["data"])
    except KeyError as exc:
        return f"not a CAN frame (no {exc.args[0]!r})"
    if type(ext) is not bool or type(fd) is not bool:
        return "not a CAN frame (is_extended_id, is_fd not true/false)"
    if type(fid) is not int or not 0 <= fid < (1 << (29 if ext else 11)):
        return f"not a CAN frame (arbitration_id {fid!r})"
    if ts is not None and (type(ts) not in (int, float) or not math.isfinite(ts)):
        return f"not a CAN frame (timestamp {ts!r})"
    try:
        n = len(bytes.fromhex(data))
    except (TypeError, ValueError):
        return f"not a CAN frame (data {str(data)[:40]!r} is not hex)"
    if type(dlc) is not int or not 0 <= dlc <= 64 or n > 64:
        return f"not a CAN frame (dlc {dlc!r}, {n} data bytes)"
    return None


CAN_CHECKS = {"/can/rx": can_problem, "/can/tx": can_problem}


def frame_of(m: dict) -> Frame:
    """A /can/rx or /can/tx message (rig.log.CAN_FIELDS) as a Frame; data exact (hex)."""
    return Frame(m["timestamp"] or 0.0, m["arbitration_id"], m["is_extended_id"],
                 m["is_fd"], m["dlc"], bytes.fromhex(m["data"]))


def message_of(m: dict, timestamp: float | None = None, is_rx: bool = True, channel=None):
    """A /can/* message as a python-can Message (for a bus or a file writer)."""
    import can
    if timestamp is None:
        timestamp = m["timestamp"] or 0.0
    return can.Message(timestamp=timestamp, arbitration_id=m["arbitration_id"],
                       is_extended_id=m["is_extended_id"], is_fd=m["is_fd"], dlc=m["dlc"],
                       data=bytes.fromhex(m["data"]), is_rx=is_rx, channel=channel,
                       check=False)


def fmt_t(t) -> str:
    """A log time [s] for a message ('?' when none is known yet)."""
    return "?" if t is None else f"{t:.3f}"


def log_span(path) -> tuple[int, int] | None:
    """(first, last) log time [ns] from the log's summary statistics; None when the file
    has no readable summary (a truncated log)."""
    try:
        from mcap.reader import make_reader
        with open(path, "rb") as f:
            st = make_reader(f).get_summary().statistics
        if st is None or not st.message_count:
            return None
        return int(st.message_start_time), int(st.message_end_time)
    except Exception:          # no footer, no summary, a damaged one: no span known
        return None


class ReplayLog:
    """``ReplayLog(path)``: attachments and metadata read (one scan that skips the
    chunks), configuration built on first use: ``rig`` (RigConfig), ``gains``,
    ``params``, ``sequence``, ``dt``. ``reader(topics)`` starts a pass; every problem a
    pass meets is kept in ``problems`` (one line each, the reader's wording)."""

    def __init__(self, path):
        self.path = str(path)
        scan = LogReader(self.path)            # UserError: not there, empty, not MCAP
        for _ in scan.messages(topics=()):
            pass
        self.attachments = scan.attachments
        self.metadata = scan.metadata
        self.channels = scan.channels
        self.notes: list[str] = []
        self.problems: list[str] = []
        self._cache: dict = {}
        self.span = log_span(self.path)

    def require(self, topics, what: str) -> None:
        """UserError unless every topic of ``topics`` has a channel in the log."""
        missing = [t for t in topics if t not in self.channels]
        if missing:
            known = ", ".join(sorted(self.channels)) or "none"
            raise UserError(f"{self.path}: no {missing[0]} in the log (topics: {known}): "
                            f"cannot {what}")

    # -- problems -----------------------------------------------------------------------
    def reader(self) -> LogReader:
        return LogReader(self.path, checks=CAN_CHECKS)

    def take_problems(self, reader) -> list[str]:
        """The problems of a finished (or abandoned) pass (a LogReader, or the problems
        themselves), each kept once."""
        new = []
        for p in getattr(reader, "problems", reader):
            text = str(p)
            if text not in self.problems:
                self.problems.append(text)
                new.append(text)
        return new

    # -- the run's configuration ---------------------------------------------------------
    def _text(self, name: str) -> str | None:
        a = self.attachments.get(name)
        return a.text if a is not None else None

    def _label(self, name: str) -> str:
        return f"{self.path}:{name}"

    def _note_default(self, name: str, default: Path) -> None:
        self.notes.append(f"the log has no {name} attachment: {default} used")

    def _once(self, key, build):
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    @property
    def rig(self):
        """The run's RigConfig (limits, frames, loop, safe stop, sim) with the log's DBC."""
        return self._once("rig", self._load_rig)

    def _load_rig(self):
        from rig.can.config import default_config_path
        from rig.rigconfig import load_rig_config
        text = self._text("rig.yaml")
        if text is None:
            self._note_default("rig.yaml", default_config_path())
            return load_rig_config(None)
        dbc_text = self._dbc_text()
        try:
            with tempfile.TemporaryDirectory(prefix="rig-replay-") as tmp:
                where = self._place(Path(tmp), text, dbc_text)
                rc = load_rig_config(where)
        except ConfigError as exc:
            raise UserError(f"{self._label('rig.yaml')}: {_strip_tmp(str(exc))}") from None
        return rc

    def _dbc_text(self) -> str | None:
        if "empact.dbc" in self.attachments:
            return self._text("empact.dbc")
        dbcs = [n for n in self.attachments if n.lower().endswith(".dbc")]
        return self._text(dbcs[0]) if dbcs else None

    def _place(self, tmp: Path, text: str, dbc_text: str | None) -> Path:
        """Write rig.yaml (and the DBC where its ``bus.dbc`` points) under ``tmp``."""
        try:
            data = loads_yaml(text, self._label("rig.yaml"))
        except ConfigError as exc:
            raise UserError(str(exc)) from None
        bus = data.get("bus") if isinstance(data, dict) else None
        dbc = bus.get("dbc") if isinstance(bus, dict) else None
        if not (isinstance(dbc, str) and dbc):
            self.notes.append("rig.yaml names no bus.dbc: the default DBC is read from disk, "
                              "not the log's copy")
            dbc = "empact.dbc"
        rel = PurePosixPath(dbc)
        depth = sum(1 for part in rel.parts if part == "..")
        home = tmp.joinpath(*(["d"] * depth)) if depth else tmp
        home.mkdir(parents=True, exist_ok=True)
        cfg = home / "rig.yaml"
        cfg.write_text(text, encoding="utf-8")
        if dbc_text is None:
            self.notes.append("the log has no DBC attachment: the DBC rig.yaml names is read "
                              "from disk")
            if not rel.is_absolute():
                src = (REPO / "configs" / rel)
                if src.is_file():
                    target = (home / rel)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(src.read_bytes())
        elif rel.is_absolute():
            self.notes.append(f"rig.yaml names the DBC by an absolute path ({rel}): that file "
                              "is read, not the log's copy")
        else:
            target = (home / rel).resolve()
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(dbc_text, encoding="utf-8")
        return cfg

    @property
    def dt(self) -> float:
        """The loop step [s]: the run's metadata, else rig.yaml loop.dt."""
        def build():
            text = self.metadata.get("run", {}).get("dt")
            try:
                dt = float(text)
            except (ValueError, TypeError):
                dt = math.nan
            if 0 < dt < 1:
                return dt
            if text is not None:
                self.notes.append(f"the log's run metadata has dt = {text!r}, not a loop "
                                  "step: rig.yaml loop.dt used")
            return self.rig.loop.dt
        return self._once("dt", build)

    @property
    def gains(self):
        """The controller gains the run used (controllers.yaml attached)."""
        return self._once("gains", self._load_gains)

    def _load_gains(self):
        from controllers.gains import Gains, default_path, load_gains
        text = self._text("controllers.yaml")
        if text is None:
            self._note_default("controllers.yaml", default_path())
            return load_gains(None)
        try:
            return Gains.from_text(text, self._label("controllers.yaml"))
        except ConfigError as exc:
            raise UserError(f"{exc} (the log's gains do not load in this version: give "
                            "--gains PATH)") from None

    @property
    def params(self):
        """The plant parameters of the run (plant.yaml attached)."""
        return self._once("params", self._load_params)

    def _load_params(self):
        from plant.params import default_path, load_params
        text = self._text("plant.yaml")
        if text is None:
            self._note_default("plant.yaml", default_path())
            return load_params(None)
        try:
            return load_params(self._label("plant.yaml"), text=text)
        except ConfigError as exc:
            raise UserError(f"{exc} (the log's plant parameters do not load in this version: "
                            "give --params PATH)") from None

    def sequence(self):
        """The run's sequence (sequence.yaml attached), loaded against the run's limits,
        plant and gains; (None, why) when it cannot be."""
        def build():
            from rig.sequence import load_sequence
            text = self._text("sequence.yaml")
            if text is None:
                return None, "the log has no sequence.yaml attachment"
            try:
                return load_sequence(self._label("sequence.yaml"), self.rig.limits,
                                     self.params, text=text, gains=self.gains), None
            except (ConfigError, UserError) as exc:
                return None, str(exc)
        return self._once("sequence", build)


def _strip_tmp(text: str) -> str:
    """A ConfigError names the temporary rig.yaml: name the attachment instead."""
    import re
    return re.sub(r"/[^\s:]*rig-replay-[^\s:]*/(?:d/)*", "", text)
