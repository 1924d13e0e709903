#!/usr/bin/env python3
"""Echo peer for hw-drivers/tests/python_can_interop.rs: joins the UDP CAN hub given as argv[1]
through python-can (vca_can.CannelloniBus), prints "ready", then for each of the argv[2] frames it
receives sends one back with the identifier plus one and the data reversed (remote frames keep
their DLC). A second, independent reading of the cannelloni format checks ours."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from vca_can import CannelloniBus  # noqa: E402


def main() -> int:
    hub, count = sys.argv[1], int(sys.argv[2])
    bus = CannelloniBus(channel=hub)
    print("ready", flush=True)
    try:
        for _ in range(count):
            msg = bus.recv(timeout=20.0)
            if msg is None:
                print("timeout waiting for a frame", file=sys.stderr)
                return 1
            limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
            reply = can.Message(
                arbitration_id=(msg.arbitration_id + 1) & limit,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_fd=msg.is_fd,
                bitrate_switch=msg.bitrate_switch,
                dlc=msg.dlc,
                data=bytes(reversed(msg.data)),
            )
            bus.send(reply)
        print(f"echoed {count}", flush=True)
    finally:
        bus.shutdown()
    return 0 if bus.malformed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
