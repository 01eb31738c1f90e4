"""Optional packet authentication: a truncated HMAC-SHA256 tag and a per-sender sequence number.

Authenticated datagram (little-endian)::

    packet (the plain format of ``packets``) | sender u8 | seq u32 | tag (TAG_LEN = 8 bytes)

tag = HMAC-SHA256(key, packet | sender | seq)[:8]. ``PacketAuth.open`` drops (returns None) and
counts a datagram that is too short or has a bad tag (``bad_tag``), an unknown sender
(``unknown_node``), a sequence number not above the sender's newest (``replay``: replays and
reordered duplicates; the controller's hold-last rule drops older packets anyway), or a sender
seen from another address than the one it first authenticated from (``wrong_address``).
The key comes from a file or an environment variable (``load_key``), never from a spec. Not yet
wired into ``wncs hil``/``measure``/the relay: a library for those paths.
"""

from __future__ import annotations

import hmac
import os
import struct

from ..errors import DataError

TAG_LEN = 8
_TRAILER = struct.Struct("<BI")
SEQ_MOD = 1 << 32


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

    def __init__(self, key: bytes, sender: int = 255, n_nodes: int = 2,
                 known: tuple[int, ...] | None = None) -> None:
        self._key = bytes(key)
        self.sender = int(sender)
        self.known = frozenset(range(n_nodes) if known is None else known)
        self.seq = 0
        self.newest: dict[int, int] = {}
        self.addr: dict[int, object] = {}
        self.counts = dict.fromkeys(("ok", "bad_tag", "unknown_node", "replay", "wrong_address"), 0)

    def _tag(self, body: bytes) -> bytes:
        return hmac.digest(self._key, body, "sha256")[:TAG_LEN]   # one-shot: the C fast path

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
        if last is not None and not 0 < (seq - last) % SEQ_MOD < SEQ_MOD // 2:
            c["replay"] += 1
            return None
        if addr is not None:
            bound = self.addr.setdefault(node, addr)
            if bound != addr:
                c["wrong_address"] += 1
                return None
        self.newest[node] = seq
        c["ok"] += 1
        return body[:-_TRAILER.size]
