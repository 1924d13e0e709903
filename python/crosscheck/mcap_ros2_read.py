#!/usr/bin/env python3
"""Reads an MCAP episode written by vca-record with the Python `mcap` and `mcap-ros2-support`
packages (PyPI), which nobody here wrote, and checks it against what the Rust test recorded.

Usage: mcap_ros2_read.py EPISODE.mcap EXPECTED.json

EXPECTED.json (written by recorder/tests/mcap_oracle.rs) holds:
  "messages": [{"topic", "type", "log_time", "publish_time", "value"}], in file order, where
              "value" is the message's fields as JSON (serde), and
  "metadata": {"vca_episode": {...}, "vca_idle": {...}}.

Checks: every message decodes with the ros2msg schema in the file (mcap_ros2's decoder);
topics, schema names, times and every decoded field equal the expected values (float32 after
rounding the expected value to float32, uint8[] as bytes, everything else exactly); every
channel carries `vca_protocol_version`; the metadata records are present and equal.
Prints the number of messages per channel. Exits non-zero on the first disagreement.
"""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


class Mismatch(Exception):
    pass


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def compare(got, want, path):
    if isinstance(want, dict):
        for key, w in want.items():
            if not hasattr(got, key):
                raise Mismatch(f"{path}.{key}: missing in the decoded message")
            compare(getattr(got, key), w, f"{path}.{key}")
    elif isinstance(want, list):
        if isinstance(got, (bytes, bytearray)):
            got = list(got)
        got = list(got)
        if len(got) != len(want):
            raise Mismatch(f"{path}: {len(got)} elements decoded, {len(want)} expected")
        for i, (g, w) in enumerate(zip(got, want)):
            compare(g, w, f"{path}[{i}]")
    elif isinstance(want, bool):
        if bool(got) != want:
            raise Mismatch(f"{path}: decoded {got!r}, expected {want!r}")
    elif isinstance(want, float):
        # float64 fields compare exactly; float32 ones after rounding the expected value.
        if not (float(got) == want or float(got) == f32(want)):
            raise Mismatch(f"{path}: decoded {got!r}, expected {want!r}")
    elif isinstance(want, int) and isinstance(got, float):
        if got != float(want) and got != f32(float(want)):
            raise Mismatch(f"{path}: decoded {got!r}, expected {want!r}")
    else:
        if got != want:
            raise Mismatch(f"{path}: decoded {got!r}, expected {want!r}")


def main():
    mcap_path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        expected = json.load(f)
    want_msgs = expected["messages"]
    counts = {}
    n = 0
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if n >= len(want_msgs):
                raise Mismatch(f"more messages than expected ({len(want_msgs)})")
            w = want_msgs[n]
            where = f"message {n} on {channel.topic}"
            if channel.topic != w["topic"]:
                raise Mismatch(f"{where}: expected topic {w['topic']}")
            if schema.name != w["type"] or schema.encoding != "ros2msg":
                raise Mismatch(f"{where}: schema {schema.name}/{schema.encoding}")
            if channel.message_encoding != "cdr":
                raise Mismatch(f"{where}: message encoding {channel.message_encoding}")
            if channel.metadata.get("vca_protocol_version") != str(expected["protocol_version"]):
                raise Mismatch(f"{where}: channel metadata {channel.metadata}")
            if message.log_time != w["log_time"] or message.publish_time != w["publish_time"]:
                raise Mismatch(
                    f"{where}: times {message.log_time}/{message.publish_time}, "
                    f"expected {w['log_time']}/{w['publish_time']}"
                )
            compare(decoded, w["value"], f"{where} ({w['type']})")
            key = f"{channel.topic} [{schema.name}]"
            counts[key] = counts.get(key, 0) + 1
            n += 1
        if n != len(want_msgs):
            raise Mismatch(f"{n} messages decoded, {len(want_msgs)} expected")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    for name, want in expected["metadata"].items():
        if metadata.get(name) != want:
            raise Mismatch(f"metadata {name}: {metadata.get(name)} expected {want}")
    for key in sorted(counts):
        print(f"{counts[key]:6d}  {key}")
    print(f"mcap {n} messages on {len(counts)} channels decoded and equal; metadata "
          f"{sorted(metadata)} equal")


if __name__ == "__main__":
    try:
        main()
    except Mismatch as e:
        print(f"MISMATCH: {e}", file=sys.stderr)
        sys.exit(1)
