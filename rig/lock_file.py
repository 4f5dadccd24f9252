"""Lock files: an exclusive ``flock`` on a file that names its holder, kept while a process
owns something (a capture directory, a simulated port path).

``DIR/.lumirig.lock`` gives one lumirig process per capture directory, held for the whole of a
command that writes there (``capture``, ``hdr``).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from rig.errors import CaptureDirError

LOCK_FILE = ".lumirig.lock"


class Held(Exception):
    """The lock is held by a live process; the message is what it wrote in the file."""


def acquire(path: Path, owner: str) -> int:
    """Lock ``path`` (created if missing) and write ``owner`` into it; returns the open file
    descriptor. Raises :class:`Held` with the holder's text when a live process has it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 200).decode(errors="replace").strip()
        os.close(fd)
        raise Held(holder or "?") from None
    os.ftruncate(fd, 0)
    os.write(fd, owner.encode())
    return fd


def release(path: Path, fd: int) -> None:
    """Remove the lock file (it was ours) and let go of it."""
    with contextlib.suppress(FileNotFoundError):
        Path(path).unlink()
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


def holder(path: Path) -> str | None:
    """What the live holder of ``path`` wrote in it, or None (no file, or nobody holds it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return os.read(fd, 200).decode(errors="replace").strip() or "?"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


@contextlib.contextmanager
def directory_lock(root: Path, command: str) -> Iterator[None]:
    """Hold ``root``'s lock while the block runs; a directory another live lumirig process
    holds is a CaptureDirError naming its pid and command."""
    path = Path(root) / LOCK_FILE
    try:
        fd = acquire(path, f"{os.getpid()} lumirig {command}")
    except Held as exc:
        pid, _, what = str(exc).partition(" ")
        raise CaptureDirError(f"{root} is in use by pid {pid} ({what or 'lumirig'})") from None
    try:
        yield
    finally:
        release(path, fd)
