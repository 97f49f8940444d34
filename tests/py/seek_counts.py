#!/usr/bin/env python3
"""Opens an MCAP file with Python mcap's seeking reader (make_reader: it needs the summary and
footer of a finished file), decodes every message with mcap-ros2-support, and prints
{"decoded": {topic: n}, "summary": {topic: n}} as JSON."""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        counts = {}
        if summary is not None and summary.statistics is not None:
            for cid, n in summary.statistics.channel_message_counts.items():
                counts[summary.channels[cid].topic] = n
        decoded = {}
        for _schema, channel, _message, _ros in reader.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    print(json.dumps({"decoded": decoded, "summary": counts}))


if __name__ == "__main__":
    main(sys.argv[1])
