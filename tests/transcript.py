"""A scripted serial peer on a real pseudo-terminal, for byte-transcript driver tests.

The transcript is a list of (bytes the driver must send, bytes the device replies). A pair
whose expected bytes are empty is sent unprompted: on open for the first, or right after the
previous pair. Any byte that does not continue the expected bytes is recorded as unexpected,
and :meth:`Transcript.verify` fails if a pair is left unused.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

from sim.pty_port import PtyPort


class Transcript:
    """Firmware that plays a transcript."""

    def __init__(self, pairs: list[tuple[bytes, bytes]]) -> None:
        self.pairs = list(pairs)
        self.next = 0
        self.buffer = bytearray()
        self.unexpected: list[bytes] = []
        self.port = None

    def _unprompted(self) -> None:
        while self.next < len(self.pairs) and self.pairs[self.next][0] == b"":
            self.port.send(self.pairs[self.next][1])
            self.next += 1

    def on_open(self, now: float) -> None:
        self._unprompted()

    def on_bytes(self, data: bytes, now: float) -> None:
        self.buffer.extend(data)
        while self.buffer:
            if self.next >= len(self.pairs):
                self.unexpected.append(bytes(self.buffer))
                self.buffer.clear()
                return
            expected, reply = self.pairs[self.next]
            if bytes(self.buffer[: len(expected)]) == expected:
                del self.buffer[: len(expected)]
                self.next += 1
                if reply:
                    self.port.send(reply)
                self._unprompted()
            elif expected.startswith(bytes(self.buffer)):
                return
            else:
                self.unexpected.append(bytes(self.buffer))
                self.buffer.clear()
                return

    def tick(self, now: float) -> None:
        pass

    def verify(self, wait_s: float = 0.2) -> None:
        """Every pair used, nothing unexpected (after letting late bytes arrive)."""
        time.sleep(wait_s)
        assert not self.unexpected, f"unexpected bytes from the driver: {self.unexpected}"
        assert self.next == len(self.pairs), (
            f"transcript stopped at pair {self.next} of {len(self.pairs)}: "
            f"expected {self.pairs[self.next][0]!r}"
        )


def serve(path: Path, pairs: list[tuple[bytes, bytes]]) -> tuple[Transcript, PtyPort]:
    """Serve a transcript at ``path``."""
    peer = Transcript(pairs)
    return peer, PtyPort(path, peer).start()


@contextlib.contextmanager
def session(path: Path, pairs: list[tuple[bytes, bytes]], driver) -> Iterator[Transcript]:
    """Serve a transcript at ``path`` for ``driver``; close both afterwards."""
    peer, port = serve(path, pairs)
    try:
        yield peer
    finally:
        driver.close()
        port.stop()
