"""Read a rig log back, tolerating a truncated or damaged file.

    for topic, log_time_ns, msg in read_log("logs/run.mcap"):
        ...
    files = read_attachments("logs/run.mcap")      # {name: Attachment(media_type, data)}
    meta = read_metadata("logs/run.mcap")          # {name: {key: text}}

The file is walked record by record (mcap's record classes parse each one), so a
log whose writer was killed still yields every complete chunk before the cut, and a
damaged chunk in the middle is skipped, not fatal. Each problem is one line naming
the file and the byte offset (a ``LogProblem``); by default it is issued as a
warning, with ``problems=[...]`` it is appended to that list, with ``strict=True``
it raises rig.errors.UserError once everything readable has been yielded. A file
that is not MCAP at all, or cannot be opened, raises UserError at once.

JSON null (a non-finite number) comes back as None.

Reading some topics of a log this project wrote (header library "empact-rig"), a chunk's
message indexes (the records right after it) give the offsets of the wanted messages,
so the other records of the chunk are not walked; the chunk is still decompressed and
its CRC checked. Where the indexes cannot be trusted (another writer, which may put
channel records inside chunks; indexes cut by the end of the file, or not matching the
chunk) the chunk is walked record by record as before.
"""
from __future__ import annotations

import io
import json
import os
import struct
import sys
import warnings
from array import array
from dataclasses import dataclass
from typing import Iterable, Iterator

import zstandard
import zlib
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment as _Attachment, Channel, Chunk, Footer, Header,
                          Metadata, Schema)
from mcap.writer import MCAP0_MAGIC

from rig.errors import UserError

__all__ = ["LogProblem", "Attachment", "LogReader", "read_log", "read_attachments",
           "read_metadata"]

_HEAD = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_IDX = struct.Struct("<HI")                          # message index: channel id, bytes of pairs
OWN_LIBRARY = "empact-rig"                          # rig/log/mcapfile.py: top-level channels only
_json_scan = json.JSONDecoder().scan_once           # the C scanner, without loads' wrappers
_NAMES = {op.value: op.name.lower().replace("_", " ") for op in Opcode}


class LogProblem(UserWarning):
    """One line: ``FILE: offset N: what is wrong``."""

    def __init__(self, path: str, offset: int, message: str):
        self.path, self.offset, self.message = str(path), int(offset), message
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.path}: offset {self.offset}: {self.message}"


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes
    log_time: int = 0

    @property
    def text(self) -> str:
        return self.data.decode("utf-8", errors="replace")


class LogReader:
    """One pass over a log file. ``messages()`` yields (topic, log_time_ns, dict);
    ``attachments``, ``metadata``, ``channels`` (topic -> field names) and
    ``problems`` are filled as the pass goes (complete once it has ended)."""

    def __init__(self, path):
        self.path = str(path)
        self.attachments: dict[str, Attachment] = {}
        self.metadata: dict[str, dict] = {}
        self.channels: dict[str, list[str]] = {}
        self.schemas: dict[int, Schema] = {}
        self.problems: list[LogProblem] = []
        self.complete = False            # a footer was read: the writer closed the file
        self.messages_read = 0
        self.library: str | None = None  # the header's writer library
        self._chan: dict[int, Channel] = {}
        try:
            self._f = open(self.path, "rb")
        except OSError as exc:
            raise UserError(f"{self.path}: cannot open log: {exc.strerror}") from None
        self.size = os.fstat(self._f.fileno()).st_size
        magic = self._f.read(len(MCAP0_MAGIC))
        if magic != MCAP0_MAGIC:
            self._f.close()
            what = "empty file" if not magic else "not an MCAP file (bad magic)"
            raise UserError(f"{self.path}: offset 0: {what}")

    def _problem(self, offset: int, message: str) -> None:
        self.problems.append(LogProblem(self.path, offset, message))

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, dict]]:
        """Every message in file order (log-time order within a channel as written)."""
        want = None if topics is None else set(topics)
        f, size = self._f, self.size
        pos = len(MCAP0_MAGIC)
        try:
            while True:
                head = f.read(9)
                if len(head) < 9:
                    if not self.complete:
                        self._problem(pos, self._cut_message("end of file before the footer"))
                    return
                op, length = _HEAD.unpack(head)
                end = pos + 9 + length
                if end > size:
                    name = _NAMES.get(op, f"opcode {op}")
                    self._problem(pos, self._cut_message(
                        f"{name} record of {length} bytes cut by the end of the file "
                        f"({size} bytes)"))
                    return
                if op == Opcode.CHUNK and want is not None and not want:
                    f.seek(length, io.SEEK_CUR)      # no topic wanted: skip the data
                elif op == Opcode.CHUNK:
                    body = f.read(length)
                    offsets = None
                    if want is not None and self.library is not None \
                            and self.library.startswith(OWN_LIBRARY):
                        offsets, end = self._indexes(end, want)
                    yield from self._chunk(pos, body, want, offsets)
                elif op == Opcode.HEADER:
                    self._header(f.read(length))
                elif op in (Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.STATISTICS,
                            Opcode.SUMMARY_OFFSET, Opcode.ATTACHMENT_INDEX,
                            Opcode.METADATA_INDEX, Opcode.DATA_END):
                    f.seek(length, io.SEEK_CUR)
                else:
                    body = f.read(length)
                    rec = self._parse(pos, op, body)
                    if isinstance(rec, Footer):
                        self.complete = True
                        if f.read(8) != MCAP0_MAGIC:
                            self._problem(end, "no MCAP magic after the footer")
                        return
                    if op == Opcode.MESSAGE and rec is not None:   # unchunked message
                        out = self._decode(pos, rec, want)
                        if out is not None:
                            yield out
                pos = end
        finally:
            f.close()

    def _header(self, body: bytes) -> None:
        try:
            self.library = Header.read(ReadDataStream(io.BytesIO(body))).library
        except (McapError, struct.error, UnicodeDecodeError, ValueError):
            self.library = None              # unknown writer: chunks are walked

    def _indexes(self, pos: int, want) -> tuple[list[int] | None, int]:
        """Read the message index records that follow a chunk (file offset ``pos``):
        (the chunk offsets of the wanted topics' messages in file order, the offset
        after the indexes). None (and the file left at ``pos``) when they cannot be
        trusted: not followed by another record (the file may have been cut between
        two of them), damaged, or naming an unknown channel."""
        f, size, chan = self._f, self.size, self._chan
        start, found = pos, []
        while pos + 9 <= size:
            head = f.read(9)
            op, length = _HEAD.unpack(head)
            if op != Opcode.MESSAGE_INDEX:
                f.seek(-9, io.SEEK_CUR)
                break
            end = pos + 9 + length
            if end > size or length < _IDX.size:
                f.seek(start)
                return None, start
            body = f.read(length)
            cid, nbytes = _IDX.unpack_from(body, 0)
            ch = chan.get(cid)
            if ch is None or nbytes % 16 or _IDX.size + nbytes > length:
                f.seek(start)
                return None, start
            if ch.topic in want:
                pairs = array("Q")
                pairs.frombytes(body[_IDX.size:_IDX.size + nbytes])
                if sys.byteorder != "little":
                    pairs.byteswap()
                found.extend(pairs[1::2])     # (log_time, offset) pairs
            pos = end
        else:       # the file ends here: were all of the chunk's indexes written?
            f.seek(start)
            return None, start
        found.sort()
        return found, pos

    def _cut_message(self, what: str) -> str:
        return (f"truncated: {what}; the writer did not finish the file (killed?); "
                f"{self.messages_read} messages read before the cut")

    def _parse(self, pos: int, op: int, body: bytes):
        s = ReadDataStream(io.BytesIO(body))
        try:
            if op == Opcode.SCHEMA:
                r = Schema.read(s)
                self.schemas[r.id] = r
            elif op == Opcode.CHANNEL:
                r = Channel.read(s)
                self._add_channel(r)
            elif op == Opcode.ATTACHMENT:
                r = _Attachment.read(s)
                self.attachments[r.name] = Attachment(r.name, r.media_type, bytes(r.data),
                                                      r.log_time)
            elif op == Opcode.METADATA:
                r = Metadata.read(s)
                self.metadata[r.name] = dict(r.metadata)
            elif op == Opcode.FOOTER:
                r = Footer.read(s)
            elif op == Opcode.MESSAGE:
                r = (_MSG.unpack_from(body, 0), body[_MSG.size:])
            else:
                return None                      # unknown records are skipped (spec)
            return r
        except (McapError, struct.error, UnicodeDecodeError, ValueError) as exc:
            self._problem(pos, f"damaged {_NAMES.get(op, op)} record skipped ({exc})")
            return None

    def _add_channel(self, ch: Channel) -> None:
        self._chan[ch.id] = ch
        names: list[str] = []
        schema = self.schemas.get(ch.schema_id)
        if schema is not None:
            try:
                names = list(json.loads(schema.data).get("properties", {}))
            except (ValueError, AttributeError):
                names = []
        self.channels[ch.topic] = names

    def _chunk(self, pos: int, body: bytes, want, offsets: list[int] | None = None
               ) -> Iterator[tuple[str, int, dict]]:
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            if chunk.compression == "zstd":
                data = zstandard.ZstdDecompressor().decompress(
                    chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "":
                data = chunk.data
            else:
                raise McapError(f"unsupported compression {chunk.compression!r}")
            if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
                raise McapError("CRC mismatch")
        except (McapError, zstandard.ZstdError, struct.error, ValueError) as exc:
            self._problem(pos, f"damaged chunk skipped ({exc})")
            return
        if offsets is not None:
            records = self._indexed(data, offsets, want)
            if records is not None:
                yield from self._decode_all(pos, data, records)
                return
        i, n = 0, len(data)
        chan, head, msg_head = self._chan, _HEAD.unpack_from, _MSG.unpack_from
        while i + 9 <= n:
            op, length = head(data, i)
            j = i + 9 + length
            if j > n:
                self._problem(pos, f"chunk record at {i} overruns its chunk: rest skipped")
                return
            if op == Opcode.MESSAGE and length >= _MSG.size:
                cid, _seq, log_time, _pub = msg_head(data, i + 9)
                ch = chan.get(cid)
                if ch is None:
                    self._problem(pos, f"message on unknown channel {cid} skipped")
                elif want is None or ch.topic in want:
                    msg = self._object(pos, ch.topic, log_time, data[i + 9 + _MSG.size:j])
                    if msg is not None:
                        yield ch.topic, log_time, msg
            elif op == Opcode.MESSAGE:
                self._problem(pos, f"short message record at chunk offset {i}")
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._parse(pos, op, data[i + 9:j])
            i = j

    def _indexed(self, data: bytes, offsets: list[int], want) -> list | None:
        """(channel, log_time, payload start, end) of the message records at ``offsets``
        in the chunk ``data``; None if any offset is not a wanted message record."""
        out = []
        n, chan, head, msg_head = len(data), self._chan, _HEAD.unpack_from, _MSG.unpack_from
        for i in offsets:
            if i + 9 + _MSG.size > n:
                return None
            op, length = head(data, i)
            j = i + 9 + length
            if op != Opcode.MESSAGE or length < _MSG.size or j > n:
                return None
            cid, _seq, log_time, _pub = msg_head(data, i + 9)
            ch = chan.get(cid)
            if ch is None or ch.topic not in want:
                return None
            out.append((ch, log_time, i + 9 + _MSG.size, j))
        return out

    def _decode_all(self, pos: int, data: bytes, records) -> Iterator[tuple[str, int, dict]]:
        """The messages of ``records`` (from ``_indexed``), in their order."""
        obj = self._object
        for ch, log_time, a, b in records:
            msg = obj(pos, ch.topic, log_time, data[a:b])
            if msg is not None:
                yield ch.topic, log_time, msg

    def _object(self, pos: int, topic: str, log_time: int, payload) -> dict | None:
        """The JSON object of one message payload (counted as read); None, and a problem,
        if it is not one."""
        try:
            text = bytes(payload).decode()
            msg, end = _json_scan(text, 0)
            if end != len(text) or type(msg) is not dict:
                raise ValueError("extra data")
        except (ValueError, StopIteration, UnicodeDecodeError) as exc:
            self._problem(pos, f"{topic}: message at log time {log_time} is not a JSON "
                               f"object ({exc})")
            return None
        self.messages_read += 1
        return msg

    def _decode(self, pos: int, rec, want):
        (cid, _seq, log_time, _pub), payload = rec
        ch = self._chan.get(cid)
        if ch is None:
            self._problem(pos, f"message on unknown channel {cid} skipped")
            return None
        if want is not None and ch.topic not in want:
            return None
        msg = self._object(pos, ch.topic, log_time, payload)
        return None if msg is None else (ch.topic, log_time, msg)


def _report(problems: list[LogProblem], sink: list | None, strict: bool) -> None:
    if sink is not None:
        sink.extend(problems)
    if strict and problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise UserError(str(problems[0]) + more)
    if sink is None:
        for p in problems:
            warnings.warn(p, stacklevel=3)


def read_log(path, topics: Iterable[str] | None = None, *, problems: list | None = None,
             strict: bool = False) -> Iterator[tuple[str, int, dict]]:
    """Yield (topic, log_time_ns, dict) for every readable message; report problems
    after the last one (see the module docstring)."""
    r = LogReader(path)
    yield from r.messages(topics)
    _report(r.problems, problems, strict)


def _scan(path, problems, strict) -> LogReader:
    r = LogReader(path)
    for _ in r.messages(topics=()):
        pass
    _report(r.problems, problems, strict)
    return r


def read_attachments(path, *, problems: list | None = None,
                     strict: bool = False) -> dict[str, Attachment]:
    """{name: Attachment(name, media_type, data, log_time)} (``.text`` decodes UTF-8)."""
    return _scan(path, problems, strict).attachments


def read_metadata(path, *, problems: list | None = None, strict: bool = False) -> dict[str, dict]:
    """{record name: {key: text}}."""
    return _scan(path, problems, strict).metadata
