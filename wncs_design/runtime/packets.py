"""The runtime's wire format (UDP datagrams, little-endian), after Section V-C / VI-A.

- command, controller -> plant/Sensor1 node:  'U' | ts u32 | u f32           (9 bytes, VI-A)
- poll,    controller -> Sensor2 node:        'P' | ts u32                   (5 bytes, VI-A)
- measurement, node -> controller:            'Y' | node u8 | ts u32 | sample u32 | value f32
                                                                              (14 bytes)
  ts is the echoed controller timestamp (the command the plant holds, or the newest poll);
  sample is the tick the value was taken at (synchronised clocks, Section II-A), which law (D)
  uses; 0xFFFFFFFF = unknown.
``decode_*`` raise DataError naming the field on a malformed datagram.
"""

from __future__ import annotations

import struct

from ..errors import DataError
from .controller import Arrival

_CMD = struct.Struct("<cIf")
_POLL = struct.Struct("<cI")
#: the measurement packet (``runtime.auth`` unpacks it together with its trailer)
MEASUREMENT = struct.Struct("<cBIIf")
UNKNOWN = 0xFFFFFFFF


def encode_command(ts: int, u: float) -> bytes:
    return _CMD.pack(b"U", ts & 0xFFFFFFFF, u)


def decode_command(b: bytes) -> tuple[int, float]:
    if len(b) != _CMD.size or b[:1] != b"U":
        raise DataError(f"command packet: expected {_CMD.size} bytes starting with 'U', got "
                        f"{len(b)} bytes", field="packet")
    _, ts, u = _CMD.unpack(b)
    return ts, u


def encode_poll(ts: int) -> bytes:
    return _POLL.pack(b"P", ts & 0xFFFFFFFF)


def decode_poll(b: bytes) -> int:
    if len(b) != _POLL.size or b[:1] != b"P":
        raise DataError(f"poll packet: expected {_POLL.size} bytes starting with 'P', got "
                        f"{len(b)} bytes", field="packet")
    return _POLL.unpack(b)[1]


def encode_measurement(node: int, ts: int, value: float, sample: int | None = None) -> bytes:
    s = UNKNOWN if sample is None else sample & 0xFFFFFFFF
    return MEASUREMENT.pack(b"Y", node, ts & 0xFFFFFFFF, s, value)


def decode_measurement(b: bytes) -> Arrival:
    """-> Arrival(node, ts, value, sample). Non-finite values pass through: the controller
    rejects them (and counts them) without touching its state."""
    if len(b) == MEASUREMENT.size:
        y, node, ts, sample, value = MEASUREMENT.unpack(b)      # value: a float already
        if y == b"Y":
            return Arrival(node, ts, value, None if sample == UNKNOWN else sample)
    raise DataError(f"measurement packet: expected {MEASUREMENT.size} bytes starting with 'Y', "
                    f"got {len(b)} bytes", field="packet")
