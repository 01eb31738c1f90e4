"""SHA-256 digests for provenance: of a file's bytes, of bytes, of a JSON-able object."""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_obj(obj: Any) -> str:
    """Hex SHA-256 of a JSON-serializable object (keys sorted; numpy and paths as strings)."""
    return sha256_bytes(json.dumps(obj, sort_keys=True, default=str).encode())
