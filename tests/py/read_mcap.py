#!/usr/bin/env python3
"""Decodes every message of every channel of an onav MCAP file with the independent readers
(Python `mcap` + `mcap-ros2-support`, no code of ours) and prints a JSON report on stdout.

Usage: read_mcap.py FILE [--stream] [--all]

  default   the seeking reader (`make_reader` on the file): needs a finished file (summary,
            footer); also reports metadata, attachments and the summary's message counts.
  --stream  `NonSeekingReader(..., log_time_order=False)`: streams records in file order, so an
            unfinished file gives every message of its closed chunks; the exception that ends
            the stream is reported in "error" instead of failing.
  --all     include every decoded message per channel under "messages".

Floats are printed as Python repr strings (shortest round-trip text) so the Rust side can
compare bits exactly.

"log_time_is_stamp": every message's log time (and publish time) is its payload's stamp plus
"log_time_offset", one offset for the whole file and every channel (the file's
`clock_offset_ns` metadata when it has it: Unix log times; 0 in files of before, whose log
times were the monotonic stamps themselves; in stream mode, the offset of the first message).

Report: {"mode", "error", "log_time_offset", "channels": {topic: {"schema", "schema_encoding",
"message_encoding", "count", "first", "last", "seq_gaps", "seq_restarts", "log_time_is_stamp",
["messages"]}}, "metadata": {name: {k: v}}, "attachments": [{"name", "media_type", "size"}],
"summary_counts": {topic: n}}
"""

import json
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

# The stamp field whose value must equal each message's log time, per schema.
STAMP_FIELD = {
    "onav_msgs/msg/MocapFrame": "publish_time_ns",
    "onav_msgs/msg/DriveCommand": "stamp_ns",
    "onav_msgs/msg/NavState": "stamp_ns",
    "onav_msgs/msg/TickTiming": "publish_ns",
    "onav_msgs/msg/TrialEvent": "stamp_ns",
    "onav_msgs/msg/SentCommand": "stamp_ns",
}


def plain(value):
    """A decoded ROS message as JSON-friendly data (floats as repr strings)."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "__slots__"):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if hasattr(value, "__dict__"):
        return {k: plain(v) for k, v in vars(value).items()}
    try:
        return [plain(v) for v in value]  # array.array
    except TypeError:
        return str(value)


def main(argv):
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    path = argv[1]
    stream = "--stream" in argv[2:]
    include_all = "--all" in argv[2:]
    report = {
        "mode": "stream" if stream else "seeking",
        "error": None,
        "channels": {},
        "metadata": {},
        "attachments": [],
        "summary_counts": {},
        "log_time_offset": None,
    }
    last_seq = {}
    offsets = {}  # topic -> set of (log_time - stamp), and publish == log
    with open(path, "rb") as f:
        if stream:
            reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
            messages = reader.iter_decoded_messages(log_time_order=False)
        else:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            messages = reader.iter_decoded_messages(log_time_order=False)
        try:
            for schema, channel, message, decoded in messages:
                entry = report["channels"].setdefault(
                    channel.topic,
                    {
                        "schema": schema.name if schema else None,
                        "schema_encoding": schema.encoding if schema else None,
                        "message_encoding": channel.message_encoding,
                        "count": 0,
                        "first": None,
                        "last": None,
                        "seq_gaps": 0,
                        "seq_restarts": 0,
                        "log_time_is_stamp": True,
                    },
                )
                value = plain(decoded)
                entry["count"] += 1
                if entry["first"] is None:
                    entry["first"] = value
                entry["last"] = value
                if include_all:
                    entry.setdefault("messages", []).append(value)
                stamp = STAMP_FIELD.get(entry["schema"])
                if stamp is not None:
                    offsets.setdefault(channel.topic, set()).add(
                        message.log_time - getattr(decoded, stamp)
                    )
                    if message.publish_time != message.log_time:
                        entry["log_time_is_stamp"] = False
                    key = (channel.topic, getattr(decoded, "origin", 0))
                    seq = decoded.seq
                    if key in last_seq:
                        if seq > last_seq[key] + 1:
                            entry["seq_gaps"] += seq - last_seq[key] - 1
                        elif seq <= last_seq[key]:
                            entry["seq_restarts"] += 1
                    last_seq[key] = seq
        except Exception as e:  # noqa: BLE001 - the report says what ended the stream
            if not stream:
                raise
            report["error"] = f"{type(e).__name__}: {e}"
        if not stream:
            for record in reader.iter_metadata():
                report["metadata"][record.name] = dict(record.metadata)
            for record in reader.iter_attachments():
                report["attachments"].append(
                    {
                        "name": record.name,
                        "media_type": record.media_type,
                        "size": len(record.data),
                    }
                )
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                for channel_id, n in summary.statistics.channel_message_counts.items():
                    report["summary_counts"][summary.channels[channel_id].topic] = n
    onav = report["metadata"].get("onav", {})
    if "clock_offset_ns" in onav:
        offset = int(onav["clock_offset_ns"])
    elif stream and offsets:
        offset = min(min(v) for v in offsets.values())
    else:
        offset = 0
    report["log_time_offset"] = offset
    for topic, seen in offsets.items():
        if seen != {offset}:
            report["channels"][topic]["log_time_is_stamp"] = False
    json.dump(report, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
