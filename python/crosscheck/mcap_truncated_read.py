#!/usr/bin/env python3
"""Reads an MCAP episode cut short by a crash (no summary, no footer) with the Python `mcap`
stream reader (PyPI), decoding every message with `mcap-ros2-support`, up to the first record
that is cut off.

Usage: mcap_truncated_read.py EPISODE.mcap.part

Prints `messages N`, then `stopped: REASON` (or `stopped: none` for a complete file), then for
each message of type vca_msgs/msg/Proprio its `t_obs` on one line `t_obs A B C ...`, so that
recorder/tests/crash.rs can compare them with what the Rust tolerant reader recovered.
"""

import sys

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


def main():
    factory = DecoderFactory()
    schemas, channels, decoders = {}, {}, {}
    n = 0
    t_obs = []
    stopped = "none"
    try:
        with open(sys.argv[1], "rb") as f:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    channel = channels[rec.channel_id]
                    schema = schemas[channel.schema_id]
                    if channel.id not in decoders:
                        decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    decoded = decoders[channel.id](rec.data)
                    if schema.name == "vca_msgs/msg/Proprio":
                        t_obs.append(decoded.t_obs)
                    n += 1
    except Exception as e:  # the cut: EndOfFile or a record that does not parse
        stopped = f"{type(e).__name__} {e}".strip()
    print(f"messages {n}")
    print(f"stopped: {stopped}")
    print("t_obs " + " ".join(str(t) for t in t_obs))


if __name__ == "__main__":
    main()
