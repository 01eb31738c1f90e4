"""Optional packet authentication: a truncated HMAC-SHA256 tag and a per-sender sequence number.

Authenticated datagram (little-endian)::

    packet (the plain format of ``packets``) | sender u8 | seq u32 | tag (TAG_LEN = 8 bytes)

tag = HMAC-SHA256(key, packet | sender | seq)[:8] (RFC 2104, from precomputed inner and outer
SHA-256 states ``copy()``-ed per datagram; CPython's built-in SHA-256 where importable, about
1.7 us a tag here against 2.6 us with OpenSSL's and 6 us with ``hmac.digest``, whose OpenSSL 3
call fetches the algorithm each time; benchmarks/bench_auth.py; the tests check the tag against
``hmac``). An authenticated packet is 13 bytes longer than the plain one:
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

Latency path: ``prepare(head)`` hashes, before the tick, the first bytes of the next datagram
(the command's ``'U' | ts``, known before u is computed); the next ``seal`` of a packet starting
with ``head`` then only hashes the rest (u, the trailer) and finishes both digests (it saves the
two state copies, 0.1-0.5 us here: little, since SHA-256 compresses only whole 64-byte blocks).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct

try:                                    # CPython's own SHA-256: no OpenSSL call per update/copy
    from _sha256 import sha256 as _sha256  # Python 3.11
except ImportError:                     # pragma: no cover - depends on the interpreter
    try:
        from _sha2 import sha256 as _sha256  # Python 3.12+
    except ImportError:
        _sha256 = hashlib.sha256

from ..errors import DataError

TAG_LEN = 8
_TRAILER = struct.Struct("<BI")
SEQ_MOD = 1 << 32
CONTROLLER = 255
WINDOW = 64
_WINDOW_MASK = (1 << WINDOW) - 1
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
        self._pre: tuple | None = None      # (head, inner state with head hashed, outer copy)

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

    def prepare(self, head: bytes) -> None:
        """Hash ``head``, the first bytes of the next packet to seal, now (off the latency path).

        The next :meth:`seal` of a packet that starts with ``head`` hashes only the rest; any
        other packet is sealed in full (the prepared state is kept for a later one).
        """
        i = self._inner.copy()
        i.update(head)
        self._pre = (bytes(head), i, self._outer.copy())

    def seal(self, packet: bytes) -> bytes:
        """``packet`` with this sender's trailer and tag (the sequence number advances)."""
        self.seq = seq = (self.seq + 1) % SEQ_MOD
        body = packet + _TRAILER.pack(self.sender, seq)
        pre = self._pre
        if pre is not None and packet.startswith(pre[0]):
            self._pre = None
            head, i, o = pre
            i.update(body[len(head):])
            o.update(i.digest())
            return body + o.digest()[:TAG_LEN]
        return body + self._tag(body)

    def open(self, datagram: bytes, addr: object = None) -> bytes | None:
        """The inner packet of an authentic, fresh datagram from a known sender, else None."""
        c = self.counts
        n = len(datagram) - TAG_LEN          # the body: packet | sender | seq
        if n < _TRAILER.size:
            c["bad_tag"] += 1
            return None
        body = datagram[:n]
        i = self._inner.copy()
        i.update(body)
        o = self._outer.copy()
        o.update(i.digest())
        if not hmac.compare_digest(o.digest()[:TAG_LEN], datagram[n:]):
            c["bad_tag"] += 1
            return None
        node, seq = _TRAILER.unpack_from(body, n - _TRAILER.size)
        if node not in self.known:
            c["unknown_node"] += 1
            return None
        last = self.newest.get(node)
        ahead = 1 if last is None else (seq - last) % SEQ_MOD   # serial-number arithmetic
        fresh = 0 < ahead < SEQ_MOD // 2
        if not fresh:
            behind = SEQ_MOD - ahead
            if behind >= WINDOW or self.seen[node] >> behind & 1:
                c["replay"] += 1
                return None
        if addr is not None:
            bound = self.addr.setdefault(node, addr)
            if bound != addr:
                c["wrong_address"] += 1
                return None
        if fresh:
            self.newest[node] = seq
            self.seen[node] = ((self.seen.get(node, 0) << ahead) | 1) & _WINDOW_MASK
        else:
            self.seen[node] |= 1 << behind
        c["ok"] += 1
        return body[:n - _TRAILER.size]
