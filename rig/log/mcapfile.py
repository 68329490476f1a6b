"""An MCAP file writer that closes chunks on demand (for crash safety) and writes
messages fast.

mcap's own Writer closes a chunk only by size and costs ~5 us per add_message; the
rig needs a chunk boundary at least every ~0.5 s (a SIGKILL then loses at most the
open chunk) and >= 200 000 JSON messages/s. So this module writes the chunk's
message records itself (one struct.pack each, joined once) and uses mcap's record
classes (mcap.records, the library's record writer) for every other record: header,
schemas, channels, attachments, metadata, chunk and message indexes, statistics,
summary offsets and footer. The result is a standard chunked, zstd-compressed file
with a summary and indexes: Foxglove, the mcap CLI and mcap's readers read it; a
file cut anywhere still reads as a stream up to the cut.

Schemas and channels go at top level in the data section, written at once, so they
precede every chunk that uses them.
"""
from __future__ import annotations

import struct
import sys
import time
import zlib
from array import array

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd,
                          Footer, Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.writer import MCAP0_MAGIC

__all__ = ["McapFile", "MCAP0_MAGIC"]

_MSG = struct.Struct("<BQHIQQ")          # opcode, record length, channel, sequence, log, publish
_MSG_OVERHEAD = _MSG.size                # 31 bytes before the data
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, usize, crc, len("zstd")
_IDX_HEAD = struct.Struct("<BQHI")       # opcode, length, channel, records byte length
_LITTLE = sys.byteorder == "little"


class McapFile:
    """Write one MCAP file. Not thread-safe; used by the writer process only."""

    def __init__(self, path, *, chunk_bytes: int = 1 << 20, zstd_level: int = 1,
                 profile: str = "", library: str = "empact-rig"):
        self.path = str(path)
        self._f = open(self.path, "wb")
        self._pos = 0
        self._crc = 0
        self.chunk_bytes = int(chunk_bytes)
        self._cctx = zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: dict[tuple, Schema] = {}
        self._channels: list[Channel] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._msg_counts: dict[int, int] = {}
        self.message_count = 0
        self._t_start: int | None = None
        self._t_end = 0
        # the open chunk
        self._parts: list[bytes] = []
        self._size = 0
        self._index: list[array | None] = [None]      # by channel id: (t, offset) pairs
        self.chunk_t0: int | None = None               # first log time in the open chunk
        self.chunk_wall0 = 0.0                         # monotonic s when it opened
        self.finished = False
        self._write(MCAP0_MAGIC)
        self._write_record(Header(profile=profile, library=library))
        self._f.flush()

    # -- low level ------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def _write_record(self, record) -> int:
        """Write one non-message record at top level; return its offset."""
        rb = RecordBuilder()
        record.write(rb)
        offset = self._pos
        self._write(rb.end())
        return offset

    # -- schema, channels, attachments, metadata ---------------------------------------
    def add_schema(self, name: str, data: bytes, encoding: str = "jsonschema") -> int:
        key = (name, encoding, data)
        if key in self._schemas:
            return self._schemas[key].id
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas[key] = schema
        self._write_record(schema)
        self._f.flush()
        return schema.id

    def add_channel(self, channel_id: int, topic: str, schema_id: int,
                    message_encoding: str = "json", metadata: dict | None = None) -> None:
        """Channel ids are given by the caller (the tap numbers them 1, 2, ...)."""
        if channel_id != len(self._channels) + 1:
            raise ValueError(f"channel {topic!r}: id {channel_id}, expected "
                             f"{len(self._channels) + 1}")
        ch = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                     metadata=dict(metadata or {}), schema_id=schema_id)
        self._channels.append(ch)
        self._index.append(array("Q"))
        self._msg_counts[channel_id] = 0
        self._write_record(ch)
        self._f.flush()

    def add_attachment(self, name: str, media_type: str, data: bytes,
                       log_time: int = 0, create_time: int = 0) -> None:
        rec = Attachment(create_time=create_time, log_time=log_time, name=name,
                         media_type=media_type, data=bytes(data))
        start = self._pos
        self._write_record(rec)
        self._attachment_indexes.append(AttachmentIndex(
            offset=start, length=self._pos - start, log_time=log_time,
            create_time=create_time, data_size=len(rec.data), name=name,
            media_type=media_type))
        self._f.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        start = self._pos
        self._write_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=start, length=self._pos - start,
                                                    name=name))
        self._f.flush()

    # -- messages -------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes) -> None:
        """One message into the open chunk (the writer's hot loop inlines this)."""
        if self.chunk_t0 is None:
            self.chunk_t0, self.chunk_wall0 = log_time, time.monotonic()
        n = len(data)
        self._parts.append(_MSG.pack(Opcode.MESSAGE, 22 + n, channel_id, 0, log_time, log_time))
        self._parts.append(data)
        ix = self._index[channel_id]
        ix.append(log_time)
        ix.append(self._size)
        self._size += _MSG_OVERHEAD + n

    def add_formatted(self, batch, fast, safe) -> tuple[int, int]:
        """Format and add a batch of (channel_id, log_time_ns, values) with the
        per-channel formatters ``fast[id]`` / ``safe[id]`` (see schema.make_formatter).
        Returns (values replaced by null, messages dropped: unknown channel or bad time)."""
        if not batch:
            return 0, 0
        if self.chunk_t0 is None:
            self.chunk_t0, self.chunk_wall0 = batch[0][1], time.monotonic()
        parts = self._parts
        app = parts.append
        index = self._index
        pack = _MSG.pack
        off = self._size
        bad = dropped = 0
        for cid, t, v in batch:
            try:
                d = fast[cid](v)
            except Exception:              # noqa: BLE001 - any odd value: the safe path
                d = None
            try:
                if d is None:
                    d, b = safe[cid](v)
                    bad += b
                n = len(d)
                app(pack(5, 22 + n, cid, 0, t, t))
            except Exception:              # noqa: BLE001 - bad time, channel or value
                try:
                    t = max(0, int(t))
                    if d is None or not 0 < cid < len(index):
                        raise IndexError
                    n = len(d)
                    app(pack(5, 22 + n, cid, 0, t, t))
                except Exception:          # noqa: BLE001 - never lose the writer over one
                    dropped += 1
                    continue
            app(d)
            ix = index[cid]
            ix.append(t)
            ix.append(off)
            off += 31 + n
        self._size = off
        return bad, dropped

    @property
    def chunk_size(self) -> int:
        return self._size

    def close_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes, then flush the
        file to the OS: everything added so far survives a SIGKILL of this process."""
        if not self._parts:
            return
        data = b"".join(self._parts)
        usize = len(data)
        crc = zlib.crc32(data)
        comp = self._cctx.compress(data)
        self._parts.clear()
        self._size = 0
        t_min, t_max = None, 0
        live = []
        for cid in range(1, len(self._index)):
            ix = self._index[cid]
            if ix:
                times = ix[0::2]
                lo, hi = min(times), max(times)
                t_min = lo if t_min is None or lo < t_min else t_min
                t_max = hi if hi > t_max else t_max
                live.append(cid)
        chunk_start = self._pos
        rec_len = 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(comp)
        self._write(_CHUNK_HEAD.pack(Opcode.CHUNK, rec_len, t_min, t_max, usize, crc, 4)
                    + b"zstd" + struct.pack("<Q", len(comp)))
        self._write(comp)
        chunk_len = self._pos - chunk_start
        idx_start = self._pos
        offsets = {}
        out = []
        for cid in live:
            ix = self._index[cid]
            if not _LITTLE:
                ix.byteswap()
            body = ix.tobytes()
            offsets[cid] = self._pos + sum(len(b) for b in out)
            out.append(_IDX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), cid, len(body)) + body)
            count = len(ix) // 2
            self._msg_counts[cid] += count
            self.message_count += count
            self._index[cid] = array("Q")
        self._write(b"".join(out))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t_min, message_end_time=t_max, chunk_start_offset=chunk_start,
            chunk_length=chunk_len, message_index_offsets=offsets,
            message_index_length=self._pos - idx_start, compression="zstd",
            compressed_size=len(comp), uncompressed_size=usize))
        if self._t_start is None or t_min < self._t_start:
            self._t_start = t_min
        self._t_end = max(self._t_end, t_max)
        self.chunk_t0 = None
        self._f.flush()

    # -- the end ----------------------------------------------------------------------
    def finish(self) -> dict:
        """Close the chunk, write DataEnd, the summary (schemas, channels, statistics,
        chunk/attachment/metadata indexes, summary offsets) and the footer."""
        if self.finished:
            return self.summary()
        self.close_chunk()
        self._write_record(DataEnd(data_section_crc=self._crc))
        summary_start = self._pos
        sb = RecordBuilder()
        offsets = []

        def group(opcode, records):
            start = sb.count
            for r in records:
                r.write(sb)
            if sb.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + start,
                                             group_length=sb.count - start))
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=len(self._attachment_indexes),
            channel_count=len(self._channels),
            channel_message_counts=dict(self._msg_counts),
            chunk_count=len(self._chunk_indexes),
            message_count=self.message_count,
            message_end_time=self._t_end,
            message_start_time=self._t_start or 0,
            metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), crc)
        self._write(summary)
        self._write_record(Footer(summary_start=summary_start,
                                  summary_offset_start=offset_start, summary_crc=crc))
        self._write(MCAP0_MAGIC)
        self._f.close()
        self.finished = True
        return self.summary()

    def abort(self) -> None:
        """Close the file without a summary (what is written still reads as a stream)."""
        if not self.finished:
            try:
                self._f.close()
            except OSError:
                pass
            self.finished = True

    def summary(self) -> dict:
        return {"messages": self.message_count + sum(len(ix) // 2 for ix in self._index if ix),
                "chunks": len(self._chunk_indexes), "channels": len(self._channels),
                "attachments": len(self._attachment_indexes),
                "metadata": len(self._metadata_indexes), "bytes": self._pos}
