"""Atomic, durable file writes: temporary name, fsync, rename, fsync of the directory."""

from __future__ import annotations

import errno
import hashlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rig.errors import DiskFullError

FULL = (errno.ENOSPC, errno.EDQUOT)


@contextmanager
def removing_on_failure(tmp: Path, path: Path) -> Iterator[None]:
    """Remove the temporary file ``tmp`` if the write of ``path`` fails, and turn a full
    disk into a :class:`DiskFullError` naming ``path``."""
    try:
        yield
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if is_disk_full(exc):
            raise DiskFullError(f"{path}: no space left on the device") from None
        raise


def is_disk_full(exc: BaseException) -> bool:
    """Whether an exception says the device is full (some libraries lose the errno)."""
    return isinstance(exc, DiskFullError) or (isinstance(exc, OSError) and exc.errno in FULL) \
        or "No space left on device" in str(exc)


def fsync_dir(path: Path) -> None:
    """Make a rename or creation inside ``path`` durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temp_path(path: Path) -> Path:
    """The temporary name a file is written under before it is renamed to ``path``.

    Temporary names start with ``.tmp-`` so readers and hash checks can ignore them.
    """
    return path.with_name(f".tmp-{path.name}.{os.getpid()}")


def write_atomic(path: Path, data: bytes) -> str:
    """Write ``data`` to ``path`` so that a reader sees either nothing or all of it.

    Returns the SHA-256 of the data as lowercase hex.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    with removing_on_failure(tmp, path):
        with tmp.open("wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    return hashlib.sha256(data).hexdigest()


def commit(src: Path, path: Path) -> None:
    """Make a written file ``src`` durable and rename it to ``path`` (same filesystem)."""
    fd = os.open(src, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(src, path)
    fsync_dir(path.parent)


def adopt_atomic(src: Path, path: Path) -> str:
    """Move an already written file ``src`` to ``path`` durably; returns its SHA-256 hex.

    ``src`` must be on the same filesystem as ``path`` (write it under :func:`temp_path`).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    digest = sha256_file(src)
    with removing_on_failure(src, path):
        commit(src, path)
    return digest


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's contents as lowercase hex."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()
