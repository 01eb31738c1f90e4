"""Optional packet authentication: a truncated HMAC-SHA256 tag and a per-sender sequence number.

Authenticated datagram (little-endian)::

    packet (the plain format of ``packets``) | sender u8 | seq u32 | tag (TAG_LEN = 8 bytes)

tag = HMAC-SHA256(key, packet | sender | seq)[:8] (RFC 2104, computed from precomputed inner
and outer SHA-256 states: about a third of the cost of ``hmac.digest`` per packet; the test
checks it against ``hmac``). An authenticated packet is 13 bytes longer than the plain one:
command 9 -> 22, poll 5 -> 18, measurement 14 -> 27, RTT request/reply 24 -> 37 bytes.
Sender ids: the nodes 0 .. n-1 of the loop and ``CONTROLLER`` = 255. ``PacketAuth.open``
drops (returns None) and counts a datagram that is too short or has a bad tag (``bad_tag``), an unknown sender
(``unknown_node``), a sequence number already seen or older than the sender's newest by
``WINDOW`` = 64 or more (``replay``; an anti-replay window as IPsec's, RFC 4303: a datagram the
network merely reordered passes once, and the controller's hold-last rule judges it as without
a key), or a sender seen from another address than the one it first authenticated from
(``wrong_address``).
A sequence number is the sender's count of sealed datagrams; a restarted sender resumes above its
old numbers with ``seq_start`` (``wncs hil``: 8 per tick of the clock). The key comes from a file
or an environment variable (``load_key``; a spec names which: ``network: {auth: {key_env: NAME}}``),
never from a spec. Used by ``wncs hil``, ``wncs measure`` and ``wncs net relay``.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct

from ..errors import DataError

TAG_LEN = 8
_TRAILER = struct.Struct("<BI")
SEQ_MOD = 1 << 32
CONTROLLER = 255
WINDOW = 64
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
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in key))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in key))
        self.sender = int(sender)
        self.known = frozenset(range(n_nodes) if known is None else known)
        self.seq = int(seq_start) % SEQ_MOD
        self.newest: dict[int, int] = {}
        self.seen: dict[int, int] = {}     # per sender: bit i set = newest - i was accepted
        self.addr: dict[int, object] = {}
        self.counts = dict.fromkeys(("ok", *DROPS), 0)

    def _tag(self, body: bytes) -> bytes:
        i = self._inner.copy()
        i.update(body)
        o = self._outer.copy()
        o.update(i.digest())
        return o.digest()[:TAG_LEN]

    @property
    def dropped(self) -> int:
        """Datagrams dropped so far, all reasons."""
        return sum(self.counts[r] for r in DROPS)

    def seal(self, packet: bytes) -> bytes:
        """``packet`` with this sender's trailer and tag (the sequence number advances)."""
        self.seq = (self.seq + 1) % SEQ_MOD
        body = packet + _TRAILER.pack(self.sender, self.seq)
        return body + self._tag(body)

    def open(self, datagram: bytes, addr: object = None) -> bytes | None:
        """The inner packet of an authentic, fresh datagram from a known sender, else None."""
        c = self.counts
        if len(datagram) < _TRAILER.size + TAG_LEN:
            c["bad_tag"] += 1
            return None
        body, tag = datagram[:-TAG_LEN], datagram[-TAG_LEN:]
        if not hmac.compare_digest(self._tag(body), tag):
            c["bad_tag"] += 1
            return None
        node, seq = _TRAILER.unpack_from(body, len(body) - _TRAILER.size)
        if node not in self.known:
            c["unknown_node"] += 1
            return None
        last = self.newest.get(node)
        ahead = 1 if last is None else (seq - last) % SEQ_MOD   # serial-number arithmetic
        behind = SEQ_MOD - ahead
        if not 0 < ahead < SEQ_MOD // 2 and (
                behind >= WINDOW or self.seen[node] >> behind & 1):
            c["replay"] += 1
            return None
        if addr is not None:
            bound = self.addr.setdefault(node, addr)
            if bound != addr:
                c["wrong_address"] += 1
                return None
        if 0 < ahead < SEQ_MOD // 2:
            self.newest[node] = seq
            self.seen[node] = ((self.seen.get(node, 0) << ahead) | 1) & ((1 << WINDOW) - 1)
        else:
            self.seen[node] |= 1 << behind
        c["ok"] += 1
        return body[:-_TRAILER.size]
