#!/usr/bin/env python3
"""The `canopen` package (PyPI) as the CANopen master of VCA-rs's simulated CiA 402 drives.

Joins the UDP CAN hub given as argv[1] through python-can (vca_can.CannelloniBus) and, for each
node id that follows, does what a third-party master does with a drive:
  NMT reset communication / pre-operational (waits for the boot-up or heartbeat),
  SDO: expedited upload (device type, identity), segmented upload (device name),
       expedited download + read back (heartbeat time, cycle period),
       an upload of a missing object, which must abort with "object does not exist",
  PDO: configures RPDO1 (controlword, target position) and TPDO1/2 (statusword + position,
       velocity + torque), synchronous, through canopen's own PDO code (SDO writes to
       0x1400/0x1600/0x1800/0x1A00...),
  NMT operational, SYNC at 250 Hz, CiA 402 state machine to OPERATION ENABLED with canopen's
  BaseNode402, mode 8 (cyclic synchronous position), then a ramp of target positions through
  RPDO1 while the position in TPDO1 follows.
Prints one line "ok <node> ..." per node, or "FAIL ..." and exits 1.
"""

import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import canopen  # noqa: E402

from vca_can import CannelloniBus  # noqa: E402

EDS = str(HERE / "vca_cia402_drive.eds")


def wait_until(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.005)
    raise RuntimeError(f"timed out waiting for {what}")


def check_node(network, node_id):
    node = canopen.BaseNode402(node_id, EDS)
    network.add_node(node)

    # Reset communication and wait for the boot-up message. (canopen's wait_for_bootup only sees
    # a boot-up that arrives after it is called; a simulated drive answers within microseconds.)
    booted = threading.Event()
    node.nmt.add_heartbeat_callback(lambda state: state == 0 and booted.set())
    node.nmt.send_command(0x82)
    if not booted.wait(5):
        raise RuntimeError("no boot-up message after reset communication")
    node.nmt.state = "PRE-OPERATIONAL"

    device_type = node.sdo[0x1000].raw
    assert device_type & 0xFFFF == 402, f"device type {device_type:#x} is not a CiA 402 device"
    name = node.sdo[0x1008].raw  # longer than 4 bytes: a segmented upload
    assert "CiA 402" in name, f"device name {name!r}"
    product = node.sdo[0x1018][2].raw

    node.sdo[0x1017].raw = 100
    assert node.sdo[0x1017].raw == 100, "heartbeat time did not stick"
    node.sdo[0x1006].raw = 4000
    assert node.sdo[0x1006].raw == 4000, "cycle period did not stick"
    try:
        node.sdo.upload(0x2345, 0)
        raise AssertionError("reading a missing object did not abort")
    except canopen.SdoAbortedError as e:
        assert e.code == 0x06020000, f"abort code {e.code:#010x} for a missing object"

    node.tpdo.read()
    node.rpdo.read()
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x6040)
    node.rpdo[1].add_variable(0x607A)
    node.rpdo[1].trans_type = 1
    node.rpdo[1].enabled = True
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].add_variable(0x6064)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x606C)
    node.tpdo[2].add_variable(0x6077)
    node.tpdo[2].trans_type = 1
    node.tpdo[2].enabled = True
    node.rpdo.save()
    node.tpdo.save()
    node.sdo[0x6060].raw = 8
    assert node.sdo[0x6061].raw == 8, "mode of operation display is not CSP"
    actual = node.sdo[0x6064].raw
    node.rpdo[1]["Target position"].raw = actual

    node.nmt.state = "OPERATIONAL"
    node.setup_402_state_machine(read_pdos=False)
    # A synchronous RPDO is sent cyclically by the application (canopen's BaseNode402 only
    # updates its values): every 4 ms, beside the SYNC.
    node.rpdo[1].start(0.004)
    wait_until(lambda: node.tpdo[1]["Statusword"].raw != 0, 2.0, "a TPDO with the statusword")
    try:
        node.state = "OPERATION ENABLED"
    except RuntimeError as e:
        raise RuntimeError(f"{e}; stuck in {node.state} (statusword {node.statusword:#06x})") from e
    assert node.state == "OPERATION ENABLED", node.state

    # A ramp of targets; the drive follows under its own limits.
    start = node.tpdo[1]["Position actual value"].raw
    for i in range(1, 101):
        node.rpdo[1]["Target position"].raw = start + 40 * i
        node.rpdo[1].update()
        time.sleep(0.004)
    wait_until(
        lambda: abs(node.tpdo[1]["Position actual value"].raw - (start + 4000)) <= 50,
        3.0,
        "the position to reach the last target",
    )
    end = node.tpdo[1]["Position actual value"].raw
    node.state = "SWITCH ON DISABLED"
    node.rpdo[1].stop()
    return f"ok {node_id} product={product:#x} name={name!r} moved {start}->{end}"


def main() -> int:
    hub, ids = sys.argv[1], [int(a) for a in sys.argv[2:]]
    network = canopen.Network(CannelloniBus(channel=hub))
    network.connect()
    try:
        network.sync.start(0.004)
        for node_id in ids:
            try:
                print(check_node(network, node_id), flush=True)
            except Exception as e:  # report which node and what, then fail
                print(f"FAIL node {node_id}: {type(e).__name__}: {e}", flush=True)
                return 1
    finally:
        network.sync.stop()
        network.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
