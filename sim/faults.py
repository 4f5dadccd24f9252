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
    capture fails as busy first.
    """

    drop_p: float = 0.0
    delay_p: float = 0.0
    delay_s: float = 0.0
    garbage_p: float = 0.0
    disconnect_every: int = 0
    alarm_on_moves: set[int] = field(default_factory=set)
    camera_busy_p: float = 0.0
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
