"""Compare two MCAP logs record by record: the evidence that a change left a run alone.

    python3 tools/compare_logs.py [--except-attachment NAME] A.mcap B.mcap [A2 B2 ...]

Equal means: the same channels that carry messages (topic, schema name and text,
encodings; a channel declared without a message is no difference), the same messages in
the same order (channel topic, log time, publish time, payload bytes), the
same attachments (name, media type, data) and the same metadata records apart from the
wall-clock start (``started_utc``); ``--except-attachment NAME`` leaves that attachment
out (a change of the file itself, e.g. of the DBC, said so in the commit). Exit 0 when
every pair is equal, 1 otherwise, with the first difference of each pair on one line.
"""
from __future__ import annotations

import sys

from mcap.reader import make_reader

WALL_CLOCK_KEYS = {"started_utc"}


def _records(path: str, skip=()):
    with open(path, "rb") as f:
        reader = make_reader(f)
        chans = {}
        msgs = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            key = (channel.topic, schema.name if schema else "", bytes(schema.data) if schema
                   else b"", channel.message_encoding)
            chans.setdefault(channel.id, key)
            msgs.append((channel.topic, message.log_time, message.publish_time,
                         bytes(message.data)))
        f.seek(0)
        atts = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()
                if a.name not in skip]
        f.seek(0)
        meta = [(m.name, {k: v for k, v in m.metadata.items() if k not in WALL_CLOCK_KEYS})
                for m in reader.iter_metadata()]
    used = {m[0] for m in msgs}
    return sorted(v for v in chans.values() if v[0] in used), msgs, atts, meta


def first_difference(a: str, b: str, skip=()) -> str | None:
    ca, ma, aa, xa = _records(a, skip)
    cb, mb, ab, xb = _records(b, skip)
    if ca != cb:
        return "channels differ"
    for i, (x, y) in enumerate(zip(ma, mb)):
        if x != y:
            return f"message {i} differs: {x[:3]} {x[3][:80]!r} vs {y[:3]} {y[3][:80]!r}"
    if len(ma) != len(mb):
        return f"{len(ma)} vs {len(mb)} messages"
    if aa != ab:
        return "attachments differ: " + ", ".join(
            n for (n, _, d), (_, _, e) in zip(aa, ab) if d != e)
    if xa != xb:
        return "metadata differ"
    return None


def main(argv: list[str]) -> int:
    skip = set()
    while argv[:1] == ["--except-attachment"] and len(argv) > 1:
        skip.add(argv[1])
        argv = argv[2:]
    if len(argv) < 2 or len(argv) % 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    bad = 0
    for a, b in zip(argv[::2], argv[1::2]):
        diff = first_difference(a, b, skip)
        n = len(_records(a)[1])
        print(f"{'equal' if diff is None else 'DIFFERENT'}: {a} {b} ({n} messages)"
              + ("" if diff is None else f": {diff}"))
        bad += diff is not None
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
