"""Third-party check of a SEG-Parking recording: decodes every message with the PyPI
packages `mcap` (reader, summary, CRCs) and `mcap-ros2-support` (CDR decoding from the
ros2msg schemas in the file) and prints, as JSON:

    {"profile": "ros2", "decoded": {topic: count}, "no_schema": {topic: count},
     "first_stamp": {topic: [sec, nanosec]}, "summary_message_count": N}

Channels without a schema (unknown topics, `/_malformed/...`) cannot be decoded by
design and are counted under "no_schema". Any decoding error is fatal (exit 1).

Usage: read_mcap.py FILE.mcap
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path: str) -> int:
    factory = DecoderFactory()
    decoded: dict = {}
    no_schema: dict = {}
    first_stamp: dict = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            if schema is None:
                no_schema[topic] = no_schema.get(topic, 0) + 1
                continue
            decoder = factory.decoder_for(channel.message_encoding, schema)
            if decoder is None:
                print(f"no decoder for {topic} ({schema.name}, {schema.encoding})", file=sys.stderr)
                return 1
            msg = decoder(message.data)
            decoded[topic] = decoded.get(topic, 0) + 1
            if topic not in first_stamp:
                stamp = None
                if hasattr(msg, "header"):
                    stamp = msg.header.stamp
                elif hasattr(msg, "clock"):
                    stamp = msg.clock
                if stamp is not None:
                    first_stamp[topic] = [stamp.sec, stamp.nanosec]
    out = {
        "profile": header.profile,
        "decoded": decoded,
        "no_schema": no_schema,
        "first_stamp": first_stamp,
        "summary_message_count": summary.statistics.message_count if summary and summary.statistics else None,
    }
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
