#!/usr/bin/env python3
"""CiA 402 drives made of the `canopen` package's LocalNode (PyPI), for driving VCA-rs's CANopen
master against a slave stack nobody here wrote.

Joins the UDP CAN hub given as argv[1] through python-can (vca_can.CannelloniBus), creates one
LocalNode per node id that follows (object dictionary: vca_cia402_drive.eds), and serves until
stdin closes. canopen provides the NMT slave, the SDO server (expedited and segmented, abort
codes) and the heartbeat producer; this script adds what a drive does on top: PDOs as the
master maps them through SDO (RPDO decoded into the dictionary, TPDOs sent on SYNC), the CiA 402
device state machine on controlword writes, the mode display, and a position that follows the
target. Prints "ready" once serving; logs each node's final state on exit.
"""

import struct
import sys
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import canopen  # noqa: E402

from vca_can import CannelloniBus  # noqa: E402

EDS = str(HERE / "vca_cia402_drive.eds")

# CiA 402 statusword values (bit 9 "remote" always set; bit 4 "voltage enabled" when powered).
SWITCH_ON_DISABLED = 0x0240
READY_TO_SWITCH_ON = 0x0231
SWITCHED_ON = 0x0233
OPERATION_ENABLED = 0x0237
QUICK_STOP_ACTIVE = 0x0217
FAULT = 0x0208

SIZES = {0x6040: 2, 0x6041: 2, 0x607A: 4, 0x6064: 4, 0x606C: 4, 0x6077: 2, 0x6060: 1, 0x6061: 1, 0x603F: 2}
FORMATS = {0x6040: "<H", 0x6041: "<H", 0x607A: "<i", 0x6064: "<i", 0x606C: "<i", 0x6077: "<h", 0x6060: "<b", 0x6061: "<b", 0x603F: "<H"}


class Drive:
    def __init__(self, network, node_id):
        self.id = node_id
        self.node = canopen.LocalNode(node_id, EDS)
        network.add_node(self.node)
        self.network = network
        self.lock = threading.Lock()
        self.last_cw = 0
        self.operational = False
        self.set(0x6041, SWITCH_ON_DISABLED)
        self.node.add_write_callback(self.on_write)
        network.subscribe(0x000, self.on_nmt)
        # First in line: canopen's own LocalNode PDO handlers may raise on maps they half know,
        # and an exception stops the callbacks after it.
        network.subscribers.setdefault(0x080, []).insert(0, self.on_sync)
        network.subscribers.setdefault(0x200 + node_id, []).insert(0, self.on_rpdo)

    def get(self, index, sub=0):
        return struct.unpack(FORMATS.get(index, "<I"), self.node.get_data(index, sub, check_readable=False))[0]

    def set(self, index, value, sub=0):
        self.node.set_data(index, sub, struct.pack(FORMATS.get(index, "<I"), value), check_writable=False)

    def on_nmt(self, can_id, data, timestamp):
        cmd, target = data[0], data[1]
        if target not in (0, self.id):
            return
        if cmd == 0x01:
            self.operational = True
        elif cmd in (0x02, 0x80):
            self.operational = False
        elif cmd in (0x81, 0x82):
            # canopen's NmtSlave only records the command: a device resets, sends its boot-up
            # message (send_command does, on entering INITIALISING) and enters pre-operational.
            self.operational = False
            self.node.nmt.send_command(cmd)
            self.node.nmt.state = "PRE-OPERATIONAL"

    def on_write(self, index, subindex, od, data):
        if index == 0x6040:
            self.controlword(struct.unpack("<H", data)[0])
        elif index == 0x6060:
            self.set(0x6061, struct.unpack("<b", data)[0])

    def controlword(self, cw):
        sw = self.get(0x6041)
        rising_reset = cw & 0x80 and not self.last_cw & 0x80
        self.last_cw = cw
        if sw == FAULT:
            if rising_reset:
                sw = SWITCH_ON_DISABLED
        elif cw & 0x82 == 0x00:  # disable voltage
            sw = SWITCH_ON_DISABLED
        elif cw & 0x86 == 0x02:  # quick stop
            sw = QUICK_STOP_ACTIVE if sw == OPERATION_ENABLED else SWITCH_ON_DISABLED
        elif cw & 0x87 == 0x06:  # shutdown
            sw = READY_TO_SWITCH_ON
        elif cw & 0x8F == 0x07 and sw in (READY_TO_SWITCH_ON, OPERATION_ENABLED):  # switch on
            sw = SWITCHED_ON
        elif cw & 0x8F == 0x0F and sw in (SWITCHED_ON, QUICK_STOP_ACTIVE):  # enable operation
            sw = OPERATION_ENABLED
        self.set(0x6041, sw)

    def mapping(self, index):
        count = struct.unpack("<B", self.node.get_data(index, 0, check_readable=False))[0]
        out = []
        for sub in range(1, count + 1):
            entry = struct.unpack("<I", self.node.get_data(index, sub, check_readable=False))[0]
            if entry:  # an empty entry maps nothing
                out.append((entry >> 16, (entry >> 8) & 0xFF, (entry & 0xFF) // 8))
        return out

    def on_rpdo(self, can_id, data, timestamp):
        if not self.operational:
            return
        with self.lock:
            pos = 0
            for index, sub, size in self.mapping(0x1600):
                chunk = bytes(data[pos : pos + size])
                pos += size
                self.node.set_data(index, sub, chunk, check_writable=False)

    def on_sync(self, can_id, data, timestamp):
        if not self.operational:
            return
        with self.lock:
            if self.get(0x6041) == OPERATION_ENABLED:
                target, actual = self.get(0x607A), self.get(0x6064)
                step = max(-200, min(200, target - actual))  # counts per cycle
                self.set(0x6064, actual + step)
                self.set(0x606C, step * 250)
            else:
                self.set(0x607A, self.get(0x6064))
                self.set(0x606C, 0)
            for comm, mapping in ((0x1800, 0x1A00), (0x1801, 0x1A01)):
                cob = struct.unpack("<I", self.node.get_data(comm, 1, check_readable=False))[0]
                if cob & 0x80000000:
                    continue
                payload = b"".join(
                    self.node.get_data(i, s, check_readable=False)[:n] for i, s, n in self.mapping(mapping)
                )
                if payload:
                    self.network.send_message(cob & 0x7FF, payload)


def main() -> int:
    hub, ids = sys.argv[1], [int(a) for a in sys.argv[2:]]
    network = canopen.Network(CannelloniBus(channel=hub))
    network.connect()
    drives = [Drive(network, i) for i in ids]
    print("ready", flush=True)
    try:
        sys.stdin.read()  # serve until the test closes our stdin
    finally:
        for d in drives:
            print(f"node {d.id}: statusword {d.get(0x6041):#06x} position {d.get(0x6064)}", flush=True)
        network.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
