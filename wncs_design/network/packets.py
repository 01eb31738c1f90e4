"""Wire format of the Section II-A RTT measurement (big-endian, fixed length).

Leader -> follower, 24 bytes::

    magic  u16  0x574C ("WL")
    counter u32 leader's serial packet counter
    t_us   u32  leader clock readout at send [us], modulo 2^32 (wraps every 71.6 min)
    check  u16  CRC-32 of the first 10 bytes, low 16 bits
    pad    12 bytes, zero: the request is as long as the reply, so that a follower never
           answers with more bytes than it received (no amplification by a spoofed source)

Follower -> leader, 24 bytes: the leader's first 12 bytes verbatim, then::

    magic  u16  0x5746 ("WF")
    counter u32 follower's serial counter
    t_us   u32  follower clock readout when the leader's packet arrived [us], mod 2^32
    check  u16  CRC-32 of the first 22 bytes, low 16 bits

Clock readouts are wall-clock (``time.time_ns``) so that tau1/tau2 make sense between
synchronised hosts; RTTs are timed by the leader on its monotonic clock.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from ..errors import DataError

REQ_MAGIC = 0x574C
REP_MAGIC = 0x5746
REQ_HEAD = 12
REQ_LEN = 24
REP_LEN = 24
_REQ = struct.Struct(">HII")
_REP = struct.Struct(">HII")
_CHK = struct.Struct(">H")
WRAP = 1 << 32


class PacketError(DataError):
    """A malformed packet; ``reason`` is one of length, checksum, magic (checked in that
    order: a corrupted packet fails its checksum, a well-formed foreign one its magic)."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"malformed packet ({reason}): {detail}", field="packet")


def _check(b: bytes) -> int:
    return zlib.crc32(b) & 0xFFFF


def wire_us(t_ns: int) -> int:
    """A clock readout [ns] as the 32-bit microsecond field."""
    return (t_ns // 1000) % WRAP


def us_diff(a: int, b: int) -> int:
    """``a - b`` for 32-bit wrapping microsecond fields, as a signed number of microseconds."""
    d = (a - b) % WRAP
    return d - WRAP if d >= WRAP // 2 else d


def encode_request(counter: int, t_us: int) -> bytes:
    """The leader's 12-byte packet."""
    body = _REQ.pack(REQ_MAGIC, counter % WRAP, t_us % WRAP)
    return body + _CHK.pack(_check(body)) + bytes(REQ_LEN - REQ_HEAD)


@dataclass(frozen=True)
class Request:
    counter: int
    t_us: int
    raw: bytes


@dataclass(frozen=True)
class Reply:
    counter: int  # the leader's counter echoed
    t_leader_us: int
    f_counter: int
    f_recv_us: int


def decode_request(b: bytes) -> Request:
    """Validate and unpack a leader packet; PacketError otherwise."""
    if len(b) != REQ_LEN:
        raise PacketError("length", f"{len(b)} bytes, expected {REQ_LEN}")
    return _decode_head(b[:REQ_HEAD])


def _decode_head(b: bytes) -> Request:
    if _CHK.unpack_from(b, 10)[0] != _check(b[:10]):
        raise PacketError("checksum", "CRC mismatch")
    magic, counter, t_us = _REQ.unpack_from(b)
    if magic != REQ_MAGIC:
        raise PacketError("magic", f"0x{magic:04x}, expected 0x{REQ_MAGIC:04x}")
    return Request(counter, t_us, bytes(b))


def encode_reply(request_raw: bytes, f_counter: int, f_recv_us: int) -> bytes:
    """The follower's 24-byte packet: the leader's first 12 bytes, its receive time and counter."""
    body = bytes(request_raw[:REQ_HEAD]) + _REP.pack(REP_MAGIC, f_counter % WRAP, f_recv_us % WRAP)
    return body + _CHK.pack(_check(body))


def decode_reply(b: bytes) -> Reply:
    """Validate and unpack a follower packet (and the leader packet inside); PacketError."""
    if len(b) != REP_LEN:
        raise PacketError("length", f"{len(b)} bytes, expected {REP_LEN}")
    if _CHK.unpack_from(b, 22)[0] != _check(b[:22]):
        raise PacketError("checksum", "CRC mismatch")
    magic, f_counter, f_us = _REP.unpack_from(b, 12)
    if magic != REP_MAGIC:
        raise PacketError("magic", f"0x{magic:04x}, expected 0x{REP_MAGIC:04x}")
    req = _decode_head(b[:REQ_HEAD])
    return Reply(req.counter, req.t_us, f_counter, f_us)
