"""An append-only journal of completed shots as JSON lines, safe against crashes.

Each line is one JSON object with a ``crc32`` of its other fields. A line is appended with
one write, then flushed and fsynced, so after a crash only the last line can be incomplete: a
torn last line is ignored by readers and cut off before the next append. A damaged interior
line or a key that appears twice is an error, never silently skipped.
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig.errors import JournalError


def canonical(body: dict[str, Any]) -> bytes:
    """The byte string the checksum is computed over: sorted keys, no spaces."""
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode()


def encode_line(body: dict[str, Any]) -> bytes:
    """One journal line for ``body``, checksum added, newline terminated."""
    if "crc32" in body:
        raise ValueError("journal entries must not carry their own 'crc32' field")
    line = dict(body, crc32=zlib.crc32(canonical(body)))
    return json.dumps(line, sort_keys=True, separators=(",", ":")).encode() + b"\n"


def decode_line(raw: bytes) -> dict[str, Any] | None:
    """The entry of one complete line, or None if it is not valid JSON with a matching crc."""
    try:
        obj = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(obj, dict) or not isinstance(obj.get("crc32"), int):
        return None
    crc = obj.pop("crc32")
    return obj if zlib.crc32(canonical(obj)) == crc else None


@dataclass
class JournalScan:
    """What a read of the journal found."""

    entries: list[dict[str, Any]] = field(default_factory=list)
    valid_bytes: int = 0
    torn_bytes: int = 0


def scan(path: Path, key: Callable[[dict[str, Any]], Hashable]) -> JournalScan:
    """Read every complete entry; ignore a torn last line; raise on damage or duplicates.

    ``key`` maps an entry to the identity that must be unique (the shot key).
    """
    result = JournalScan()
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return result
    seen: dict[Hashable, int] = {}
    offset = 0
    lines = data.split(b"\n")
    for number, raw in enumerate(lines, start=1):
        terminated = number < len(lines)
        if not raw and not terminated:
            break
        # Only the end of the file can be torn: an unterminated fragment, or the last line
        # when nothing follows it. A bad line with more bytes after it is damage.
        is_last = not terminated or (number == len(lines) - 1 and lines[-1] == b"")
        entry = decode_line(raw) if terminated else None
        if entry is None:
            if is_last:
                result.torn_bytes = len(data) - offset
                break
            raise JournalError(f"{path}: line {number}: damaged entry (bad JSON or checksum)")
        k = key(entry)
        if k in seen:
            raise JournalError(
                f"{path}: line {number}: duplicate entry for {k}, first written on line {seen[k]}"
            )
        seen[k] = number
        result.entries.append(entry)
        offset += len(raw) + 1
        result.valid_bytes = offset
    return result


class JournalWriter:
    """Appends entries durably; refuses a key that is already journaled.

    Opening cuts off a torn last line left by a crash, so the next entry starts on a clean
    line.
    """

    def __init__(self, path: Path, key: Callable[[dict[str, Any]], Hashable]) -> None:
        self.path = path
        self._key = key
        found = scan(path, key)
        self.entries = found.entries
        self._keys = {key(e) for e in found.entries}
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
        if found.torn_bytes:
            os.ftruncate(self._fd, found.valid_bytes)
            os.fsync(self._fd)
        os.lseek(self._fd, found.valid_bytes, os.SEEK_SET)

    def __contains__(self, k: Hashable) -> bool:
        return k in self._keys

    def append(self, entry: dict[str, Any]) -> None:
        """Write one entry and return only once it is on disk."""
        k = self._key(entry)
        if k in self._keys:
            raise JournalError(f"{self.path}: refusing a second entry for {k}")
        line = encode_line(entry)
        written = os.write(self._fd, line)
        if written != len(line):
            raise OSError(f"{self.path}: short write ({written} of {len(line)} bytes)")
        os.fsync(self._fd)
        self._keys.add(k)
        self.entries.append(entry)

    def close(self) -> None:
        """Close the journal file."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> JournalWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
