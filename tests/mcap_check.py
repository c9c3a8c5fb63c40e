#!/usr/bin/env python3
"""Read a sead MCAP recording with the independent `mcap` Python package and check what it holds.

  mcap_check.py finished FILE.mcap CONFIG.toml STATUS_BEFORE.json STATUS_AFTER.json
      a recording stopped with `record stop`: summary (channels, schemas, statistics), every message
      decoded, telemetry count = the cycles recorded, the commands sent meanwhile, the configuration.
  mcap_check.py killed FILE.mcap CONFIG.toml MIN_SAMPLES
      a recording cut by SIGKILL: no summary; read front to back (the non-seeking stream path) up to
      the last complete chunk, which must hold at least MIN_SAMPLES contiguous telemetry messages.

Prints one line of figures; exits non-zero naming the first check that failed.
"""

import hashlib
import io
import json
import math
import os
import sys
import tomllib

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema

TELEMETRY = "/sead/axis0/telemetry"
# The raw CAN frames both ways (bus 0, the only one of config/sim.toml).
FRAMES = "/sead/can0/frames"
# Exact replay's records (`sea-sim replay`): CBOR, schemaless; counted here, decoded by the replay.
INPUTS = "/sead/axis0/inputs"
REPLAY = {INPUTS, "/sead/applied", "/sead/snapshot"}
TOPICS = {
    TELEMETRY: "sead.Telemetry",
    "/sead/status": "sead.Status",
    "/sead/log": "foxglove.Log",
    "/sead/commands": "sead.Command",
    FRAMES: "sead.CanFrame",
}
STATES = {"disabled", "enabled", "fault"}
MODES = {"tracking", "zero-force", "impedance"}


def fail(what):
    print(f"FAIL: {what}")
    sys.exit(1)


def check(ok, what):
    if not ok:
        fail(what)


def sane_telemetry(msgs, config_path, steady_until=None):
    """Telemetry fields decoded and plausible; cycles contiguous; time steps of one period."""
    limits = tomllib.load(open(config_path, "rb"))["limits"]
    force_limit, torque_limit = limits["force_n"], limits["torque_nm"] + 1e-9
    cycles = [m["cycle"] for m in msgs]
    check(all(b - a == 1 for a, b in zip(cycles, cycles[1:])), "telemetry cycles contiguous")
    # One 1 ms period per cycle, more where the loop skipped periods it overran (counted in status).
    periods = [(b["t_s"] - a["t_s"]) / 1e-3 for a, b in zip(msgs, msgs[1:])]
    check(all(p > 0.999 and abs(p - round(p)) < 1e-3 for p in periods),
          "t_s advances by whole 1 ms periods")
    for m in msgs:
        check(m["axis"] == 0, "axis 0")
        check(m["state"] in STATES and m["mode"] in MODES, f"state/mode names: {m}")
        check((m["fault"] is None) == (m["state"] != "fault"), f"fault named iff in fault: {m}")
        for k in ("ref_n", "force_n", "cmd_nm", "d_hat", "alpha_hat"):
            check(m[k] is None or isinstance(m[k], (int, float)), f"{k} is a number")
        check(abs(m["force_n"]) < force_limit and abs(m["cmd_nm"]) <= torque_limit, f"in range: {m}")
        check(m["wake_latency_ns"] >= 0 and m["compute_ns"] > 0, "latencies")
    # Tracking before any command (the hand-overs after one are not steady).
    enabled = [m for m in msgs if m["state"] == "enabled" and m["mode"] == "tracking"
               and (steady_until is None or m["cycle"] < steady_until)]
    check(len(enabled) > 1000, "tracking while enabled for more than a second")
    check(max(abs(m["ref_n"]) for m in enabled) > 10.0, "the sine reference is in the telemetry")
    err = math.sqrt(sum((m["ref_n"] - m["force_n"]) ** 2 for m in enabled) / len(enabled))
    check(err < 5.0, f"force follows the reference (RMSE {err:.2f} N)")
    check(all(m["alpha_hat"] > 0 for m in enabled), "alpha_hat positive")
    return err


def check_frames(frames, tel, config_path):
    """The raw frames: a SYNC sent in every recorded cycle, the drive's RPDO1 out and its TPDO1 back in
    every cycle the drive was enabled, the sensor board's frame in every cycle the telemetry calls fresh;
    each frame after its cycle's grid time. Returns the frames per cycle."""
    config = tomllib.load(open(config_path, "rb"))
    node = config.get("drive", {}).get("node_id", 1)
    sensor = config.get("sensor", {}).get("frame_id", 0x120)
    for f in frames:
        check(f["dir"] in ("tx", "rx") and all(c in "0123456789abcdef" for c in f["data"])
              and len(f["data"]) <= 16, f"frame fields: {f}")
    by_cycle = {}
    for f in frames:
        if f["id"] is not None:
            by_cycle.setdefault(f["cycle"], []).append((f["dir"], f["id"], f["t_s"]))
    first = tel[0]["cycle"]
    check(min(by_cycle) >= first, "no frame before the first recorded cycle")
    for m in tel:
        got = by_cycle.get(m["cycle"], [])
        ids = [(d, i) for d, i, _t in got]
        check(ids.count(("tx", 0x80)) == 1, f"cycle {m['cycle']}: one SYNC sent ({ids})")
        if m["state"] == "enabled":
            check(("tx", 0x200 + node) in ids and ("rx", 0x180 + node) in ids,
                  f"cycle {m['cycle']}, enabled: RPDO1 out and TPDO1 back ({ids})")
        if m["sensor_fresh"]:
            check(("rx", sensor) in ids, f"cycle {m['cycle']}: fresh sensor sample, its frame ({ids})")
        check(all(t >= m["t_s"] for _d, _i, t in got), f"cycle {m['cycle']}: frames after its grid time")
    return len(frames) / len(tel)


def check_config(config_meta, attachments, config_path):
    text = open(config_path, "rb").read()
    check(config_meta.get("sha256") == hashlib.sha256(text).hexdigest(), "config sha256 = sha256(file)")
    check(any(a.data == text and a.media_type == "application/toml" for a in attachments),
          "the configuration text is attached")


def finished(path, config_path, before_path, after_path):
    before = json.load(open(before_path))
    after = json.load(open(after_path))
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        check(summary is not None, "a finished recording has a summary")
        listed = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()
                  if c.topic not in REPLAY}
        replay = {c.topic: c for c in summary.channels.values() if c.topic in REPLAY}
        check(set(replay) == REPLAY, f"replay channels listed: {sorted(replay)}")
        for c in replay.values():
            check(c.message_encoding == "cbor" and c.schema_id == 0, f"{c.topic} is schemaless CBOR")
        check(set(listed) == set(TOPICS), f"channels listed: {sorted(listed)}")
        for topic, schema in listed.items():
            check(schema.name == TOPICS[topic] and schema.encoding == "jsonschema",
                  f"{topic}: schema {schema.name} ({schema.encoding})")
            json.loads(schema.data)
        for c in summary.channels.values():
            check(c.topic in REPLAY or c.message_encoding == "json", f"{c.topic} is JSON")
        ids = {c.topic: c.id for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        check(all(ci.compression == "lz4" for ci in summary.chunk_indexes), "chunks are lz4")
        spans = [(ci.message_end_time - ci.message_start_time) / 1e9 for ci in summary.chunk_indexes]
        check(max(spans) <= 1.01, f"chunks span at most ~1 s (longest {max(spans):.3f} s)")
        by_topic = {t: [] for t in list(TOPICS) + sorted(REPLAY)}
        for _schema, channel, message in reader.iter_messages():
            if channel.topic in REPLAY:
                by_topic[channel.topic].append(message.data)
            else:
                by_topic[channel.topic].append(json.loads(message.data))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
    tel = by_topic[TELEMETRY]
    rec = metadata.get("sead.recording")
    check(rec is not None, "the recording's counts (sead.recording metadata)")
    n = len(tel)
    check(counts[ids[TELEMETRY]] == n, "summary statistics count = messages read")
    check(int(rec["telemetry_messages"]) == n, f"reported count {rec['telemetry_messages']} = {n} read")
    check(int(rec["dropped_samples"]) == 0, "no samples dropped")
    first, last = tel[0]["cycle"], tel[-1]["cycle"]
    check(int(rec["first_cycle"]) == first and int(rec["last_cycle"]) == last, "first/last cycle")
    check(last - first + 1 == n, f"telemetry count {n} = cycles recorded {last - first + 1}")
    check(len(by_topic[INPUTS]) == n, f"one replay record per telemetry message ({len(by_topic[INPUTS])})")
    check(len(by_topic["/sead/snapshot"]) == 1, "one loop snapshot")
    check("version" in metadata.get("sead.build", {}), "the build is recorded (sead.build)")
    check(before["cycles"] <= first and last < after["cycles"],
          f"recorded cycles {first}..{last} inside the status cycles {before['cycles']}..{after['cycles']}")
    check(9000 <= n <= 12000, f"about 10 s at 1 kHz ({n})")
    cmds = by_topic["/sead/commands"]
    rmse = sane_telemetry(tel, config_path, min(c["queued_cycle"] for c in cmds))
    logs = by_topic["/sead/log"]
    check(logs and "recording starts" in logs[0]["message"], "the log starts with the recording")
    check(all({"timestamp", "level", "message", "name"} <= set(l) for l in logs), "foxglove.Log shape")
    check(any("zero-force" in l["message"] for l in logs), "the mode change is logged")
    check(any(l["message"].split(": ", 1)[-1].startswith("disabled") for l in logs),
          "the disable is logged")
    sent = [c["request"].get("cmd") for c in cmds]
    check(sent == ["gains", "mode", "mode", "disable", "enable"], f"commands recorded: {sent}")
    for c in cmds:
        check(c["ok"] and first <= c["queued_cycle"] <= c["reply_cycle"] <= last,
              f"command bracketed by cycles inside the recording: {c}")
    gains = next(c for c in cmds if c["request"]["cmd"] == "gains")
    check(gains["request"].get("wc") == 12.0, "the command's arguments are kept")
    per_cycle = check_frames(by_topic[FRAMES], tel, config_path)
    check(int(rec["frames"]) == len(by_topic[FRAMES]) and int(rec["dropped_frames"]) == 0,
          f"frames counted {rec['frames']} = {len(by_topic[FRAMES])} read, none dropped")
    status = by_topic["/sead/status"]
    check(len(status) >= 50, f"status at a low rate ({len(status)} in 10 s)")
    check(all(a["cycles"] <= b["cycles"] for a, b in zip(status, status[1:])), "status cycles grow")
    check_config(metadata.get("sead.config", {}), attachments, config_path)
    size = os.path.getsize(path)
    dur = (last - first + 1) / 1000.0
    print(f"finished: {n} telemetry messages = cycles {first}..{last}; {len(status)} status, "
          f"{len(logs)} log, {len(cmds)} commands, {len(by_topic[FRAMES])} CAN frames "
          f"({per_cycle:.2f} per cycle); {len(summary.chunk_indexes)} chunks; "
          f"{size} bytes = {size / dur / 1e3:.1f} kB/s (replay inputs uncompressed "
          f"{sum(len(d) for d in by_topic[INPUTS]) / dur / 1e3:.1f} kB/s); force RMSE {rmse:.2f} N")


def killed(path, config_path, min_samples):
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except McapError:
            summary = None
        check(summary is None, "a recording cut by SIGKILL has no summary")
    tel, frames, metadata, attachments = [], [], {}, []
    channels = {}
    cut = None
    data = open(path, "rb").read()
    try:
        for r in StreamReader(io.BytesIO(data), skip_magic=False).records:
            if isinstance(r, Channel):
                channels[r.id] = r.topic
            elif isinstance(r, Message) and channels.get(r.channel_id) == TELEMETRY:
                tel.append(json.loads(r.data))
            elif isinstance(r, Message) and channels.get(r.channel_id) == FRAMES:
                frames.append(json.loads(r.data))
            elif isinstance(r, Metadata):
                metadata[r.name] = r.metadata
            elif isinstance(r, Attachment):
                attachments.append(r)
    except (McapError, EOFError, ValueError) as e:
        cut = type(e).__name__
    check(cut is not None, "the stream ends where the file was cut")
    check(len(tel) >= min_samples, f"{len(tel)} telemetry messages readable, want >= {min_samples}")
    check(set(channels.values()) == set(TOPICS) | REPLAY, "channels readable from the stream")
    sane_telemetry(tel, config_path)
    # The raw frames of the readable cycles are readable too (those of the last readable cycles may be in
    # the chunk that was cut).
    check_frames([f for f in frames if f["cycle"] <= tel[-1]["cycle"] - 100],
                 [m for m in tel if m["cycle"] <= tel[-1]["cycle"] - 100], config_path)
    check("sead.recording" not in metadata, "no closing counts: the recording never finished")
    check_config(metadata.get("sead.config", {}), attachments, config_path)
    # The non-seeking reader of the same package sees the same messages up to the cut.
    seen = 0
    try:
        reader = NonSeekingReader(io.BytesIO(data))
        for _s, _c, _m in reader.iter_messages(topics=[TELEMETRY], log_time_order=False):
            seen += 1
    except (McapError, EOFError, ValueError):
        pass
    check(seen == len(tel), f"NonSeekingReader read {seen}, the stream {len(tel)}")
    print(f"killed: {len(tel)} telemetry messages and {len(frames)} CAN frames readable "
          f"(cycles {tel[0]['cycle']}..{tel[-1]['cycle']}), "
          f"{len(data)} bytes, stream ended with {cut}")


if __name__ == "__main__":
    kind = sys.argv[1] if len(sys.argv) > 1 else ""
    if kind == "finished" and len(sys.argv) == 6:
        finished(*sys.argv[2:6])
    elif kind == "killed" and len(sys.argv) == 5:
        killed(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        print(__doc__)
        sys.exit(2)
