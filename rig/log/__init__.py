"""MCAP logging off the real-time loop: ``LogTap`` (loop side: a tuple appended per
message, encoded at the handover (rig/log/wire.py); `rig bench log` gives both costs, ``tap_put_us`` and
``tap_handover_us_per_msg``), a writer process (JSON, zstd chunks, summary), and a
tolerant reader.

Channels, fields and units are documented in docs/log-channels.md.
"""
from rig.log.reader import (Attachment, LogProblem, LogReader, read_attachments,
                            read_log, read_metadata)
from rig.log.schema import CAN_FIELDS, Field
from rig.log.tap import LogChannel, LogTap

__all__ = ["LogTap", "LogChannel", "CAN_FIELDS", "Field", "read_log", "read_attachments",
           "read_metadata", "LogReader", "LogProblem", "Attachment"]
