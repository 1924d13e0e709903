#!/usr/bin/env python3
"""Independent check of vca-protocol's CDR codec with `rosbags`, an implementation nobody here wrote.

Called by protocol/tests/rosbags_crosscheck.rs with a fixture folder the Rust side wrote:
manifest.json lists, for every message type, its type name, the ros2msg schema text the Rust
crate exports, the file of its CDR bytes and its field values as JSON. For each entry this script

1. registers the type in an EMPTY rosbags typestore from the exported schema text alone (so the
   schema itself is under test: a wrong or incomplete definition fails here);
2. deserializes the Rust bytes with rosbags and compares every field with the JSON values
   (float32 compared after rounding to float32, everything else exactly);
3. re-serializes rosbags' message and requires the identical bytes (layout, padding, alignment);
4. builds the message anew from the JSON values, serializes it with rosbags and writes the bytes
   to `<name>.rosbags.cdr`, which the Rust test then decodes with vca-protocol (the other way).

It also checks that our sensor_msgs/std_msgs/builtin_interfaces definitions are field for field
the ones ROS 2 ships (rosbags' ROS2_HUMBLE and ROS2_JAZZY stores).
Exit status 0 when everything agrees; otherwise it prints each disagreement and exits 1.
"""

import json
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}

# Node kinds of rosbags' fielddefs: 1 base, 2 named (nested) type, 3 fixed array, 4 sequence.
BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4


class Mismatch(Exception):
    pass


def compare_base(kind, got, want, path):
    if kind == "float32":
        if np.float32(got) != np.float32(want):
            raise Mismatch(f"{path}: rosbags read {got!r}, Rust wrote {want!r}")
    elif kind == "float64":
        if float(got) != float(want):
            raise Mismatch(f"{path}: rosbags read {got!r}, Rust wrote {want!r}")
    elif kind == "string":
        if got != want:
            raise Mismatch(f"{path}: rosbags read {got!r}, Rust wrote {want!r}")
    elif kind == "bool":
        if bool(got) != bool(want) or not isinstance(want, bool):
            raise Mismatch(f"{path}: rosbags read {got!r}, Rust wrote {want!r}")
    else:
        if int(got) != int(want):
            raise Mismatch(f"{path}: rosbags read {got!r}, Rust wrote {want!r}")


def compare(store, node, got, want, path):
    kind, detail = node
    if kind == BASE:
        compare_base(detail[0], got, want, path)
    elif kind == NAME:
        compare_msg(store, detail, got, want, path)
    elif kind in (ARRAY, SEQUENCE):
        inner, size = detail
        if len(got) != len(want):
            raise Mismatch(f"{path}: rosbags read {len(got)} elements, Rust wrote {len(want)}")
        if kind == ARRAY and len(got) != size:
            raise Mismatch(f"{path}: fixed array of {size} has {len(got)} elements")
        for i, (g, w) in enumerate(zip(got, want)):
            compare(store, inner, g, w, f"{path}[{i}]")
    else:
        raise Mismatch(f"{path}: unknown node kind {kind}")


def compare_msg(store, typename, got, want, path):
    _consts, fields = store.fielddefs[typename]
    names = [f for f, _ in fields]
    if sorted(names) != sorted(want.keys()):
        raise Mismatch(f"{path}: schema fields {names} but Rust value has {sorted(want)}")
    for fname, node in fields:
        compare(store, node, getattr(got, fname), want[fname], f"{path}.{fname}")


def build(store, node, value):
    kind, detail = node
    if kind == BASE:
        return value
    if kind == NAME:
        return build_msg(store, detail, value)
    inner, _size = detail
    if inner[0] == BASE and inner[1][0] in DTYPES:
        return np.array(value, dtype=DTYPES[inner[1][0]])
    return [build(store, inner, v) for v in value]


def build_msg(store, typename, value):
    _consts, fields = store.fielddefs[typename]
    cls = store.types[typename]
    return cls(**{fname: build(store, node, value[fname]) for fname, node in fields})


def check_entry(folder, entry):
    typename = entry["type"]
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(entry["schema"], typename))
    rust_bytes = (folder / entry["cdr"]).read_bytes()
    want = entry["value"]

    msg = store.deserialize_cdr(rust_bytes, typename)
    compare_msg(store, typename, msg, want, typename)

    again = bytes(store.serialize_cdr(msg, typename))
    if again != rust_bytes:
        at = next((i for i, (a, b) in enumerate(zip(again, rust_bytes)) if a != b), None)
        raise Mismatch(
            f"{typename}: rosbags re-encodes {len(again)} bytes, Rust wrote {len(rust_bytes)};"
            f" first difference at byte {at}"
        )

    built = build_msg(store, typename, want)
    out = bytes(store.serialize_cdr(built, typename))
    (folder / (entry["cdr"] + ".rosbags.cdr")).write_bytes(out)


def check_standard_definitions(entries):
    """Our copies of standard types must equal ROS 2's own definitions."""
    problems = []
    for store_name in ("ROS2_HUMBLE", "ROS2_JAZZY"):
        reference = get_typestore(getattr(Stores, store_name))
        for entry in entries:
            ours = get_typestore(Stores.EMPTY)
            ours.register(get_types_from_msg(entry["schema"], entry["type"]))
            for typename, (_c, fields) in ours.fielddefs.items():
                if typename.startswith("vca_msgs/"):
                    continue
                if typename not in reference.fielddefs:
                    problems.append(f"{typename} is not a {store_name} type")
                    continue
                if reference.fielddefs[typename][1] != fields:
                    problems.append(f"{typename} differs from {store_name}'s definition")
    return problems


def main():
    folder = Path(sys.argv[1])
    entries = json.loads((folder / "manifest.json").read_text())
    failures = []
    for entry in entries:
        try:
            check_entry(folder, entry)
            print(f"ok   {entry['type']}")
        except Exception as e:  # report every type, not just the first failure
            failures.append(f"{entry['type']}: {type(e).__name__}: {e}")
            print(f"FAIL {entry['type']}: {e}")
    standard = check_standard_definitions(entries)
    for f in standard:
        print(f"FAIL {f}")
    failures += standard
    print(f"rosbags cross-check: {len(entries)} messages, {len(failures)} disagreements")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
