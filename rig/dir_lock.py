"""One lumirig process per capture directory: an exclusive ``flock`` on ``DIR/.lumirig.lock``
held for the whole of a command that writes there (``capture``, ``hdr``)."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from rig.errors import CaptureDirError

LOCK_FILE = ".lumirig.lock"


@contextlib.contextmanager
def directory_lock(root: Path, command: str) -> Iterator[None]:
    """Hold ``root``'s lock while the block runs; a directory another live lumirig process
    holds is a CaptureDirError naming its pid and command."""
    path = Path(root) / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
        os.close(fd)
        pid, _, what = holder.partition(" ")
        raise CaptureDirError(f"{root} is in use by pid {pid} ({what or 'lumirig'})") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()} lumirig {command}".encode())
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
