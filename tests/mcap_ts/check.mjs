// Reads an MCAP log with the reference TypeScript reader (@mcap/core), twice: as a
// stream (every record, every CRC) and through its summary and indexes (the way
// Foxglove Studio and the mcap CLI open a file). Prints one JSON object with what each
// way found, for tests/test_log_standard.py to compare with the Python side.
// Usage: node check.mjs LOG.mcap
import { readFile, open } from "node:fs/promises";
import { McapStreamReader, McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";

const path = process.argv[2];
const decompressHandlers = { zstd: (buf) => decompress(buf) };
const out = { stream: {}, indexed: {}, errors: [] };

function bump(obj, key, n = 1) { obj[key] = (obj[key] ?? 0) + n; }

// 1. stream: every record in file order, CRCs validated
try {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  const s = { records: {}, messages: {}, bad_json: 0, channels: 0, attachments: [], metadata: [] };
  const topics = new Map();
  for (let rec; (rec = reader.nextRecord()); ) {
    bump(s.records, rec.type);
    if (rec.type === "Channel") { topics.set(rec.id, rec.topic); s.channels++; }
    else if (rec.type === "Message") {
      bump(s.messages, topics.get(rec.channelId) ?? `?${rec.channelId}`);
      try { JSON.parse(new TextDecoder().decode(rec.data)); } catch { s.bad_json++; }
    } else if (rec.type === "Attachment") s.attachments.push(rec.name);
    else if (rec.type === "Metadata") s.metadata.push(rec.name);
  }
  s.done = reader.done();
  s.bytes_left = reader.bytesRemaining();
  out.stream = s;
} catch (e) { out.errors.push(`stream: ${e.message}`); }

// 2. indexed: summary, chunk indexes, message indexes, statistics
try {
  const fh = await open(path, "r");
  const readable = {
    size: async () => BigInt((await fh.stat()).size),
    read: async (offset, size) => {
      const buf = new Uint8Array(Number(size));
      await fh.read(buf, 0, Number(size), Number(offset));
      return buf;
    },
  };
  const r = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const ix = { messages: {}, out_of_order: 0, chunks: r.chunkIndexes.length,
               attachments: [], metadata: [] };
  let last = -1n;
  for await (const m of r.readMessages({ validateCrcs: true })) {
    bump(ix.messages, r.channelsById.get(m.channelId).topic);
    if (m.logTime < last) ix.out_of_order++;
    last = m.logTime;
  }
  for await (const a of r.readAttachments({ validateCrcs: true })) ix.attachments.push(a.name);
  for await (const d of r.readMetadata()) ix.metadata.push(d.name);
  const st = r.statistics;
  if (st) {
    ix.statistics = { message_count: Number(st.messageCount), channel_count: st.channelCount,
                      chunk_count: st.chunkCount, attachment_count: st.attachmentCount,
                      metadata_count: st.metadataCount,
                      start: st.messageStartTime.toString(), end: st.messageEndTime.toString() };
    ix.statistics.per_topic = {};
    for (const [id, n] of st.channelMessageCounts)
      ix.statistics.per_topic[r.channelsById.get(id).topic] = Number(n);
  }
  ix.summary_offsets = [...r.summaryOffsetsByOpcode.keys()].sort((a, b) => a - b);
  ix.profile = r.header.profile;
  ix.library = r.header.library;
  out.indexed = ix;
  await fh.close();
} catch (e) { out.errors.push(`indexed: ${e.message}`); }

process.stdout.write(JSON.stringify(out) + "\n");
