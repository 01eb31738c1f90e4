"""Atomic, durable output: write to a temporary file beside the target, fsync it, ``os.replace``
it, fsync the folder.

A failure part-way (an exception, a kill, a power cut after the replace) never leaves a
half-written output. The temporary file is created with mode 0o666 and the process umask applied
by the kernel, the mode a plain ``open()`` gives; the process umask is never changed (it is
process-wide: setting it, even for a moment, races with other threads).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path


def _create(folder: Path, prefix: str, suffix: str) -> Path:
    for _ in range(100):
        p = folder / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return p
    raise FileExistsError(f"no free temporary name in {folder}")


def make_folder(folder: str | os.PathLike) -> Path:
    """Create an output folder, only its last component: a missing folder whose parent exists is
    made; deeper missing folders (a typo in the path) raise InputError instead of being created
    silently somewhere unintended."""
    from ..errors import InputError

    folder = Path(folder)
    if folder.is_dir():
        return folder
    if folder.exists():
        raise InputError(f"{folder}: exists and is not a folder (expected an output folder)")
    parent = folder.parent
    if not parent.is_dir():
        raise InputError(f"{folder}: cannot create this output folder: its parent {parent} does "
                         f"not exist (only the last folder of an output path is created; "
                         f"create {parent} first)")
    folder.mkdir(exist_ok=True)
    return folder


def _fsync(path: Path, flags: int) -> None:
    try:
        fd = os.open(path, flags)
    except OSError:   # e.g. a folder that cannot be opened on this platform
        return
    try:
        os.fsync(fd)
    except OSError:   # a file system without fsync (some network mounts)
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success it replaces ``path`` (the
    file and then the folder fsync'ed).

    The temporary name keeps the target's suffix (h5py, matplotlib pick formats by it).
    """
    target = Path(path)
    make_folder(target.parent)
    tmp_path = _create(target.parent, f".{target.name}.",
                       suffix if suffix is not None else target.suffix)
    try:
        yield tmp_path
        _fsync(tmp_path, os.O_RDONLY)
        os.replace(tmp_path, target)
        _fsync(target.parent, getattr(os, "O_DIRECTORY", 0) | os.O_RDONLY)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
