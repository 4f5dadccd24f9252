"""Line links over pyserial: open by URL, send lines and single bytes, read lines by deadline,
reconnect after the port vanishes, and log every byte with a timestamp."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from rig.errors import LumirigError

log = logging.getLogger("lumirig.bytes")
LOCK_WAIT_S = 2.0

try:
    import termios

    PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # not POSIX
    PORT_ERRORS = (serial.SerialException, OSError)


class TransportError(LumirigError):
    """The port cannot be opened, vanished, or did not answer in time."""


class LinkTimeout(TransportError):
    """No complete line arrived before the deadline."""


@dataclass(frozen=True)
class LinkSettings:
    """How to reach a device: ``url`` (path or pyserial URL), ``baudrate``, the name used in
    messages (``device``, e.g. "turntable (turntable.port)"), reconnect policy."""

    url: str
    baudrate: int
    device: str
    reconnect_attempts: int = 5
    reconnect_delay_s: float = 0.5


class LineLink:
    """A byte stream split into lines (``\\n`` terminated, ``\\r`` stripped).

    Every write and every received chunk is logged on the ``lumirig.bytes`` logger with the
    device name, direction and a monotonic timestamp, so a session log holds the full exchange.
    """

    def __init__(self, settings: LinkSettings, on_reconnect: Callable[[], None] | None = None):
        self.settings = settings
        self._port: serial.SerialBase | None = None
        self._buffer = bytearray()
        self.on_reconnect = on_reconnect
        self.reconnects = 0

    @property
    def is_open(self) -> bool:
        """Whether the port is open."""
        return self._port is not None

    def open(self) -> None:
        """Open the port exclusively; a missing port, or one another program holds for longer
        than :data:`LOCK_WAIT_S`, is a clear error naming the device and URL."""
        s = self.settings
        deadline = time.monotonic() + LOCK_WAIT_S
        while True:
            try:
                self._port = serial.serial_for_url(s.url, baudrate=s.baudrate, timeout=0.05,
                                                   write_timeout=2.0, exclusive=True)
                break
            except (serial.SerialException, OSError, ValueError) as exc:
                locked = "exclusively lock" in str(exc)
                if locked and time.monotonic() < deadline:
                    time.sleep(0.05)
                    continue
                why = "it is in use by another program" if locked else str(exc)
                raise TransportError(f"{s.device}: cannot open port {s.url!r}: {why}") from None
        self._buffer.clear()
        log.debug("%s open %s", s.device, s.url)

    def close(self) -> None:
        """Close the port (idempotent)."""
        if self._port is not None:
            with contextlib.suppress(*PORT_ERRORS):
                self._port.close()
            self._port = None

    def reconnect(self) -> None:
        """Close and reopen the port, retrying while it is absent; then call ``on_reconnect``."""
        s = self.settings
        self.close()
        last: Exception | None = None
        for _ in range(max(1, s.reconnect_attempts)):
            try:
                self.open()
                break
            except TransportError as exc:
                last = exc
                time.sleep(s.reconnect_delay_s)
        else:
            raise TransportError(
                f"{s.device}: port {s.url!r} did not come back after "
                f"{s.reconnect_attempts} attempts: {last}"
            )
        self.reconnects += 1
        if self.on_reconnect is not None:
            self.on_reconnect()

    def _require(self) -> serial.SerialBase:
        if self._port is None:
            raise TransportError(f"{self.settings.device}: port {self.settings.url!r} is closed")
        return self._port

    def write(self, data: bytes) -> None:
        """Send raw bytes (a line with its terminator, or a realtime byte)."""
        port = self._require()
        log.debug("%s %.6f > %r", self.settings.device, time.monotonic(), data)
        try:
            port.write(data)
            port.flush()
        except PORT_ERRORS as exc:
            raise PortLost(
                f"{self.settings.device}: write to {self.settings.url!r} failed: {exc}"
            ) from None

    def send_line(self, line: str) -> None:
        """Send one line, ``\\n`` terminated."""
        self.write(line.encode("ascii") + b"\n")

    def read_line(self, timeout_s: float) -> str:
        """The next complete line (without terminator), waiting at most ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            line = self._pop_line()
            if line is not None:
                return line
            if time.monotonic() >= deadline:
                raise LinkTimeout(
                    f"{self.settings.device}: no reply on {self.settings.url!r} "
                    f"within {timeout_s:.2f} s"
                )
            self._fill()

    def poll_line(self) -> str | None:
        """A complete line if one is already available (reads what is waiting), else None."""
        line = self._pop_line()
        if line is None:
            self._fill()
            line = self._pop_line()
        return line

    def drain(self, quiet_s: float = 0.05) -> list[str]:
        """Discard input until the line is quiet for ``quiet_s``; returns what was read."""
        lines = []
        end = time.monotonic() + quiet_s
        while time.monotonic() < end:
            if self._fill():
                end = time.monotonic() + quiet_s
            while (line := self._pop_line()) is not None:
                lines.append(line)
        if self._buffer:
            lines.append(self._buffer.decode("ascii", "replace"))
            self._buffer.clear()
        return lines

    def _pop_line(self) -> str | None:
        idx = self._buffer.find(b"\n")
        if idx < 0:
            return None
        raw = bytes(self._buffer[:idx])
        del self._buffer[: idx + 1]
        return raw.rstrip(b"\r").decode("ascii", "replace")

    def _fill(self) -> bool:
        port = self._require()
        try:
            data = port.read(max(1, port.in_waiting))
        except (*PORT_ERRORS, TypeError) as exc:
            raise PortLost(
                f"{self.settings.device}: read from {self.settings.url!r} failed: {exc}"
            ) from None
        if data:
            log.debug("%s %.6f < %r", self.settings.device, time.monotonic(), data)
            self._buffer.extend(data)
            return True
        return False


class PortLost(TransportError):
    """The port vanished (unplugged, pty closed): reconnect before going on."""
