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

``LogReader.batches(topics)`` gives the same messages a chunk at a time (``Batch``: per
topic the offsets, log times and objects), for a consumer that works per chunk. Either
way a chunk's payloads of one topic are decoded in one JSON call (joined into one
array; where that fails, one by one, so a bad payload is left out and reported where
it was), and the next chunk is decompressed and CRC-checked on a thread while this one
is decoded (zstd and zlib release the GIL: a second core takes that work).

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
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from itertools import repeat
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

__all__ = ["LogProblem", "Attachment", "LogReader", "Batch", "read_log", "read_attachments",
           "read_metadata"]

_HEAD = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_IDX = struct.Struct("<HI")                          # message index: channel id, bytes of pairs
_SPAN = struct.Struct("<QQ")                         # a chunk's first and last log time
_REC = struct.Struct("<BQHIQ")                       # message record: opcode, length, channel, seq, log time
_loads = json.loads
OWN_LIBRARY = "empact-rig"                          # rig/log/mcapfile.py: top-level channels only
_json_scan = json.JSONDecoder().scan_once           # the C scanner, without loads' wrappers
_NAMES = {op.value: op.name.lower().replace("_", " ") for op in Opcode}
MAX_SAME = 10                                       # lines of one kind of message problem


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
    ``attachments``, ``metadata``, ``channels`` (topic -> field names),
    ``topic_schemas`` (topic -> schema record) and ``problems`` are filled as the pass
    goes (complete once it has ended)."""

    def __init__(self, path, checks: dict | None = None):
        self.path = str(path)
        # topic -> check(msg) giving why a decoded object is not a message of the topic
        # (None when it is): such a message is left out with a problem, as one whose
        # payload is not a JSON object
        self.checks = checks or {}
        self._encoding: dict[str, str] = {}        # topic -> its channel's message encoding
        self._same: dict[str, list] = {}   # problem kind -> [count, offset, text, limit]
        self.attachments: dict[str, Attachment] = {}
        self.metadata: dict[str, dict] = {}
        self.channels: dict[str, list[str]] = {}
        self.schemas: dict[int, Schema] = {}
        self.topic_schemas: dict[str, Schema] = {}   # topic -> its channel's schema record
        self.problems: list[LogProblem] = []
        self.complete = False            # a footer was read: the writer closed the file
        self.messages_read = 0
        self._t_first: int | None = None  # log time [ns] of the chunks' first message ...
        self._t_last = 0                  # ... and of their last (_chunk_span)
        self.library: str | None = None  # the header's writer library
        self._chan: dict[int, Channel] = {}
        self._zstd = zstandard.ZstdDecompressor()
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

    def _problem(self, offset: int, message: str, sink: list | None = None,
                 at: int = -1) -> None:
        """A problem at file ``offset``: kept now, or put in ``sink`` (a batch's list)
        as (``at``, problem): it precedes the batch's messages from chunk offset ``at``."""
        p = LogProblem(self.path, offset, message)
        if sink is None:
            self.problems.append(p)
        else:
            sink.append((at, p))

    def _message_problem(self, offset: int, kind: str, message: str, sink: list | None,
                         at: int = -1, limit: int = MAX_SAME) -> None:
        """A problem of one message: the first ``limit`` of a ``kind`` (a topic, an
        unknown channel) are lines of their own, the rest are counted in one line at the
        end of the pass (a log of another tool must not print a line per message)."""
        same = self._same.setdefault(kind, [0, offset, "", limit])
        same[0] += 1
        if same[0] <= limit:
            self._problem(offset, message, sink, at)
        elif same[0] == limit + 1:
            same[1], same[2] = offset, message

    def _summary(self) -> None:
        """The first message problem of each kind past its limit, with the count after it."""
        for n, offset, text, limit in self._same.values():
            if text:
                more = n - limit - 1
                self._problem(offset, text + (f"; and {more} more like it" if more else ""))
        self._same.clear()

    def close(self) -> None:
        """Close the file (a pass abandoned before its end)."""
        self._f.close()

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, dict]]:
        """Every message in file order (log-time order within a channel as written); a
        problem joins ``problems`` when the walk reaches it."""
        problems = self.problems
        for b in self._walk(topics):
            found = b.problems
            if len(b.topics) == 1 and not found:
                (topic, (_, times, msgs)), = b.topics.items()
                yield from zip(repeat(topic), times, msgs)
                continue
            items = [(o, topic, t, m) for topic, (offs, times, msgs) in b.topics.items()
                     for o, t, m in zip(offs, times, msgs)]
            items.sort(key=_first)
            k = 0
            for o, topic, t, m in items:
                while k < len(found) and found[k][0] <= o:
                    problems.append(found[k][1])
                    k += 1
                yield topic, t, m
            problems.extend(p for _, p in found[k:])

    def batches(self, topics: Iterable[str] | None = None) -> Iterator["Batch"]:
        """The messages chunk by chunk (a Batch each; a message outside chunks is a batch
        of its own), every JSON payload of a topic decoded in one go; the problems met in
        a batch join ``problems`` before it is yielded (``Batch.problems`` says where)."""
        for b in self._walk(topics):
            self.problems.extend(p for _, p in b.problems)
            yield b

    def _walk(self, topics) -> Iterator["Batch"]:
        """The batches in file order. The next chunk is decompressed and CRC-checked on
        a thread (both release the GIL) while this one is decoded: on a second core
        that work is off the caller's. Problems join ``problems`` in file order."""
        want = None if topics is None else set(topics)
        pending: deque = deque()             # items read ahead, the last one a chunk
        pool = None
        try:
            for item in self._top(want):
                if item[0] == "chunk":
                    if pool is None:
                        pool = ThreadPoolExecutor(1, thread_name_prefix="mcap-inflate")
                    item = ("chunk", item[1], pool.submit(_inflate, self._zstd, item[2]),
                            item[3])
                    while pending:           # everything up to the chunk read before
                        b = self._item(pending.popleft(), want)
                        if b is not None:
                            yield b
                    pending.append(item)
                elif pending:
                    pending.append(item)
                else:
                    b = self._item(item, want)
                    if b is not None:
                        yield b
            while pending:
                b = self._item(pending.popleft(), want)
                if b is not None:
                    yield b
            self._summary()
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)

    def _item(self, item, want) -> "Batch | None":
        kind = item[0]
        if kind == "chunk":
            _, pos, fut, index = item
            data = fut.result()
            if type(data) is str:
                self._problem(pos, f"damaged chunk skipped ({data})")
                return None
            return self._chunk(pos, data, want, index)
        if kind == "single":
            return self._single(item[1], item[2], want)
        _, pos, message = item                      # a problem
        self._problem(pos, message() if callable(message) else message)
        return None

    def _top(self, want) -> Iterator[tuple]:
        """The top-level records in file order, as work for ``_item``: ("chunk", pos,
        record body, index), ("single", pos, message record), ("problem", pos, text or
        a function giving it when it is reported)."""
        f, size = self._f, self.size
        pos = len(MCAP0_MAGIC)
        try:
            while True:
                head = f.read(9)
                if len(head) < 9:
                    if not self.complete:
                        yield "problem", pos, lambda: self._cut_message(
                            "end of file before the footer")
                    return
                op, length = _HEAD.unpack(head)
                end = pos + 9 + length
                if end > size:
                    name = _NAMES.get(op, f"opcode {op}")
                    yield "problem", pos, lambda: self._cut_message(
                        f"{name} record of {length} bytes cut by the end of the file "
                        f"({size} bytes)")
                    return
                if op == Opcode.CHUNK and want is not None and not want:
                    self._chunk_span(f.read(min(16, length)))
                    f.seek(end)                      # no topic wanted: skip the data
                elif op == Opcode.CHUNK:
                    body = f.read(length)
                    self._chunk_span(body)
                    index = None
                    if want is not None and self.library is not None \
                            and self.library.startswith(OWN_LIBRARY):
                        index, end = self._indexes(end, want)
                    yield "chunk", pos, body, index
                elif op == Opcode.HEADER:
                    self._header(f.read(length))
                elif op in (Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.STATISTICS,
                            Opcode.SUMMARY_OFFSET, Opcode.ATTACHMENT_INDEX,
                            Opcode.METADATA_INDEX, Opcode.DATA_END):
                    f.seek(length, io.SEEK_CUR)
                else:
                    body = f.read(length)
                    found: list = []
                    rec = self._parse(pos, op, body, found)
                    for _, p in found:
                        yield "problem", p.offset, p.message
                    if isinstance(rec, Footer):
                        self.complete = True
                        if f.read(8) != MCAP0_MAGIC:
                            yield "problem", end, "no MCAP magic after the footer"
                        return
                    if op == Opcode.MESSAGE and rec is not None:   # unchunked message
                        yield "single", pos, rec
                pos = end
        finally:
            f.close()

    def _header(self, body: bytes) -> None:
        try:
            self.library = Header.read(ReadDataStream(io.BytesIO(body))).library
        except (McapError, struct.error, UnicodeDecodeError, ValueError):
            self.library = None              # unknown writer: chunks are walked

    def _indexes(self, pos: int, want) -> tuple[dict | None, int]:
        """Read the message index records that follow a chunk (file offset ``pos``):
        ({channel id: its messages' chunk offsets} for the wanted topics, the offset
        after the indexes). None (and the file left at ``pos``) when they cannot be
        trusted: not followed by another record (the file may have been cut between
        two of them), damaged, or naming an unknown channel."""
        f, size, chan = self._f, self.size, self._chan
        start, found = pos, {}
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
            if ch is None or nbytes % 16 or _IDX.size + nbytes > length or cid in found:
                f.seek(start)
                return None, start
            if ch.topic in want:
                pairs = array("Q")
                pairs.frombytes(body[_IDX.size:_IDX.size + nbytes])
                if sys.byteorder != "little":
                    pairs.byteswap()
                offs = pairs[1::2].tolist()  # (log_time, offset) pairs
                found[cid] = offs if _ascending(offs) else sorted(offs)
            pos = end
        else:       # the file ends here: were all of the chunk's indexes written?
            f.seek(start)
            return None, start
        return found, pos

    def _chunk_span(self, body: bytes) -> None:
        """The log time the chunks hold (a chunk record begins with its messages' first
        and last log time), whatever topics are read: the one figure of a cut-short
        file that every command reading it gives alike."""
        if len(body) >= 16:
            start, end = _SPAN.unpack_from(body, 0)
            if self._t_first is None or start < self._t_first:
                self._t_first = start
            if end > self._t_last:
                self._t_last = end

    def _cut_message(self, what: str) -> str:
        held = ((self._t_last - self._t_first) / 1e9 if self._t_first is not None else 0.0)
        return (f"truncated: {what}; the writer did not finish the file (killed?); the "
                f"chunks before the cut hold {held:.3f} s of log")

    def _parse(self, pos: int, op: int, body: bytes, sink: list | None = None, at: int = -1):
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
            self._problem(pos, f"damaged {_NAMES.get(op, op)} record skipped ({exc})", sink, at)
            return None

    def _add_channel(self, ch: Channel) -> None:
        self._chan[ch.id] = ch
        self._encoding[ch.topic] = ch.message_encoding
        names: list[str] = []
        schema = self.schemas.get(ch.schema_id)
        if schema is not None:
            self.topic_schemas[ch.topic] = schema
            try:
                props = json.loads(schema.data).get("properties", {})
                names = list(props) if isinstance(props, dict) else []
            except (ValueError, AttributeError, RecursionError):
                names = []      # another writer's schema (or none): no field names
        self.channels[ch.topic] = names

    def _chunk(self, pos: int, data: bytes, want, index: dict | None = None) -> "Batch":
        """The wanted messages of the chunk record at file offset ``pos`` (``data``: its
        records, decompressed and checked)."""
        b = Batch(pos)
        raw = self._indexed(data, index) if index is not None else None
        if raw is None:
            raw = self._records(pos, data, want, b.problems)
        for topic, (offs, times, payloads) in raw.items():
            b.topics[topic] = (offs, times, self._objects(pos, topic, offs, times, payloads,
                                                          b.problems))
        if len(b.problems) > 1:
            b.problems.sort(key=_first)
        return b

    def _records(self, pos: int, data: bytes, want, sink: list) -> dict:
        """Walk every record of a chunk: {topic: (offsets, log_times, payloads)} of the
        wanted messages; problems into ``sink``."""
        out: dict = {}
        i, n = 0, len(data)
        chan, head, msg_head = self._chan, _HEAD.unpack_from, _MSG.unpack_from
        while i + 9 <= n:
            op, length = head(data, i)
            j = i + 9 + length
            if j > n:
                self._problem(pos, f"chunk record at {i} overruns its chunk: rest skipped",
                              sink, i)
                break
            if op == Opcode.MESSAGE and length >= _MSG.size:
                cid, _seq, log_time, _pub = msg_head(data, i + 9)
                ch = chan.get(cid)
                if ch is None:
                    self._message_problem(pos, f"channel {cid}", f"message on unknown "
                                          f"channel {cid} skipped", sink, i)
                elif want is None or ch.topic in want:
                    cols = out.get(ch.topic)
                    if cols is None:
                        cols = out[ch.topic] = ([], [], [])
                    cols[0].append(i)
                    cols[1].append(log_time)
                    cols[2].append(data[i + 9 + _MSG.size:j])
            elif op == Opcode.MESSAGE:
                self._problem(pos, f"short message record at chunk offset {i}", sink, i)
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._parse(pos, op, data[i + 9:j], sink, i)
            i = j
        return out

    def _indexed(self, data: bytes, index: dict) -> dict | None:
        """{topic: (offsets, log_times, payloads)} of the message records the indexes name
        in the chunk ``data``; None if any offset is not a message record of its
        channel."""
        out = {}
        n, chan, head = len(data), self._chan, _REC.unpack_from
        for cid, offs in index.items():
            times, payloads = [], []
            add_t, add_p = times.append, payloads.append
            for i in offs:
                if i + _REC.size > n:
                    return None
                op, length, c, _seq, log_time = head(data, i)
                j = i + 9 + length
                if op != 5 or c != cid or length < _MSG.size or j > n:
                    return None
                add_t(log_time)
                add_p(data[i + 9 + _MSG.size:j])
            out[chan[cid].topic] = (offs, times, payloads)
        return out

    def _objects(self, pos: int, topic: str, offs, times, payloads, sink: list) -> list:
        """The JSON objects of one topic's payloads, in one decode when all are objects
        (else one by one: a payload that is not an object is left out, with a problem at
        its offset, and ``offs``/``times`` are thinned to match)."""
        if self._encoding.get(topic, "json") != "json":
            for o, t in zip(offs, times):
                self._foreign(pos, topic, t, sink, o)
            offs[:], times[:] = [], []
            return []
        check = self.checks.get(topic)
        try:
            msgs = _loads(b"[" + b",".join(payloads) + b"]")
            if len(msgs) == len(payloads) and all(type(m) is dict for m in msgs) and (
                    check is None or not any(map(check, msgs))):
                self.messages_read += len(msgs)
                return msgs
        except (ValueError, UnicodeDecodeError, RecursionError):
            pass
        keep_o, keep_t, msgs = [], [], []
        for o, t, p in zip(offs, times, payloads):
            m = self._object(pos, topic, t, p, sink, o)
            if m is not None:
                keep_o.append(o)
                keep_t.append(t)
                msgs.append(m)
        offs[:] = keep_o
        times[:] = keep_t
        return msgs

    def _object(self, pos: int, topic: str, log_time: int, payload,
                sink: list | None = None, at: int = -1) -> dict | None:
        """The JSON object of one message payload (counted as read); None, and a problem,
        if it is not one."""
        if self._encoding.get(topic, "json") != "json":
            self._foreign(pos, topic, log_time, sink, at)
            return None
        try:
            text = bytes(payload).decode()
            msg, end = _json_scan(text, 0)
            if end != len(text) or type(msg) is not dict:
                raise ValueError("extra data" if end != len(text) else "not an object")
        except StopIteration:
            why = "no JSON value"
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            why = str(exc)
        else:
            check = self.checks.get(topic)
            why = check(msg) if check is not None else None
            if not why:
                self.messages_read += 1
                return msg
            self._message_problem(pos, topic, f"{topic}: message at log time {log_time} "
                                  f"left out: {why}", sink, at)
            return None
        self._message_problem(pos, topic, f"{topic}: message at log time {log_time} is not "
                              f"a JSON object ({why})", sink, at)
        return None

    def _foreign(self, pos: int, topic: str, log_time: int, sink, at: int) -> None:
        """A message of a channel whose encoding is not JSON (a log of another tool)."""
        self._message_problem(pos, f"{topic} encoding", f"{topic}: message encoding "
                              f"{self._encoding[topic]!r} is not JSON: its messages are "
                              f"left out (first at log time {log_time})", sink, at, limit=1)

    def _single(self, pos: int, rec, want) -> "Batch | None":
        """A batch of the one message outside chunks at file offset ``pos``."""
        (cid, _seq, log_time, _pub), payload = rec
        ch = self._chan.get(cid)
        if ch is None:
            self._message_problem(pos, f"channel {cid}",
                                  f"message on unknown channel {cid} skipped", None)
            return None
        if want is not None and ch.topic not in want:
            return None
        msg = self._object(pos, ch.topic, log_time, payload)
        if msg is None:
            return None
        b = Batch(pos)
        b.topics[ch.topic] = ([pos], [log_time], [msg])
        return b


class Batch:
    """The wanted messages of one chunk (or one message outside chunks), by topic:
    ``topics[topic] = (offsets, log_times, msgs)`` in file order, where an offset (in
    the chunk; the file's for a message outside chunks) orders messages across topics.
    ``problems``: (offset, LogProblem) met in it, each before the messages from that
    offset on (-1: before all); ``pos``: the record's file offset."""
    __slots__ = ("pos", "topics", "problems")

    def __init__(self, pos: int):
        self.pos = pos
        self.topics: dict[str, tuple] = {}
        self.problems: list[tuple[int, LogProblem]] = []

    def get(self, topic: str) -> tuple:
        """(offsets, log_times, msgs) of ``topic`` (empty lists when none)."""
        return self.topics.get(topic) or ((), (), ())


def _inflate(zstd, body: bytes):
    """A chunk record's records, decompressed and CRC-checked; a str says why not."""
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        if chunk.compression == "zstd":
            data = zstd.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise McapError(f"unsupported compression {chunk.compression!r}")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise McapError("CRC mismatch")
    except (McapError, zstandard.ZstdError, struct.error, ValueError) as exc:
        return str(exc)
    return data


def _first(item):
    return item[0]


def _ascending(a) -> bool:
    return all(x < y for x, y in zip(a, a[1:]))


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
