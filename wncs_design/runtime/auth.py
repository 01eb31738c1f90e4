"""Optional packet authentication: a truncated HMAC-SHA256 tag and a per-sender sequence number.

Authenticated datagram (little-endian)::

    packet (the plain format of ``packets``) | sender u8 | seq u32 | tag (TAG_LEN = 8 bytes)

tag = HMAC-SHA256(key, packet | sender | seq)[:8] (RFC 2104, from precomputed inner and outer
SHA-256 states ``copy()``-ed per datagram; CPython's built-in SHA-256 where importable, about
0.9 us a tag here, OpenSSL's states 0.9-1.1 us, a copied ``hmac`` object 1.6 us and
``hmac.digest`` 2.3-2.7 us, whose OpenSSL 3 call fetches the algorithm each time;
benchmarks/bench_auth.py; the tests check the tag against ``hmac``). An authenticated packet
is 13 bytes longer than the plain one: command 9 -> 22, poll 5 -> 18, measurement 14 -> 27,
RTT request/reply 24 -> 37 bytes.
Sender ids: the nodes 0 .. n-1 of the loop and ``CONTROLLER`` = 255. ``PacketAuth.open``
drops (returns None) and counts a datagram that is too short or has a bad tag (``bad_tag``, the
tag compared by ``hmac.compare_digest``), an unknown sender (``unknown_node``), a sequence
number already seen or older than the sender's newest by ``WINDOW`` = 64 or more (``replay``;
an anti-replay window as IPsec's, RFC 4303: a datagram the network merely reordered passes
once, and the controller's hold-last rule judges it as without a key), or a sender seen from
another address than the one it first authenticated from (``wrong_address``).
A sequence number is the sender's count of sealed datagrams; a restarted sender resumes above its
old numbers with ``seq_start`` (``wncs hil``: 8 per tick of the clock). The key comes from a file
or an environment variable (``load_key``; a spec names which: ``network: {auth: {key_env: NAME}}``),
never from a spec. Used by ``wncs hil``, ``wncs measure`` and ``wncs net relay``.

Cost (benchmarks/bench_auth.py, thread CPU time, hot loop, 2-core VM, 3 runs): ``open``
2.0-2.2 us, ``seal`` 1.2-2.1 us; a measurement datagram opened and decoded in one call,
``open(datagram, addr, decode_measurement)`` (what ``wncs hil``'s controller does: the packet
and the trailer unpacked by one struct call), 2.8-5.3 us against 3.3-3.7 us for
``decode_measurement(open(...))``. Added to the law-C tick (2 opens, 1 seal, p50): +11.0 to
+19.6 us (the host's speed varied by 2x on 2026-12-17, the day measured), +4.7 to +7.7 us
on ``wncs hil``'s latency path (step and seal; the opens come as datagrams arrive). (A
``prepare(head)`` that hashed the command's ``'U' | ts`` before the tick is gone: the seal it
shortened was no faster, since SHA-256 compresses only whole 64-byte blocks, and the law-C
tick with it cost about 1 us more.)
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
from collections.abc import Callable
from typing import Any

try:                                    # CPython's own SHA-256: no OpenSSL call per update/copy
    from _sha256 import sha256 as _sha256  # Python 3.11
except ImportError:                     # pragma: no cover - depends on the interpreter
    try:
        from _sha2 import sha256 as _sha256  # Python 3.12+
    except ImportError:
        _sha256 = hashlib.sha256

from ..errors import DataError
from .controller import Arrival
from .packets import MEASUREMENT, UNKNOWN

TAG_LEN = 8
_TRAILER = struct.Struct("<BI")
SEQ_MOD = 1 << 32
CONTROLLER = 255
WINDOW = 64
_WINDOW_MASK = (1 << WINDOW) - 1
_SEQ_MASK = SEQ_MOD - 1
_HALF = SEQ_MOD // 2
_TRAILER_LEN = _TRAILER.size
_pack_trailer = _TRAILER.pack
_unpack_trailer = _TRAILER.unpack_from
_compare_digest = hmac.compare_digest
_MEAS_LEN = MEASUREMENT.size            # a measurement packet, 'Y' | node | ts | sample | value
_unpack_meas = struct.Struct(MEASUREMENT.format + _TRAILER.format[1:]).unpack_from  # + trailer
#: the drop reasons counted by ``PacketAuth.open``
DROPS = ("bad_tag", "unknown_node", "replay", "wrong_address")


def load_key(key_file: str | None = None, key_env: str | None = None) -> bytes:
    """The shared key: the bytes of ``key_file`` or the value of environment variable ``key_env``
    (at least 16 bytes); DataError naming the source otherwise."""
    if (key_file is None) == (key_env is None):
        raise DataError("give exactly one of key_file or key_env", field="auth")
    if key_file is not None:
        try:
            with open(key_file, "rb") as f:
                key = f.read(4096).strip()
        except OSError as e:
            raise DataError(f"cannot read the key ({e.strerror})", file=key_file) from None
        where = {"file": key_file}
    else:
        key = os.environ.get(key_env, "").encode()
        where = {"field": f"environment variable {key_env}"}
    if len(key) < 16:
        raise DataError(f"key too short: {len(key)} bytes, need at least 16", **where)
    return key


class PacketAuth:
    """Seal and open datagrams of the nodes ``0 .. n_nodes - 1`` (and the controller) with ``key``.

    sender : this endpoint's id in sealed datagrams. ``counts``: bad_tag, unknown_node, replay,
    wrong_address, ok.
    """

    def __init__(self, key: bytes, sender: int = CONTROLLER, n_nodes: int = 2,
                 known: tuple[int, ...] | None = None, seq_start: int = 0) -> None:
        key = bytes(key)
        if len(key) > 64:                       # RFC 2104: a key longer than the block is hashed
            key = hashlib.sha256(key).digest()
        key = key.ljust(64, b"\0")
        self._inner = _sha256(bytes(b ^ 0x36 for b in key))
        self._outer = _sha256(bytes(b ^ 0x5C for b in key))
        self.sender = int(sender)
        if not 0 <= self.sender <= 255:
            raise ValueError(f"sender id must be 0..255, got {sender}")
        self.known = frozenset(range(n_nodes) if known is None else known)
        self.seq = int(seq_start) % SEQ_MOD
        self.newest: dict[int, int] = {}
        self.seen: dict[int, int] = {}     # per sender: bit i set = newest - i was accepted
        self.addr: dict[int, object] = {}
        self.counts = dict.fromkeys(("ok", *DROPS), 0)

    @property
    def dropped(self) -> int:
        """Datagrams dropped so far, all reasons."""
        return sum(self.counts[r] for r in DROPS)

    def seal(self, packet: bytes) -> bytes:
        """``packet`` with this sender's trailer and tag (the sequence number advances)."""
        self.seq = seq = (self.seq + 1) & _SEQ_MASK
        body = packet + _pack_trailer(self.sender, seq)
        i = self._inner.copy()
        i.update(body)
        o = self._outer.copy()
        o.update(i.digest())
        return body + o.digest()[:TAG_LEN]

    def open(self, datagram: bytes, addr: object = None,
             decode: Callable[[bytes], Any] | None = None) -> Any:
        """The inner packet of an authentic, fresh datagram from a known sender, else None.

        ``decode`` : a measurement decoder (``packets.decode_measurement``, or ``wncs hil``'s
        multi-row one): ``decode(inner packet)`` is returned instead, its exceptions pass (the
        datagram is authentic: counted ``ok``); one 14-byte 'Y' packet is unpacked together with
        the trailer (one struct call) to the ``Arrival`` that ``packets.decode_measurement``
        returns.
        """
        n = len(datagram) - TAG_LEN          # the body: packet | sender | seq
        if n < _TRAILER_LEN:
            self.counts["bad_tag"] += 1
            return None
        i = self._inner.copy()
        i.update(datagram[:n])
        o = self._outer.copy()
        o.update(i.digest())
        if not _compare_digest(o.digest()[:TAG_LEN], datagram[n:]):
            self.counts["bad_tag"] += 1
            return None
        n -= _TRAILER_LEN                    # the inner packet
        if n == _MEAS_LEN and decode is not None:
            y, node_, ts, sample, value, node, seq = _unpack_meas(datagram)
        else:
            y = None
            node, seq = _unpack_trailer(datagram, n)
        if node not in self.known:
            self.counts["unknown_node"] += 1
            return None
        last = self.newest.get(node)
        ahead = 1 if last is None else (seq - last) & _SEQ_MASK   # serial-number arithmetic
        fresh = 0 < ahead < _HALF            # newer than the sender's newest: slides the window
        if not fresh:                        # the newest again or older: once, inside the window
            behind = SEQ_MOD - ahead
            if behind >= WINDOW or self.seen[node] >> behind & 1:
                self.counts["replay"] += 1
                return None
        if addr is not None and self.addr.setdefault(node, addr) != addr:
            self.counts["wrong_address"] += 1
            return None
        if fresh:
            self.newest[node] = seq
            self.seen[node] = ((self.seen.get(node, 0) << ahead) | 1) & _WINDOW_MASK
        else:
            self.seen[node] |= 1 << behind
        self.counts["ok"] += 1
        if y == b"Y":
            return Arrival(node_, ts, value, None if sample == UNKNOWN else sample)
        return datagram[:n] if decode is None else decode(datagram[:n])
