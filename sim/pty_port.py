"""Pseudo-terminal ports: a firmware emulator on the master side, a real serial device path
(a symlink to the slave) for the driver, and the events a real port has.

The serving thread polls the master: when a client opens the slave (the master stops reporting
hang-up) the emulator gets ``on_open`` (a real board resets on DTR then); bytes from the client
go to ``on_bytes``; ``tick`` runs every few milliseconds for timed behaviour (motion, delayed
replies). :meth:`PtyPort.replug` closes the pty under the client and creates a new one at the
same path, as a USB adapter does when unplugged and plugged back in.
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import threading
import time
import tty
from pathlib import Path
from typing import Protocol

TICK_S = 0.002


class Firmware(Protocol):
    """What a :class:`PtyPort` drives: an emulator reacting to opens, bytes and time."""

    def on_open(self, now: float) -> None:
        """A client opened the port."""

    def on_bytes(self, data: bytes, now: float) -> None:
        """The client wrote ``data``."""

    def tick(self, now: float) -> None:
        """Time passed."""


class PtyPort:
    """One emulated serial device at ``path``; ``firmware.port`` is set to this object so the
    emulator can :meth:`send`."""

    def __init__(self, path: Path, firmware: Firmware) -> None:
        self.path = Path(path)
        self.firmware = firmware
        firmware.port = self
        self._lock = threading.RLock()
        self._master = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._client_open = False
        self.replugs = 0

    def _create(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        name = os.ttyname(slave)
        os.close(slave)  # the master reports hang-up until a client opens the slave
        self._master = master
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(name, tmp)
        os.replace(tmp, self.path)
        self._client_open = False

    def start(self) -> PtyPort:
        """Create the pty and serve it in a daemon thread."""
        with self._lock:
            self._create()
        self._thread = threading.Thread(target=self._serve, name=f"pty {self.path}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the pty and remove the path."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        with self._lock:
            if self._master >= 0:
                os.close(self._master)
                self._master = -1
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def replug(self) -> None:
        """Close the pty under the client and serve a new one at the same path."""
        with self._lock:
            old = self._master
            self._create()
            os.close(old)
            self.replugs += 1

    def send(self, data: bytes) -> None:
        """Write bytes to the client (dropped while no client has the port open)."""
        with self._lock:
            if self._master < 0 or not self._client_open:
                return
            with contextlib.suppress(OSError):
                os.write(self._master, data)

    def _serve(self) -> None:
        poller = select.poll()
        current = -1
        while not self._stop.is_set():
            with self._lock:
                master = self._master
            if master != current:
                if current >= 0:
                    with contextlib.suppress(KeyError, ValueError):
                        poller.unregister(current)
                poller.register(master, select.POLLIN)
                current = master
            events = poller.poll(TICK_S * 1000)
            mask = events[0][1] if events else 0
            hung_up = bool(mask & select.POLLHUP)
            now = time.monotonic()
            data = b""
            if mask & select.POLLIN and not hung_up:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    hung_up = True
            with self._lock:
                if master == self._master:
                    if not hung_up and not self._client_open:
                        self._client_open = True
                        termios.tcflush(master, termios.TCIFLUSH)
                        self.firmware.on_open(now)
                    elif hung_up:
                        self._client_open = False
                    if data:
                        self.firmware.on_bytes(data, now)
                    self.firmware.tick(now)
            if hung_up:
                time.sleep(TICK_S)  # a hung-up master polls as ready at once
