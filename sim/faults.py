"""Fault injection for the emulators: lost, late and garbled replies, unplugging, alarms."""

from __future__ import annotations

import random
from dataclasses import dataclass, field


@dataclass
class Faults:
    """Which faults to inject, seeded. Probabilities are per reply line.

    ``drop_p``: a reply is never sent; ``delay_p``: it is sent ``delay_s`` late; ``garbage_p``:
    a line of random bytes is sent before it; ``disconnect_every``: the port is unplugged and
    plugged back after every that many received lines (0: never); ``alarm_on_moves``: move
    numbers (1-based) that end in a hard-limit alarm halfway; ``camera_busy_p``: a simulated
    capture fails as busy (gphoto2 -110); ``download_fail_after``: every download after that
    many fails (an I/O error, -1: never); ``camera_timeout_p``: it fails as timed out (-10)
    after ``camera_timeout_s``; ``drop_ok_of``: lines (as the firmware normalises them, e.g.
    ``"$H"``) whose ``ok`` is never sent.
    """

    drop_p: float = 0.0
    delay_p: float = 0.0
    delay_s: float = 0.0
    garbage_p: float = 0.0
    disconnect_every: int = 0
    alarm_on_moves: set[int] = field(default_factory=set)
    drop_ok_of: set[str] = field(default_factory=set)
    camera_busy_p: float = 0.0
    camera_timeout_p: float = 0.0
    camera_timeout_s: float = 0.05
    download_fail_after: int = -1
    seed: int = 0

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    def roll(self, p: float) -> bool:
        """True with probability ``p``."""
        return p > 0 and self.rng.random() < p

    def garbage(self) -> bytes:
        """A line of random printable and non-printable bytes."""
        n = self.rng.randint(1, 12)
        return bytes(self.rng.choice(b"\x00\x7f\xff#%&*@~qz") for _ in range(n)) + b"\r\n"


class Outbox:
    """Lines an emulator has to send, each at its time; replies go through the fault plan."""

    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        self.items: list[tuple[float, bytes]] = []

    def send(self, data: bytes, now: float) -> None:
        """Queue bytes to go out at once."""
        self.items.append((now, data))

    def reply(self, data: bytes, now: float) -> None:
        """Queue a reply: maybe preceded by garbage, dropped, or delayed."""
        f = self.faults
        if f.roll(f.garbage_p):
            self.items.append((now, f.garbage()))
        if f.roll(f.drop_p):
            return
        self.items.append((now + f.delay_s if f.roll(f.delay_p) else now, data))

    def flush(self, now: float, port) -> None:
        """Send what is due through ``port`` (a :class:`sim.pty_port.PtyPort`)."""
        if port is None or not any(t <= now for t, _ in self.items):
            return
        due = [d for t, d in self.items if t <= now]
        self.items = [(t, d) for t, d in self.items if t > now]
        for data in due:
            port.send(data)

    def clear(self) -> None:
        """Forget everything queued (the device reset)."""
        self.items.clear()
