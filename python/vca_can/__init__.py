"""python-can access to VCA-rs's user-space CAN bus (cannelloni v2 over UDP), for the tests that
drive our CANopen stack with the `canopen` package, a stack nobody here wrote."""

from .cannelloni_bus import CannelloniBus, decode_packet, encode_packet

__all__ = ["CannelloniBus", "decode_packet", "encode_packet"]
