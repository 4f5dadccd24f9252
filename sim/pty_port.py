"""Pseudo-terminal ports: a firmware emulator on the master side, a real serial device path
(a symlink to the slave) for the driver, and the events a real port has.

The serving thread polls the master: when a client opens the slave (the master stops reporting
hang-up) the emulator gets ``on_open`` (a real board resets on DTR then); bytes from the client
go to ``on_bytes``; ``tick`` runs every few milliseconds for timed behaviour (motion, delayed
replies). :meth:`PtyPort.replug` closes the pty under the client and creates a new one at the
same path, as a USB adapter does when unplugged and plugged back in.

Who serves a port path is recorded in a lock file beside it (``.<name>.lock``, holding the
server's pid, locked with ``flock`` for as long as it serves): a port link whose lock nobody
holds is stale (its server died) and is replaced; a path held by a live server is refused; and
lumirig creates a port link only where nothing stands or its own stale pty link does (one
beside its left-over lock file, or one whose pseudo-terminal is gone: a link to a live
pseudo-terminal that no lumirig server made is another program's port), and removes only the
link it created. A regular file, a folder or a link to anything but a
pseudo-terminal at a port path is never touched.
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

from rig.lock_file import Held, acquire, holder, release

TICK_S = 0.002


class Firmware(Protocol):
    """What a :class:`PtyPort` drives: an emulator reacting to opens, bytes and time."""

    def on_open(self, now: float) -> None:
        """A client opened the port."""

    def on_bytes(self, data: bytes, now: float) -> None:
        """The client wrote ``data``."""

    def tick(self, now: float) -> None:
        """Time passed."""


class PortPathError(Exception):
    """A port path that lumirig may not serve: something else stands there, or a live server
    holds it."""


def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def served_by(path: Path) -> int | None:
    """The pid of the live process serving ``path``, or None (nobody, or a dead server)."""
    text = holder(_lock_path(Path(path)))
    if text is None:
        return None
    return int(text) if text.isdigit() else -1


def _is_pty_link(path: Path) -> bool:
    return path.is_symlink() and os.readlink(path).startswith("/dev/pts/")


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
        self._lock_fd = -1
        self._link = ""

    def _claim(self) -> None:
        """Take the lock of the port path, and check that what stands there is ours to
        replace (module docstring); raises PortPathError."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lock = _lock_path(self.path)
        ours_before = lock.exists()
        try:
            fd = acquire(lock, str(os.getpid()))
        except Held as exc:
            raise PortPathError(f"{self.path}: served by pid {exc}") from None
        live_foreign = (_is_pty_link(self.path) and not ours_before
                        and os.path.exists(os.readlink(self.path)))
        if os.path.lexists(self.path) and (not _is_pty_link(self.path) or live_foreign):
            release(lock, fd)
            what = ("a link to the live pseudo-terminal " + os.readlink(self.path)
                    + " that no lumirig server made (another program's port)" if live_foreign
                    else "a link to " + os.readlink(self.path) if self.path.is_symlink()
                    else "a folder" if self.path.is_dir() else "a file")
            raise PortPathError(f"{self.path}: {what} stands there; lumirig creates a port link "
                                "only where nothing is (or its own stale link)")
        self._lock_fd = fd

    def _release(self) -> None:
        if self._lock_fd >= 0:
            release(_lock_path(self.path), self._lock_fd)
            self._lock_fd = -1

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
        self._link = name
        self._client_open = False

    def start(self) -> PtyPort:
        """Claim the path, create the pty and serve it in a daemon thread."""
        with self._lock:
            self._claim()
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
            if self._lock_fd >= 0:
                # Only the link this port created, still as it made it.
                if self.path.is_symlink() and os.readlink(self.path) == self._link:
                    self.path.unlink()
                self._release()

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
