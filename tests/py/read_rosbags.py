#!/usr/bin/env python3
"""Decodes every message of an onav MCAP file with `rosbags` (a second independent reader, with
its own ros2msg parser and CDR deserialiser: no code of ours, nor of the `mcap` packages) and
prints a JSON report on stdout.

Usage: read_rosbags.py FILE

The message types are taken from the file's own schemas (rosbags' AnyReader registers them
from the MCAP schema records), on top of the ROS 2 Humble type store for the standard types.

Report: {"channels": {topic: {"msgtype", "count", "first", "last", "log_times_ascending"}}}
with floats as Python repr strings (shortest round-trip text), so the Rust side compares bits.
"""

import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def plain(value):
    """A deserialised message as JSON-friendly data (floats as repr strings; constants left out)."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if hasattr(value, "__dataclass_fields__"):
        return {
            name: plain(getattr(value, name))
            for name in value.__dataclass_fields__
            if not name.isupper() and not name.startswith("__")
        }
    try:
        return [plain(v) for v in value]  # lists and numpy arrays
    except TypeError:
        return str(value)


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    channels = {}
    last_time = {}
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([Path(argv[1])], default_typestore=store) as reader:
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            ch = channels.setdefault(
                conn.topic,
                {"msgtype": conn.msgtype, "count": 0, "log_times_ascending": True},
            )
            ch["count"] += 1
            if ch["count"] == 1:
                ch["first"] = plain(msg)
            ch["last"] = plain(msg)
            if log_time < last_time.get(conn.topic, 0):
                ch["log_times_ascending"] = False
            last_time[conn.topic] = log_time
    json.dump({"channels": channels}, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
