"""What the capture engine needs from a turntable and a light: the protocols it alone depends
on (the camera's is :class:`rig.camera.Camera`), so a rig with other firmware needs a driver,
not a change to the engine."""

from __future__ import annotations

from typing import Protocol

from rig.errors import LumirigError


class PositionLost(LumirigError):
    """The turntable no longer knows where the plate stands (without homing, its controller
    restarted): a capture must stop at once (nothing taken is lost) until the plate is back at
    its zero."""


class Turntable(Protocol):
    """A turntable that turns the plate to angles and says where it stands."""

    zero: str | None
    """What the plate's zero is (``"homed"``, ``"power-up"``), journaled with every shot."""

    @property
    def tolerance_deg(self) -> float:
        """Largest accepted difference of reported and planned angle, deg."""

    def move_to(self, angle_deg: float) -> float:
        """Turn to ``angle_deg`` and settle; returns the angle reached in [0, 360) deg."""

    def where(self) -> tuple[float, bool]:
        """The plate angle in [0, 360) deg now, and whether the plate stands still."""


class Light(Protocol):
    """A multi-channel light whose currents are read back."""

    def light_set(self, indices: tuple[int, ...], amps: float) -> dict[str, float]:
        """Light ``indices`` at ``amps`` each, all others off; the currents read back
        ``{"<n>": A}``."""

    def all_off(self) -> None:
        """Switch every channel off."""
