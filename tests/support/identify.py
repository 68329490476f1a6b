"""Shared helpers of the identification tests (no tests here): logs of the simulated rig
made with perturbed plant parameters (overlays written here, not shipped), once per
test session, and copies of logs with topics, fields or attachments changed (a real
rig's log has no /plant/truth)."""
from __future__ import annotations

import json
from pathlib import Path

from plant.params import entries, load_params, overlay_text

SEQUENCE = Path(__file__).resolve().parents[1] / "sequences" / "identify_short.yaml"


def traction_scaled(factor: float) -> dict:
    """Overlay items: every traction curve's mu (mu_max and mu_inf) times ``factor``."""
    p = load_params()
    keys = [("traction", "curves", c.name, k) for c in p.traction.curves
            for k in ("mu_max", "mu_inf")]
    return _scaled(p, keys, factor)


def spindles_load_scaled(factor: float) -> dict:
    """Overlay items: both spindles' load-dependent friction load_c times ``factor``, and
    their static load_s with it (it must stay at least load_c)."""
    p = load_params()
    keys = [("friction", "elements", e, k) for e in ("spindle_p", "spindle_s")
            for k in ("load_c", "load_s")]
    return _scaled(p, keys, factor)


def _scaled(p, keys: list, factor: float) -> dict:
    old = entries(p, keys)
    return {k: dict(old[k], value=old[k]["value"] * factor, source="estimate",
                    note=f"test: x {factor:g}") for k in keys}


def identify_log(tmp_path_factory, name: str, items: dict | None = None) -> Path:
    """The session's log ``name`` of tests/sequences/identify_short.yaml on the simulated
    rig with the overlay ``items`` (None: the shipped parameters), /plant/truth removed
    (as from a real rig): made once, reused by every test file."""
    base = tmp_path_factory.getbasetemp() / "identify-logs"
    log = base / f"{name}.mcap"
    if not log.exists():
        from rig.session import Session
        base.mkdir(exist_ok=True)
        params = None
        if items:
            params = base / f"{name}.params.yaml"
            params.write_text(overlay_text("default", items, note=f"test log {name}"),
                              encoding="utf-8")
        part = base / f"{name}.sim.mcap"
        res = Session(str(SEQUENCE), fast=True, log=part,
                      params=str(params) if params else None).run()
        assert res.ok, res.reason
        log_copy(part, log, drop_topics=("/plant/truth",))
    return log


def truth_of(tmp_path_factory, name: str) -> Path:
    """The log ``name`` as the simulator wrote it, /plant/truth in (for reporting only)."""
    return tmp_path_factory.getbasetemp() / "identify-logs" / f"{name}.sim.mcap"


def log_copy(src: Path, dst: Path, drop_topics=(), drop_fields: dict | None = None,
             attachments: dict | None = None, drop_between: tuple | None = None) -> Path:
    """A copy of an MCAP log without ``drop_topics``, with the fields ``drop_fields``
    {topic: (field, ...)} removed from its messages and attachments replaced by
    ``attachments`` {name: text}; ``drop_between`` (a, b) [s]: no message of any topic
    logged from a to b after the first /rig/sensors (the rig stalled: it measured, sent
    and logged nothing)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    drop_fields = drop_fields or {}
    attachments = attachments or {}
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        gap = None
        if drop_between is not None:
            t0 = next(m.log_time for _, _, m in reader.iter_messages(topics=["/rig/sensors"]))
            gap = tuple(t0 + round(s * 1e9) for s in drop_between)
            f_in.seek(0)
            reader = make_reader(f_in)
        w = Writer(f_out)
        w.start(profile=reader.get_header().profile, library=reader.get_header().library)
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.topic in drop_topics:
                continue
            if gap is not None and gap[0] <= msg.log_time < gap[1]:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                       schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic,
                                                          channel.message_encoding,
                                                          schemas[schema.id],
                                                          dict(channel.metadata))
            data = msg.data
            if channel.topic in drop_fields:
                m = json.loads(data)
                for k in drop_fields[channel.topic]:
                    m.pop(k, None)
                data = json.dumps(m).encode()
            w.add_message(channels[channel.id], msg.log_time, data, msg.publish_time,
                          msg.sequence)
        f_in.seek(0)
        reader = make_reader(f_in)
        for a in reader.iter_attachments():
            data = attachments[a.name].encode() if a.name in attachments else a.data
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, data)
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        w.finish()
    return dst
