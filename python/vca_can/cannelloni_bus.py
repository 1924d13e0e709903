"""A python-can bus that speaks the cannelloni v2 UDP format to a VCA-rs `UdpHub`.

Written from the format description (cannelloni's README and hw-drivers/src/can/cannelloni.rs's
docs), not from either implementation's code, so that the Rust codec is checked against a second
reading of the format:

    header   version u8 (= 2) | op code u8 (DATA = 0) | sequence number u8 | frame count u16 BE
    frame    can_id u32 BE (0x80000000 extended, 0x40000000 remote, 0x20000000 error)
             | length u8 (0x80 set: CAN FD, then a flags byte: 0x01 BRS, 0x02 ESI)
             | data (length bytes; none for a remote frame, whose length byte is its DLC)

Usage: ``CannelloniBus(channel="127.0.0.1:20000")`` registers with the hub by sending an empty
packet and then sees every frame the other endpoints send.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import List, Optional, Tuple

import can

EFF_FLAG = 0x80000000
RTR_FLAG = 0x40000000
ERR_FLAG = 0x20000000
FD_FLAG = 0x80
BRS = 0x01
ESI = 0x02


def encode_packet(msgs: List[can.Message], seq: int) -> bytes:
    out = bytearray(struct.pack(">BBBH", 2, 0, seq & 0xFF, len(msgs)))
    for m in msgs:
        can_id = m.arbitration_id
        if m.is_extended_id:
            can_id |= EFF_FLAG
        if m.is_remote_frame:
            can_id |= RTR_FLAG
        if m.is_error_frame:
            can_id |= ERR_FLAG
        out += struct.pack(">I", can_id)
        if m.is_fd:
            flags = (BRS if m.bitrate_switch else 0) | (ESI if m.error_state_indicator else 0)
            out += bytes([len(m.data) | FD_FLAG, flags]) + bytes(m.data)
        elif m.is_remote_frame:
            out += bytes([m.dlc])
        else:
            out += bytes([len(m.data)]) + bytes(m.data)
    return bytes(out)


def decode_packet(packet: bytes) -> Tuple[int, List[can.Message]]:
    """Returns (sequence number, frames); raises ValueError on a malformed packet."""
    if len(packet) < 5:
        raise ValueError("short header")
    version, op, seq, count = struct.unpack(">BBBH", packet[:5])
    if version != 2 or op != 0:
        raise ValueError(f"version {version} op {op}")
    pos, msgs = 5, []
    for _ in range(count):
        if pos + 5 > len(packet):
            raise ValueError("truncated frame header")
        (can_id,) = struct.unpack(">I", packet[pos : pos + 4])
        length = packet[pos + 4]
        pos += 5
        fd = bool(length & FD_FLAG)
        length &= 0x7F
        flags = 0
        if fd:
            flags = packet[pos]
            pos += 1
        remote = bool(can_id & RTR_FLAG) and not fd
        n = 0 if remote else length
        if pos + n > len(packet):
            raise ValueError("truncated frame data")
        data = packet[pos : pos + n]
        pos += n
        extended = bool(can_id & EFF_FLAG)
        msgs.append(
            can.Message(
                arbitration_id=can_id & (0x1FFFFFFF if extended else 0x7FF),
                is_extended_id=extended,
                is_remote_frame=remote,
                is_error_frame=bool(can_id & ERR_FLAG),
                is_fd=fd,
                bitrate_switch=bool(flags & BRS),
                error_state_indicator=bool(flags & ESI),
                dlc=length,
                data=bytes(data),
                timestamp=time.time(),
            )
        )
    if pos != len(packet):
        raise ValueError("trailing bytes")
    return seq, msgs


class CannelloniBus(can.BusABC):
    """python-can bus on a VCA-rs UDP hub (``channel`` = "host:port" of the hub)."""

    def __init__(self, channel: str, local: str = "127.0.0.1:0", **kwargs):
        host, port = channel.rsplit(":", 1)
        self._hub = (host, int(port))
        lhost, lport = local.rsplit(":", 1)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((lhost, int(lport)))
        self._seq = 0
        self._pending: List[can.Message] = []
        self.channel_info = f"cannelloni UDP hub {channel}"
        self.malformed = 0
        # An empty packet registers this endpoint with the hub.
        self._sock.sendto(encode_packet([], self._next_seq()), self._hub)
        super().__init__(channel=channel, **kwargs)

    def _next_seq(self) -> int:
        s = self._seq
        self._seq = (self._seq + 1) & 0xFF
        return s

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        self._sock.sendto(encode_packet([msg], self._next_seq()), self._hub)

    def _recv_internal(self, timeout: Optional[float]):
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._pending:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self._sock], [], [], wait)
            if not ready:
                return None, False
            packet, _addr = self._sock.recvfrom(65536)
            try:
                _seq, msgs = decode_packet(packet)
            except ValueError:
                self.malformed += 1
                continue
            self._pending.extend(msgs)
        return self._pending.pop(0), False

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
