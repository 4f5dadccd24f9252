"""The shared world of the simulated rig: where the plate is, which LEDs are lit, right now.

The GRBL emulator moves the plate, the SCPI emulator switches the LEDs, and the simulated
camera renders the world as it is at the moment of its exposure. Times are ``time.monotonic``
seconds; the plate's angle is a function of time, so a shot during a move sees the angle of
that moment.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class World:
    """Plate angle (a function of wall-clock time, set by the turntable emulator), LED channel
    states (set by the light emulator), the board pose an operator put in front of the
    camera (None: no board) and whether the object stands on the plate."""

    plate_angle_at: Callable[[float], float] = lambda now: 0.0
    plate_moving_at: Callable[[float], bool] = lambda now: False
    led_current_a: dict[int, float] = field(default_factory=dict)
    led_on: dict[int, bool] = field(default_factory=dict)
    board_pose: int | None = None
    object_present: bool = True
    lock: threading.RLock = field(default_factory=threading.RLock)

    def lit(self) -> dict[int, float]:
        """Channels that emit light now: ``{scpi channel: current A}``."""
        with self.lock:
            return {ch: a for ch, a in self.led_current_a.items()
                    if self.led_on.get(ch) and a > 0}

    def plate_angle(self, now: float) -> float:
        """The plate's physical angle in degrees [0, 360) at ``now``."""
        with self.lock:
            return self.plate_angle_at(now) % 360.0
